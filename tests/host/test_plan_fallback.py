"""The fallback planner: a joint cycle closes the chaser-orientation gap where the trees meet, and a target
across a dynamic singularity from the start is refused."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from plan_helpers import paper_data, write_scenario

from host import dynamics
from host._shared import ffi, lib
from host.plan import collision, config, fallback, ovf, planner, scenario


def _under_the_obstacle(tmp_path: Path) -> scenario.Scenario:
    """6 cm links reaching under a bar beside the chaser: the trees meet only with chaser orientations
    tens of degrees apart (the straight joint paths turn the chaser that much)."""
    data = paper_data()
    data["target"] = {"position": [0.4077, 0.2565], "orientation_deg": -178.26}
    data["obstacles"] = [
        {"center": [0.5708, 0.3976], "width": 0.1303, "height": 0.2731, "orientation_deg": 83.4}
    ]
    for link in data["links"]:
        link["width"] = 0.06
    data["planner"] = {"margin": 0.01}
    return scenario.load(write_scenario(tmp_path, data, "under"))


def test_a_joint_cycle_closes_the_orientation_gap_and_keeps_zero_momentum(tmp_path: Path) -> None:
    s = _under_the_obstacle(tmp_path)
    a = fallback.run(s)
    assert a.reached
    q = a.path[:, :6]
    p = s.params()
    # Collision-free on every row, from the rows themselves (not the planner's own clearances).
    assert collision.path_clearances(p, s.model(), q).collision(s.model()) is None
    # The gripper at the target pose.
    assert np.hypot(*a.final_err[:2]) <= 1e-4 and abs(a.final_err[2]) <= np.radians(0.01)
    # Free-floating from rest: the centre of mass stays put, and the angular momentum of each step
    # (central differences within straight joint segments) is zero against the arm's own.
    com0 = dynamics.system_com(p, q[0])
    assert max(float(np.hypot(*(dynamics.system_com(p, x) - com0))) for x in q) < 1e-9
    qu = np.unwrap(q, axis=0)
    worst, scale = 0.0, 0.0
    for i in range(1, len(qu) - 1):
        step_a, step_b = qu[i] - qu[i - 1], qu[i + 1] - qu[i]
        if not np.allclose(step_a[3:], step_b[3:], atol=1e-12):
            continue
        qd = (qu[i + 1] - qu[i - 1]) / 2.0
        _, ang = dynamics.momentum(p, qu[i], qd)
        arm_only = qd.copy()
        arm_only[:3] = 0.0
        _, ang_fixed = dynamics.momentum(p, qu[i], arm_only)
        worst, scale = max(worst, abs(ang)), max(scale, abs(ang_fixed))
    assert scale > 1e-3 and worst < 1e-3 * scale


def test_the_cycle_path_flies(tmp_path: Path) -> None:
    """Smoothed, re-timed and simulated like any plan: the flight keeps every clearance."""
    s = _under_the_obstacle(tmp_path)
    p = planner.plan(s, planner="fallback")
    assert p.attempt.setting.planner == "fallback"
    assert collision.path_clearances(s.params(), s.model(), p.flight.q).collision(s.model()) is None


def _goal_configs(s: scenario.Scenario) -> np.ndarray:
    """Every free configuration of the goal manifold on its grid (host/chelper/goal.c)."""
    pr = ovf.make_problem(s, fallback.SETTING, 0, 0)
    cap = 2 * config.GOAL_GRID
    goals = np.zeros((cap, 6))
    res = ffi.new("ovf_goal_result *")
    q0 = np.ascontiguousarray(s.q0, dtype=np.float64)
    lib.ovf_goal_configs(
        pr, ffi.from_buffer("double[]", q0), config.GOAL_GRID, 1, ffi.from_buffer("double[]", goals), cap, res
    )
    return goals[: res.written]


def test_a_target_across_a_dynamic_singularity_is_refused_before_any_search(tmp_path: Path) -> None:
    """The gripper pointing down beside a bar: free configurations at the target exist, but at every
    one det J_D has the other sign than at the start, so every joint path to one passes det J_D = 0."""
    data = paper_data()
    data["target"] = {"position": [0.6446, -0.0787], "orientation_deg": -120.88}
    bar = {"center": [0.8634, 0.2391], "width": 0.1334, "height": 0.1847, "orientation_deg": 70.05}
    data["obstacles"] = [bar]
    s = scenario.load(write_scenario(tmp_path, data, "across"))
    p = s.params()
    goals = _goal_configs(s)
    assert len(goals) > 0 and fallback.infeasible(s) == ""
    start = np.linalg.det(dynamics.dynamic_jacobian(p, s.q0))
    assert all(np.linalg.det(dynamics.dynamic_jacobian(p, g)) * start < 0.0 for g in goals)
    a = fallback.run(s)
    assert not a.reached and a.setting.iterations == 0
    assert "dynamic singularity" in a.why and f"each of the {len(goals)} free" in a.why
