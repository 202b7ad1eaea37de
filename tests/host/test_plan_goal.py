"""The goal manifold under zero momentum: targets no planner can reach are refused before any search,
naming why; the fallback keeps the joint ranges and its step budget."""

from __future__ import annotations

import math
import random
import tomllib
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from plan_helpers import ROOT, paper_data, run_host, write_scenario

from host import dynamics
from host._shared import ffi, lib
from host.plan import collision, config, fallback, ovf, planner, scenario

WIDE = ROOT / "scenarios" / "paper_wide_links.toml"


def _goals(s: scenario.Scenario, cap: int = 64) -> tuple[Any, np.ndarray]:
    pr = ovf.make_problem(s, fallback.SETTING, 0, 0)
    res = ffi.new("ovf_goal_result *")
    goals = np.zeros((cap, 6))
    q0 = np.ascontiguousarray(s.q0, dtype=np.float64)
    lib.ovf_goal_configs(
        pr, ffi.from_buffer("double[]", q0), config.GOAL_GRID, 1, ffi.from_buffer("double[]", goals), cap, res
    )
    return res, goals[: res.written]


def test_goal_configurations_hold_the_gripper_at_the_target_and_the_com_fixed() -> None:
    s = scenario.load(WIDE)
    res, goals = _goals(s)
    assert res.status == lib.OVF_GOAL_OK and len(goals) == 64 <= res.feasible
    p = s.params()
    com0 = dynamics.system_com(p, s.q0)
    for q in goals:
        pose = dynamics.gripper_pose(p, q)
        assert math.hypot(pose[0] - s.target_position[0], pose[1] - s.target_position[1]) < 1e-9
        assert abs(float(dynamics.wrap_angle(pose[2] - s.target_orientation))) < 1e-9
        assert float(np.hypot(*(dynamics.system_com(p, q) - com0))) < 1e-9
        assert collision.path_clearances(p, s.model(), q).collision(s.model()) is None


def test_the_check_never_refuses_the_pose_of_a_free_configuration() -> None:
    """Any configuration reachable under zero momentum (same CoM), clear of everything by 5 cm: its
    gripper pose as the target must be found feasible (the check runs before OVF too)."""
    s = scenario.load(ROOT / "scenarios" / "paper.toml")
    s = replace(s, obstacles=(), chaser_size=(0.5, 0.5))
    p = s.params()
    com0 = dynamics.system_com(p, s.q0)
    rng = random.Random(7)
    checked = 0
    while checked < 40:
        q = np.array([0.0, 0.0, rng.uniform(-math.pi, math.pi), *(rng.uniform(-2.8, 2.8) for _ in range(3))])
        q[:2] = com0 - dynamics.system_com(p, q)
        clear = collision.path_clearances(p, s.model(), q)
        if min(clear.value) <= 0.05:
            continue
        pose = dynamics.gripper_pose(p, q)
        t = replace(s, target_position=(float(pose[0]), float(pose[1])), target_orientation=float(pose[2]))
        assert fallback.infeasible(t) == "", (q, fallback.infeasible(t))
        checked += 1


def _refused(s: scenario.Scenario, name: str) -> planner.PlanningError:
    with pytest.raises(planner.PlanningError) as info:
        planner.plan(s, planner=name)
    assert info.value.best is not None and info.value.best.steps == 0  # nothing was searched
    return info.value


@pytest.mark.parametrize("name", planner.PLANNERS)
def test_target_out_of_reach_is_refused_before_any_search(tmp_path: Path, name: str) -> None:
    data = paper_data()
    data["target"]["position"] = [2.3, 0.55]
    e = _refused(scenario.load(write_scenario(tmp_path, data)), name)
    assert "out of reach from any chaser pose" in str(e)
    g = fallback.goal_manifold(scenario.load(write_scenario(tmp_path, data)))
    assert g.need > g.reach_max and f"{g.reach_max:.3f}" in str(e)


def test_link_3_through_an_obstacle_at_the_target_is_refused(tmp_path: Path) -> None:
    data = paper_data()
    x, y = data["target"]["position"]
    # psi_T = -90 deg: link 3 hangs 0.1-0.3 m above... the gripper; a thin bar across its middle.
    l3 = data["links"][2]["length"]
    data["obstacles"].append({"center": [x, y + 0.5 * l3], "width": 0.1, "height": 0.02})
    e = _refused(scenario.load(write_scenario(tmp_path, data)), "auto")
    assert "link 3, fixed by the target pose" in str(e) and "obstacles[1]" in str(e)


def test_joint_ranges_that_exclude_every_goal_configuration_are_refused(tmp_path: Path) -> None:
    data = paper_data()
    for link, q in zip(data["links"], data["initial"]["joints_deg"], strict=True):
        link["joint_range_deg"] = [q - 3.0, q + 3.0]
    e = _refused(scenario.load(write_scenario(tmp_path, data)), "auto")
    assert "inside the joint ranges" in str(e)


def test_refused_target_still_draws_the_failure_figure(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = paper_data()
    data["target"]["position"] = [2.3, 0.55]
    png = tmp_path / "refused.png"
    status, _, err = run_host(
        ["plan", str(write_scenario(tmp_path, data)), "-o", str(tmp_path / "x.csv"), "--plot", str(png)],
        capsys,
    )
    assert status == 1 and "out of reach" in err and png.stat().st_size > 10_000


@pytest.mark.parametrize("which", ["ovf", "fallback"])
def test_planners_keep_joint_ranges_that_bind(tmp_path: Path, which: str) -> None:
    """The wide-link paper scenario with joint ranges: each planner plans inside the ranges."""
    data = tomllib.loads(WIDE.read_text())
    ranges = [
        [-20.0, 120.0],
        [-140.0, -20.0],
        [-100.0, -30.0],
    ]  # the unlimited fallback turns joint 1 to 139 deg
    for link, r in zip(data["links"], ranges, strict=True):
        link["joint_range_deg"] = r
    s = scenario.load(write_scenario(tmp_path, data))
    p = planner.plan(s, planner=which)
    assert p.attempt.setting.planner == which
    for rows in (p.attempt.path[:, 3:6], p.flight.q[:, 3:6]):
        deg = np.degrees(rows)
        assert (deg.min(axis=0) >= [lo for lo, _ in ranges]).all()
        assert (deg.max(axis=0) <= [hi for _, hi in ranges]).all()
    assert p.flight.clearances.collision(s.model()) is None


def test_fallback_stops_within_its_step_budget() -> None:
    s = scenario.load(WIDE)
    for budget in (1, 10, 100):
        a = fallback.run(s, 3, budget)
        assert a.setting.iterations <= budget
