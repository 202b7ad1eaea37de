"""The fallback planner where the trees meet with the chaser turned apart: a joint cycle closes the gap."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from plan_helpers import paper_data, write_scenario

from host import dynamics
from host.plan import collision, fallback, planner, scenario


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
