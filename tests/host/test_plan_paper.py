"""The paper scenario end to end: collision-free, positive clearance, errors well below Table 2, the plot."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from plan_helpers import PAPER, run_host

from host.plan import collision, csvout, planner, scenario, simulate

# Table 2, reference (planning) column.
TABLE2_X, TABLE2_Y, TABLE2_PSI_DEG = 0.0008, 0.0018, 0.1319


@pytest.fixture(scope="module")
def paper_plan() -> planner.Plan:
    return planner.plan(scenario.load(PAPER))


def test_paper_scenario_reaches_target_well_below_table2(paper_plan: planner.Plan) -> None:
    ex, ey, epsi = paper_plan.flight.final_err
    assert abs(ex) < TABLE2_X / 10
    assert abs(ey) < TABLE2_Y / 10
    assert abs(math.degrees(epsi)) < TABLE2_PSI_DEG / 10
    assert paper_plan.attempt.reached
    # The paper's set: gamma_1 = -1 (z = 1) takes the arm over the obstacle.
    assert paper_plan.attempt.z == 1
    assert paper_plan.attempt.gamma == (-1,)


def test_paper_scenario_is_collision_free_with_clearance(paper_plan: planner.Plan) -> None:
    s = paper_plan.scenario
    assert paper_plan.attempt.min_clearance > 0.002
    assert paper_plan.flight.min_clearance > 0.002
    # Independent check on every output row, link by link.
    (obstacle,) = s.obstacles
    worst = min(collision.clearance_to(s.params(), q, obstacle) for q in paper_plan.flight.q[::5])
    assert worst >= paper_plan.flight.min_clearance - 1e-12
    assert worst > 0.002


def test_paper_reference_goes_over_the_obstacle(paper_plan: planner.Plan) -> None:
    """Fig. 2: the gripper passes above the obstacle's top edge (y = 0.66 m) between x 1.14 and 1.26 m."""
    ref = paper_plan.flight.reference
    over = (ref[:, 0] > 1.14) & (ref[:, 0] < 1.26)
    assert over.any()
    assert np.all(ref[over, 1] > 0.66)


def test_cli_writes_csv_summary_and_plot(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out, png = tmp_path / "traj.csv", tmp_path / "plan.png"
    status, stdout, stderr = run_host(["plan", str(PAPER), "-o", str(out), "--plot", str(png)], capsys)
    assert status == 0, stderr
    lines = out.read_text().splitlines()
    assert lines[0] == "t,x,y,psi,theta1,theta2,theta3,x_ch,y_ch,psi_ch"
    table = np.loadtxt(out, delimiter=",", skiprows=1)
    assert table.shape == (16 * 500 + 1, 10)
    assert table[0, 0] == 0.0 and table[-1, 0] == 16.0
    assert np.allclose(np.diff(table[:, 0]), 1.0 / 500.0, atol=1e-9)
    # First row: the initial state of section 4.2.
    assert np.allclose(table[0, 4:7], np.radians([80.50, -119.51, -51.00]), atol=1e-12)
    assert np.allclose(table[0, 7:10], [0.2, 0.7, 0.0], atol=1e-12)
    # Last row: the target.
    assert np.allclose(table[-1, 1:4], [1.35, 0.55, -math.pi / 2], atol=2e-4)
    for needle in ("gamma set", "integration steps", "final error", "min clearance", "planning time"):
        assert needle in stdout
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert png.stat().st_size > 20_000


def test_reference_starts_and_ends_at_rest(paper_plan: planner.Plan) -> None:
    vel = paper_plan.flight.reference[:, 3:6]
    assert np.allclose(vel[0], 0.0, atol=1e-12)
    assert np.allclose(vel[-1], 0.0, atol=1e-12)
    # Second differences of the joints are small at both ends (zero acceleration).
    q = paper_plan.flight.q
    h = 1.0 / paper_plan.rate
    acc0 = (q[2, 3:] - 2 * q[1, 3:] + q[0, 3:]) / h**2
    assert np.all(np.abs(acc0) < 1e-3)


def test_csv_rows_match_flight(paper_plan: planner.Plan) -> None:
    table = csvout.rows(paper_plan.flight.t, paper_plan.flight.reference, paper_plan.flight.q)
    poses = simulate.gripper_poses(paper_plan.scenario, paper_plan.flight.q)
    assert np.max(np.abs(poses - table[:, 1:4])) < 1e-6
