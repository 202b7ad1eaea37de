"""The planner's C core (host/chelper/ovf.c) against eqs. (11)-(21) evaluated independently and ffd.h."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt
import pytest
from plan_helpers import PAPER

from host._shared import ffi, lib
from host.dynamics import (
    Params,
    dynamic_jacobian,
    joint_positions,
    point_dynamic_jacobian,
    segment_rect_closest,
)
from host.dynamics import Rect as FfdRect
from host.plan import config, ovf, scenario, smoothing

Array = npt.NDArray[np.float64]
P = Params()
S = scenario.load(PAPER)
Q0 = np.array(S.q0)
K = S.ovf


def _problem(
    obstacles: list[tuple[tuple[float, float], float, float, float]], target: tuple[float, ...]
) -> Any:
    setting = ovf.Setting("kinematic", 1.0, config.DYNAMIC_STEP, config.STEP_POSITION, config.STEP_ANGLE)
    pr = ovf.make_problem(S, setting, 100, 0)
    pr.shape.n_obstacles = len(obstacles)
    for i, (c, w, h, a) in enumerate(obstacles):
        pr.shape.obstacles[i].center = list(c)
        pr.shape.obstacles[i].width, pr.shape.obstacles[i].height, pr.shape.obstacles[i].angle = w, h, a
    pr.target = list(target)
    return pr


def _rates(pr: Any, q: Array, gamma: list[int]) -> tuple[Array, Any]:
    th = np.zeros(3)
    f = ffi.new("ovf_forces *")
    g = ffi.new("int[8]", gamma + [1] * (8 - len(gamma)))
    qa = np.ascontiguousarray(q, dtype=np.float64)
    out = lib.ovf_desired_rates(pr, g, ffi.from_buffer("double[]", qa), ffi.from_buffer("double[]", th), f)
    assert out == lib.FFD_OK
    return th, f


def _gripper(q: Array) -> Array:
    tip: Array = joint_positions(P, q)[3]
    return tip


def test_free_space_rates_move_the_gripper_by_eqs_12_13() -> None:
    """No obstacles: J_D thd_des = g_v [F_a; tau_a] with eqs. (12)-(13) and the wrapped-error sign."""
    target = (1.2, 0.7, math.radians(-90.0) + 0.3)
    pr = _problem([], target)
    th, _ = _rates(pr, Q0, [])
    v = dynamic_jacobian(P, Q0) @ th
    rg = _gripper(Q0)
    e = np.array(target[:2]) - rg
    dist = float(np.linalg.norm(e))
    fa = K["gA1"] * (math.exp(-K["gA2"] * dist) + K["gA3"]) * e / dist
    psi_g = float(Q0[2:].sum())
    dpsi = target[2] - psi_g
    ta = K["gA1"] * (math.exp(-K["gA4"] * abs(dpsi)) + K["gA5"]) * math.copysign(1.0, dpsi)
    assert np.allclose(v, K["gv"] * np.array([fa[0], fa[1], ta]), rtol=1e-9, atol=1e-9)


def test_orientation_torque_sign_uses_the_wrapped_error() -> None:
    """psi_T - psi_g = +350 deg is -10 deg wrapped: the torque turns the gripper clockwise (eq. 13)."""
    psi_g = float(Q0[2:].sum())
    pr = _problem([], (*_gripper(Q0), psi_g + math.radians(350.0)))
    _, f = _rates(pr, Q0, [])
    assert f.FA[2] < 0.0
    expected = K["gA1"] * (math.exp(-K["gA4"] * math.radians(10.0)) + K["gA5"])
    assert f.FA[2] == pytest.approx(-expected, rel=1e-9)


def test_attraction_switches_off_next_to_a_blocking_obstacle() -> None:
    """eq. (11): F_A = 0 when d_i <= d_a and the segment r_g p_T crosses the obstacle; else F_a."""
    rg = _gripper(Q0)
    blocking = ((rg[0] + 0.05 + 0.03, rg[1]), 0.06, 0.3, 0.0)  # face 5 cm from the gripper, on the way
    pr = _problem([blocking], (rg[0] + 0.3, rg[1], -math.pi / 2))
    _, f = _rates(pr, Q0, [1])
    assert f.blocked[0] == 1 and f.d[0] <= K["da"]
    assert f.attraction_off == 1 and f.FA[0] == 0.0 and f.FA[1] == 0.0 and f.FA[2] == 0.0
    # Same obstacle, target on this side: attraction on.
    pr = _problem([blocking], (rg[0] - 0.1, rg[1], -math.pi / 2))
    _, f = _rates(pr, Q0, [1])
    assert f.blocked[0] == 0 and f.attraction_off == 0 and f.FA[0] < 0.0


@pytest.mark.parametrize("gamma", [-1, 1])
@pytest.mark.parametrize("blocked", [False, True])
def test_repulsive_force_follows_eqs_14_to_20(gamma: int, blocked: bool) -> None:
    rg = _gripper(Q0)
    rect = ((rg[0] + 0.04 + 0.03, rg[1] + 0.1), 0.06, 0.3, 0.2)
    target = (rg[0] + 0.3, rg[1] + 0.1, -math.pi / 2) if blocked else (rg[0] - 0.2, rg[1], -math.pi / 2)
    pr = _problem([rect], target)
    _, f = _rates(pr, Q0, [gamma])
    # Closest points recomputed with the shared geometry, link by link.
    pts = joint_positions(P, Q0)
    r = FfdRect(rect[0], rect[1], rect[2], rect[3])
    best = min(((*segment_rect_closest(pts[j], pts[j + 1], r), j + 1) for j in range(3)), key=lambda t: t[0])
    d, p_r, p_d, link = best
    assert f.d[0] == pytest.approx(d, abs=1e-12) and f.link[0] == link
    assert bool(f.blocked[0]) == blocked
    u = K["gP"] / 2 * (1 / d - 1 / K["d0"]) ** 2  # eq. (15)
    eta = (p_r - p_d) / d  # away from the obstacle
    zeta = gamma * np.array([-eta[1], eta[0]])  # eq. (17)
    c = -math.atan(K["gw"] * (d - K["dv"])) / (0.5 * math.pi) if blocked else 1.0  # eq. (19)
    v = c * eta + K["gh"] * zeta
    e = math.hypot(target[0] - rg[0], target[1] - rg[1])
    fr = K["gR1"] * (-math.exp(-K["gR2"] * e) + K["gR3"]) * u * v / np.linalg.norm(v)  # eq. (20)
    assert np.allclose([f.FR[0][0], f.FR[0][1]], fr, rtol=1e-9, atol=1e-12)
    # eq. (21): its rates are J_Di^# g_v F_R, joints beyond the link not moved.
    s = float(np.linalg.norm(p_r - pts[link - 1]))
    jd = point_dynamic_jacobian(P, Q0, link, s)[:, :link]
    expected = np.zeros(3)
    expected[:link] = np.linalg.pinv(jd) @ (K["gv"] * fr)
    assert np.allclose(list(f.th_rep), expected, rtol=1e-7, atol=1e-9)


def test_kinematic_step_lands_on_the_target() -> None:
    """Close to p_T, the kinematic step ends within tolerance instead of chattering around it."""
    rg = _gripper(Q0)
    psi_g = float(Q0[2:].sum())
    a = ovf.run(
        S.__class__(
            **{
                **S.__dict__,
                "obstacles": (),
                "target_position": (rg[0] + 3e-3, rg[1] - 2e-3),
                "target_orientation": psi_g + 0.01,
            }
        ),
        1,
        ovf.Setting("kinematic", 1.0, config.DYNAMIC_STEP, config.STEP_POSITION, config.STEP_ANGLE),
    )
    assert a.reached
    assert a.steps < 30
    assert math.hypot(a.final_err[0], a.final_err[1]) < S.tol_position


def test_collision_stops_the_loop() -> None:
    """A target straight through an obstacle with attraction only (no repulsion) ends in OVF_COLLISION."""
    rg = _gripper(Q0)
    data = {**S.__dict__}
    data["ovf"] = {**S.ovf, "gR1": 0.0, "da": 0.0}
    data["target_position"] = (rg[0] + 0.3, rg[1])
    from host.plan.scenario import Obstacle

    data["obstacles"] = (Obstacle((rg[0] + 0.15, rg[1]), 0.05, 0.4, 0.0),)
    a = ovf.run(S.__class__(**data), 1, ovf.Setting("kinematic", 1.0, 5e-3, 1e-3, 2e-3))
    assert a.outcome == lib.OVF_COLLISION
    assert a.min_clearance <= 0.0


def test_gamma_of_eq_18() -> None:
    for m in range(1, 6):
        seen = set()
        for z in range(1, 2**m + 1):
            g = tuple(int(lib.ovf_gamma(z, i)) for i in range(1, m + 1))
            expect = tuple((-1) ** ((z + 2 ** (i - 1) - 1) // 2 ** (i - 1)) for i in range(1, m + 1))
            assert g == expect
            seen.add(g)
        assert len(seen) == 2**m


def test_spline_reference_in_c_matches_the_numpy_spline() -> None:
    """smoothing.reference (C) = pose(u(t)) of SmoothPath.evaluate (numpy) and its chain-rule velocity."""
    setting = ovf.Setting("kinematic", 1.0, config.DYNAMIC_STEP, config.STEP_POSITION, config.STEP_ANGLE)
    a = ovf.run(S, 1, setting)
    path = smoothing.smooth(a.path[:, 6:9])
    t = np.linspace(-1.0, 17.0, 2001)
    ref = smoothing.reference(path, t, 16.0)
    u, du = smoothing.time_law(t, 16.0)
    pose, slope = path.evaluate_both(u)
    assert np.allclose(ref[:, :3], pose, atol=1e-12)
    assert np.allclose(ref[:, 3:], slope * du[:, None], atol=1e-12)
    # Zero speed at both ends, ends held exactly.
    assert np.allclose(ref[[0, -1], 3:], 0.0, atol=1e-15)
    assert np.allclose(ref[0, :3], a.path[0, 6:9], atol=1e-12)
    assert np.allclose(ref[-1, :3], a.path[-1, 6:9], atol=1e-12)
    # Velocity is the time derivative of the pose (central differences).
    tc = np.linspace(0.5, 15.5, 301)
    dt = 1e-5
    num = (
        smoothing.reference(path, tc + dt, 16.0)[:, :3] - smoothing.reference(path, tc - dt, 16.0)[:, :3]
    ) / (2 * dt)
    assert np.allclose(smoothing.reference(path, tc, 16.0)[:, 3:], num, atol=1e-6)


def test_natural_spline_interpolates_and_is_natural() -> None:
    u = np.linspace(0.0, 1.0, 50) ** 1.3
    y = np.column_stack((np.sin(3 * u), np.cos(2 * u), u**3))
    m = smoothing._natural_second_derivatives(u, y)
    path = smoothing.SmoothPath(u, y, m, 0.0, 1.0, 0.0)
    assert np.allclose(path.evaluate(u), y, atol=1e-13)
    assert np.allclose(m[[0, -1]], 0.0)
    # C2: second derivative continuous means the tridiagonal equations hold;
    # check against a dense solve of the same system.
    n = len(u)
    h = np.diff(u)
    a = np.zeros((n - 2, n - 2))
    for k in range(n - 2):
        a[k, k] = 2 * (h[k] + h[k + 1])
        if k > 0:
            a[k, k - 1] = h[k]
        if k < n - 3:
            a[k, k + 1] = h[k + 1]
    rhs = 6 * ((y[2:] - y[1:-1]) / h[1:, None] - (y[1:-1] - y[:-2]) / h[:-1, None])
    assert np.allclose(m[1:-1], np.linalg.solve(a, rhs), rtol=1e-9, atol=1e-9)
