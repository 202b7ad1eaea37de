"""Real arms: capsule links, the chaser body, self-collision, joint and rate limits, the fallback planner."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from plan_helpers import ROOT, ovf_stalls_data, paper_data, run_host, write_scenario

from host import dynamics
from host.errors import UsageError
from host.plan import collision, fallback, planner, scenario
from host.plan.scenario import Obstacle, Scenario

WIDE = ROOT / "scenarios" / "paper_wide_links.toml"


def _point_rect(x: np.ndarray, o: Obstacle) -> np.ndarray:
    """Distance of the points x (n x 2) to the filled rectangle, by clamping in its frame."""
    c, s = math.cos(o.angle), math.sin(o.angle)
    d = x - np.asarray(o.center)
    local = np.column_stack((c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]))
    ex = np.maximum(np.abs(local[:, 0]) - o.width / 2, 0.0)
    ey = np.maximum(np.abs(local[:, 1]) - o.height / 2, 0.0)
    out: np.ndarray = np.hypot(ex, ey)
    return out


def _link_obstacle_clearance(s: Scenario, q_rows: np.ndarray) -> float:
    """Capsule surface to obstacle, by 200 samples along every link (independent of the C geometry)."""
    p = s.params()
    best = math.inf
    u = np.linspace(0.0, 1.0, 200)[:, None]
    for q in q_rows:
        pts = dynamics.joint_positions(p, q)
        for j in range(3):
            seg = pts[j] + u * (pts[j + 1] - pts[j])
            for o in s.obstacles:
                best = min(best, float(_point_rect(seg, o).min()) - 0.5 * s.widths[j])
    return best


@pytest.fixture(scope="module")
def wide_plan() -> planner.Plan:
    return planner.plan(scenario.load(WIDE))


def test_paper_with_wide_links_and_margin_plans_and_keeps_the_margin(wide_plan: planner.Plan) -> None:
    s = wide_plan.scenario
    assert s.widths == (0.06, 0.06, 0.06) and s.margin == 0.03
    # OVF itself plans it, with tau_A acting while eq. (11) switches F_A off.
    assert wide_plan.attempt.setting.planner == "ovf" and wide_plan.attempt.setting.torque_blocked
    err = wide_plan.flight.final_err
    assert math.hypot(err[0], err[1]) < 8e-4 and abs(err[2]) < math.radians(0.1319)
    # Every output row and every planned state, checked by an independent sampling of the capsules.
    assert _link_obstacle_clearance(s, wide_plan.flight.q) > s.margin
    assert _link_obstacle_clearance(s, wide_plan.attempt.path[:, :6]) > s.margin
    assert wide_plan.flight.clearances.collision(s.model()) is None


def test_wide_summary_names_the_planner_and_every_kind(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    status, out, _ = run_host(["plan", str(WIDE), "-o", str(tmp_path / "t.csv")], capsys)
    assert status == 0
    assert "  planner:           " in out
    assert "link-obstacle" in out and "self (links 1-3)" in out


def test_self_collision_and_chaser_body_are_detected() -> None:
    s = scenario.load(ROOT / "scenarios" / "paper.toml")
    # Links 1 and 3 crossing: theta2 folds link 2 back over link 1 far enough for link 3 to cross it.
    folded = np.array([0.2, 0.7, 0.0, 0.0, math.radians(170.0), math.radians(100.0)])
    c = collision.path_clearances(s.params(), collision.Model(()), folded)
    assert c.value[collision.SELF] == 0.0 and c.collision(collision.Model(())) == collision.SELF
    # A body 1 m wide contains link 2's base at the paper's start.
    body = collision.Model((), chaser_size=(1.6, 1.6))
    c = collision.path_clearances(s.params(), body, np.asarray(s.q0))
    assert c.collision(body) == collision.CHASER and c.value[collision.CHASER] == 0.0


def test_start_touching_the_chaser_body_is_a_usage_error(tmp_path: Path) -> None:
    data = paper_data()
    data["chaser"]["size"] = [1.6, 1.6]
    with pytest.raises(UsageError, match="link-chaser body"):
        scenario.load(write_scenario(tmp_path, data))
    data["chaser"]["size"] = [0.5, 0.5]
    data["obstacles"].append({"center": [0.2, 0.38], "width": 0.2, "height": 0.1})
    data["planner"] = {"margin": 0.06}
    with pytest.raises(UsageError, match="chaser body-obstacle"):
        scenario.load(write_scenario(tmp_path, data))


def test_start_outside_the_joint_range_is_a_usage_error(tmp_path: Path) -> None:
    data = paper_data()
    data["links"][1]["joint_range_deg"] = [-100.0, 100.0]
    with pytest.raises(UsageError, match=r"initial.joints_deg\[1\]"):
        scenario.load(write_scenario(tmp_path, data))


def test_joint_ranges_hold_along_the_flight(tmp_path: Path) -> None:
    data = paper_data()
    data["links"][1]["joint_range_deg"] = [-125.0, -40.0]
    s = scenario.load(write_scenario(tmp_path, data))
    p = planner.plan(s)
    theta2 = np.degrees(p.flight.q[:, 4])
    assert theta2.min() >= -125.0 and theta2.max() <= -40.0


def test_ovf_brings_a_limited_joint_to_rest_at_the_end_of_its_range(tmp_path: Path) -> None:
    """The paper path turns joint 1 to 97 deg; with its range ending at 90 deg OVF itself plans
    (the joint slows to rest at the end) and the path and the flight stay inside."""
    data = paper_data()
    ranges = [[-60.0, 90.0], [-170.0, -10.0], [-90.0, 60.0]]
    for link, r in zip(data["links"], ranges, strict=True):
        link["joint_range_deg"] = r
    free = planner.plan(scenario.load(write_scenario(tmp_path, paper_data(), "free")))
    assert np.degrees(free.attempt.path[:, 3].max()) > 95.0
    p = planner.plan(scenario.load(write_scenario(tmp_path, data)), planner="ovf")
    for rows in (p.attempt.path[:, 3:6], p.flight.q[:, 3:6]):
        deg = np.degrees(rows)
        assert (deg.min(axis=0) >= [lo for lo, _ in ranges]).all()
        assert (deg.max(axis=0) <= [hi for _, hi in ranges]).all()
    assert np.degrees(p.attempt.path[:, 3].max()) > 89.0  # it does go to the end of the range


def test_too_short_duration_names_the_shortest_feasible_one(tmp_path: Path) -> None:
    data = paper_data()
    for link in data["links"]:
        link["joint_rate_max_deg_s"] = 10.0
    with pytest.raises(planner.PlanningError, match="shortest feasible duration is") as info:
        planner.plan(scenario.load(write_scenario(tmp_path, data, "short")))
    shortest = float(str(info.value).split("shortest feasible duration is ")[1].split(" s")[0])
    assert shortest > data["trajectory"]["duration"]
    data["trajectory"]["duration"] = shortest
    p = planner.plan(scenario.load(write_scenario(tmp_path, data, "long")))
    rates = np.abs(np.diff(p.flight.q[:, 3:6], axis=0)) * p.rate
    assert np.degrees(rates.max()) <= 10.0


def test_fallback_is_deterministic_and_keeps_zero_momentum() -> None:
    s = scenario.load(WIDE)
    a, b = fallback.run(s, 5, 3000), fallback.run(s, 5, 3000)
    assert a.reached and np.array_equal(a.path, b.path)
    # Free-floating from rest: the system's centre of mass stays where it was (eq. 3, zero momentum).
    p = s.params()
    com0 = dynamics.system_com(p, a.path[0, :6])
    drift = max(float(np.hypot(*(dynamics.system_com(p, q) - com0))) for q in a.path[:, :6])
    assert drift < 1e-9
    assert a.clearances.collision(s.model()) is None
    # Zero angular momentum from the mass matrix (independent of the planner's integration), with the
    # rows as pseudo-time: central differences within each straight edge and steering step.
    q = np.unwrap(a.path[:, :6], axis=0)
    worst, scale = 0.0, 0.0
    for i in range(1, len(q) - 1):
        qd = (q[i + 1] - q[i - 1]) / 2.0
        step_a, step_b = q[i] - q[i - 1], q[i + 1] - q[i]
        if not np.allclose(step_a[3:], step_b[3:], atol=1e-12):
            continue  # a corner between two edges: the central difference spans two directions
        _, ang = dynamics.momentum(p, q[i], qd)
        arm_only = qd.copy()
        arm_only[:3] = 0.0
        _, ang_fixed = dynamics.momentum(p, q[i], arm_only)
        worst, scale = max(worst, abs(ang)), max(scale, abs(ang_fixed))
    assert scale > 1e-3
    assert worst < 1e-3 * scale


def test_planner_fallback_only_and_failure_plot(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    status, out, _ = run_host(
        [
            "plan",
            str(ROOT / "scenarios" / "paper.toml"),
            "-o",
            str(tmp_path / "f.csv"),
            "--planner",
            "fallback",
        ],
        capsys,
    )
    assert status == 0 and "planner:           fallback" in out
    png = tmp_path / "fail.png"
    stalls = write_scenario(tmp_path, ovf_stalls_data())
    status, _, err = run_host(
        ["plan", str(stalls), "-o", str(tmp_path / "x.csv"), "--planner", "ovf", "--plot", str(png)], capsys
    )
    assert status == 1 and png.stat().st_size > 10_000 and "no gamma set" in err
    assert not (tmp_path / "x.csv").exists()
    status, out, _ = run_host(["plan", str(stalls), "-o", str(tmp_path / "x.csv")], capsys)
    assert status == 0 and "planner:           fallback" in out


def test_target_inside_the_safe_zone_fails_naming_it(tmp_path: Path) -> None:
    data = paper_data()
    data["target"]["position"] = [1.28, 0.55]  # 2 cm from the obstacle's face
    data["planner"] = {"margin": 0.03}
    with pytest.raises(planner.PlanningError, match=r"safe zone"):
        planner.plan(scenario.load(write_scenario(tmp_path, data)))
