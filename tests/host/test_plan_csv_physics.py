"""The CSV is physically consistent: FK of joints + chaser gives x, y, psi; the motion keeps zero momentum."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import numpy.typing as npt
import pytest
from plan_helpers import PAPER, run_host

from host.dynamics import Link, Params, gripper_pose, momentum, system_com
from host.plan import scenario

Array = npt.NDArray[np.float64]


@pytest.fixture(scope="module")
def table(tmp_path_factory: pytest.TempPathFactory) -> Array:
    out = tmp_path_factory.mktemp("phys") / "traj.csv"
    from host import cli

    assert cli.main(["plan", str(PAPER), "-o", str(out)]) == 0
    data: Array = np.loadtxt(out, delimiter=",", skiprows=1)
    return data


def _params() -> Params:
    s = scenario.load(PAPER)
    links = tuple(Link(k.length, k.mass, k.com, k.inertia) for k in s.links)
    return Params(s.chaser_mass, s.chaser_inertia, s.mount, (links[0], links[1], links[2]))


def _q(row: Array) -> Array:
    """CSV row -> q = [x_ch, y_ch, psi_ch, theta1..3]."""
    return np.concatenate((row[7:10], row[4:7]))


def test_forward_kinematics_reproduces_gripper_columns(table: Array) -> None:
    p = _params()
    for row in table[::7]:
        pose = gripper_pose(p, _q(row))
        assert np.allclose(pose, row[1:4], atol=1e-7), (row[0], pose, row[1:4])


def test_system_centre_of_mass_stays_put(table: Array) -> None:
    """Zero linear momentum: the CoM of chaser + arm does not move (section 2)."""
    p = _params()
    com0 = system_com(p, _q(table[0]))
    drift = max(float(np.linalg.norm(system_com(p, _q(r)) - com0)) for r in table[::11])
    assert drift < 1e-9
    # While the chaser itself does move, by centimetres.
    assert np.ptp(table[:, 7]) > 0.01


def test_angular_momentum_is_zero(table: Array) -> None:
    """Zero angular momentum, from central differences of the CSV columns."""
    p = _params()
    h = table[1, 0] - table[0, 0]
    worst, scale = 0.0, 0.0
    for i in range(1, len(table) - 1, 13):
        q = _q(table[i])
        qd = (_q(table[i + 1]) - _q(table[i - 1])) / (2 * h)
        _, ang = momentum(p, q, qd)
        # The same joint motion on a chaser held still would carry this much.
        arm_only = qd.copy()
        arm_only[:3] = 0.0
        _, ang_fixed = momentum(p, q, arm_only)
        worst = max(worst, abs(ang))
        scale = max(scale, abs(ang_fixed))
    assert scale > 0.01
    assert worst < 1e-5 * scale


def test_angles_are_unwrapped(table: Array) -> None:
    for col in (3, 4, 5, 6, 9):
        assert np.max(np.abs(np.diff(table[:, col]))) < 0.05


def test_csv_text_has_the_exact_header(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "h.csv"
    assert run_host(["plan", str(PAPER), "-o", str(out), "--rate", "50"], capsys)[0] == 0
    assert out.read_text().split("\n", 1)[0] == "t,x,y,psi,theta1,theta2,theta3,x_ch,y_ch,psi_ch"
