"""Tests of the cffi binding and typed layer host.dynamics against independent numpy computations."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from host import dynamics
from host.errors import DynamicsError
from host.plan import scenario

PAPER_Q0 = np.array(scenario.load(Path(__file__).parents[2] / "scenarios" / "paper.toml").q0)


def fk_numpy(p: dynamics.Params, q: np.ndarray) -> np.ndarray:
    """Eqs. (7)-(8) written out directly from Table 1, independent of the C code."""

    def rot(a: float) -> np.ndarray:
        return np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])

    r = q[:2] + rot(q[2]) @ np.array(p.mount)
    phi = q[2]
    for i, link in enumerate(p.links):
        phi += q[3 + i]
        r = r + rot(phi) @ np.array([link.length, 0.0])
    return np.array([r[0], r[1], phi])


def test_paper_initial_gripper_pose() -> None:
    p = dynamics.Params()
    pose = dynamics.gripper_pose(p, PAPER_Q0)
    # Section 4.2: (1.00, 0.55) m, -90 deg; from Table 1: (1.0009, 0.5496) m, -90.01 deg.
    assert pose[0] == pytest.approx(1.0009, abs=1e-4)
    assert pose[1] == pytest.approx(0.5496, abs=1e-4)
    assert math.degrees(pose[2]) == pytest.approx(-90.01, abs=1e-4)


def test_fk_matches_independent_numpy() -> None:
    rng = np.random.default_rng(1)
    p = dynamics.Params()
    for _ in range(50):
        q = rng.uniform(-3, 3, 6)
        np.testing.assert_allclose(dynamics.gripper_pose(p, q), fk_numpy(p, q), atol=1e-12)
        np.testing.assert_allclose(dynamics.joint_positions(p, q)[3], fk_numpy(p, q)[:2], atol=1e-12)


def test_dynamic_jacobian_predicts_zero_momentum_motion() -> None:
    """J_D dtheta is the gripper velocity of the zero-momentum free-floating motion."""
    rng = np.random.default_rng(2)
    p = dynamics.Params()
    for _ in range(20):
        q = rng.uniform(-3, 3, 6)
        dtheta = rng.uniform(-1, 1, 3)
        qd = np.concatenate([dynamics.chaser_velocity(p, q, dtheta), dtheta])
        lin, ang = dynamics.momentum(p, q, qd)
        assert np.abs(lin).max() < 1e-12 and abs(ang) < 1e-12
        h = 1e-6
        fd = (dynamics.gripper_pose(p, q + h * qd) - dynamics.gripper_pose(p, q - h * qd)) / (2 * h)
        np.testing.assert_allclose(dynamics.dynamic_jacobian(p, q) @ dtheta, fd, atol=1e-7)


def test_mass_matrix_is_spd_and_energy_matches() -> None:
    rng = np.random.default_rng(3)
    p = dynamics.Params()
    q = rng.uniform(-3, 3, 6)
    qd = rng.uniform(-1, 1, 6)
    M = dynamics.mass_matrix(p, q)
    np.testing.assert_allclose(M, M.T, atol=1e-13)
    assert np.linalg.eigvalsh(M).min() > 0
    assert dynamics.kinetic_energy(p, q, qd) == pytest.approx(0.5 * qd @ M @ qd, rel=1e-12)


def test_rk4_step_conserves_momentum_and_reports_nonfinite() -> None:
    p = dynamics.Params()
    q, qd = PAPER_Q0.copy(), np.zeros(6)
    tau = np.array([0.0, 0.0, 0.0, 0.05, -0.02, 0.01])
    for _ in range(500):
        q, qd = dynamics.rk4_step(p, q, qd, tau, 1e-3)
    lin, ang = dynamics.momentum(p, q, qd)
    assert np.abs(qd[3:]).max() > 0.01
    assert np.abs(lin).max() < 1e-12 and abs(ang) < 1e-12
    with pytest.raises(DynamicsError, match="non-finite"):
        dynamics.rk4_step(p, q, qd, [0, 0, 0, math.nan, 0, 0], 1e-3)


def test_geometry_and_pinv() -> None:
    obstacle = dynamics.Rect(center=(1.2, 0.55), width=0.12, height=0.22)
    assert dynamics.segment_rect_intersects([1.0, 0.55], [1.35, 0.55], obstacle)
    d, _on_seg, on_rect = dynamics.segment_rect_closest([1.0, 0.8], [1.4, 0.8], obstacle)
    assert d == pytest.approx(0.14)
    np.testing.assert_allclose(on_rect[1], 0.66)
    assert dynamics.point_in_rect([1.2, 0.6], obstacle)
    J = np.array([[1.0, 2.0, 0.0], [0.5, -1.0, 0.0]])
    np.testing.assert_allclose(dynamics.pinv_2xn(J, 2)[:2], np.linalg.pinv(J[:, :2]), atol=1e-12)
    assert dynamics.cond3(np.diag([4.0, 2.0, 0.5])) == pytest.approx(8.0)


def test_bad_parameters_and_shapes_are_reported() -> None:
    with pytest.raises(DynamicsError, match="must be finite and > 0"):
        dynamics.Params(mass=-1.0)
    with pytest.raises(ValueError, match="q must have 6 elements"):
        dynamics.gripper_pose(dynamics.Params(), [0.0, 1.0])
    with pytest.raises(DynamicsError, match="out of range"):
        dynamics.point_dynamic_jacobian(dynamics.Params(), PAPER_Q0, 4, 0.1)


def test_wrap_angle_is_the_shared_convention() -> None:
    """(-pi, pi]: pi stays, -pi becomes pi; arrays element-wise; same sine and cosine as the input."""
    assert dynamics.wrap_angle(math.pi) == math.pi
    assert dynamics.wrap_angle(-math.pi) == math.pi
    a = np.linspace(-50.0, 50.0, 1001)
    w = dynamics.wrap_angle(a)
    assert w.shape == a.shape
    assert np.all((w > -math.pi) & (w <= math.pi))
    np.testing.assert_allclose(np.sin(w), np.sin(a), atol=1e-12)
    np.testing.assert_allclose(np.cos(w), np.cos(a), atol=1e-12)
