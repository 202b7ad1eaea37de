"""Firmware C code vs the same computation in numpy through the cffi binding: eq. (23), PID, traj hash."""

from __future__ import annotations

import hashlib
import math
import struct
from typing import Any

import numpy as np
import pytest

from hil.paths import SCENARIO
from host import _shared, dynamics
from host.plan import scenario

ffi: Any = _shared.ffi
lib: Any = _shared.lib

PAPER_Q0 = np.array(scenario.load(SCENARIO).q0)


def wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi if not -math.pi < a <= math.pi else a


def eq23_numpy(
    p: dynamics.Params,
    q: np.ndarray,
    pose: np.ndarray,
    ref: np.ndarray,
    vref: np.ndarray,
    gc: float,
    ff: bool,
) -> tuple[np.ndarray, float]:
    """Eq. (23) with the reference-velocity feed-forward, in numpy with J_D from ffd_dynamic_jacobian."""
    jd = dynamics.dynamic_jacobian(p, q)
    err = ref - pose
    err[2] = wrap(float(err[2]))
    v = gc * err + (vref if ff else 0.0)
    return np.linalg.solve(jd, v), float(np.linalg.cond(jd, 2))


def eq23_c(
    p: dynamics.Params,
    q: np.ndarray,
    pose: np.ndarray,
    ref: np.ndarray,
    vref: np.ndarray,
    gc: float,
    ff: bool,
    cond_max: float = 100.0,
) -> tuple[int, np.ndarray, float, np.ndarray]:
    w = ffi.new("double[3]")
    cond = ffi.new("double *")
    err = ffi.new("double[3]")
    st = lib.fw_control_law(
        p.c, list(q), list(pose), list(ref), list(vref), gc, int(ff), cond_max, w, cond, err
    )
    return int(st), np.array(list(w)), float(cond[0]), np.array(list(err))


@pytest.mark.parametrize("ff", [True, False])
def test_eq23_matches_numpy_over_configurations(ff: bool) -> None:
    p = dynamics.Params()
    rng = np.random.default_rng(23)
    checked = 0
    for _ in range(200):
        q = PAPER_Q0 + np.concatenate([rng.normal(0, 0.2, 3), rng.normal(0, 0.6, 3)])
        pose = dynamics.gripper_pose(p, q)
        ref = pose + rng.normal(0, [0.02, 0.02, 0.05])
        vref = rng.normal(0, [0.05, 0.05, 0.1])
        gc = float(rng.uniform(0.5, 5.0))
        w_np, cond_np = eq23_numpy(p, q, pose, ref, vref, gc, ff)
        st, w_c, cond_c, err_c = eq23_c(p, q, pose, ref, vref, gc, ff, cond_max=1e6)
        assert st == lib.FFD_OK
        assert cond_c == pytest.approx(cond_np, rel=1e-6)
        np.testing.assert_allclose(w_c, w_np, rtol=1e-9, atol=1e-9 * max(1.0, float(np.abs(w_np).max())))
        np.testing.assert_allclose(err_c[:2], (ref - pose)[:2], rtol=0, atol=1e-15)
        checked += 1
    assert checked == 200


def test_eq23_paper_start_and_singularity() -> None:
    p = dynamics.Params()
    pose = dynamics.gripper_pose(p, PAPER_Q0)
    ref = pose + np.array([0.01, -0.02, 0.03])
    vref = np.array([0.02, 0.0, -0.01])
    w_np, _ = eq23_numpy(p, PAPER_Q0, pose, ref, vref, 2.0, True)
    st, w_c, cond_c, _ = eq23_c(p, PAPER_Q0, pose, ref, vref, 2.0, True)
    assert st == lib.FFD_OK
    np.testing.assert_allclose(w_c, w_np, rtol=1e-10)
    assert 5.0 < cond_c < 20.0
    # Near the dynamic singularity the firmware refuses (FW_FAULT_SINGULAR); numpy agrees on cond.
    q = PAPER_Q0.copy()
    q[4] = -3.0
    st, w_c, cond_c, _ = eq23_c(p, q, pose, ref, vref, 2.0, True, cond_max=100.0)
    assert st == lib.FFD_SINGULAR
    assert np.all(w_c == 0.0)
    assert cond_c == pytest.approx(float(np.linalg.cond(dynamics.dynamic_jacobian(p, q), 2)), rel=1e-6)
    assert cond_c > 100.0


def test_orientation_error_wraps() -> None:
    p = dynamics.Params()
    pose = dynamics.gripper_pose(p, PAPER_Q0)
    pose[2] = 3.1
    ref = pose.copy()
    ref[2] = -3.1
    st, w_c, _, err = eq23_c(p, PAPER_Q0, pose, ref, np.zeros(3), 1.0, True)
    assert st == lib.FFD_OK
    assert err[2] == pytest.approx(2 * math.pi - 6.2, abs=1e-12)
    w_np, _ = eq23_numpy(p, PAPER_Q0, pose, ref, np.zeros(3), 1.0, True)
    np.testing.assert_allclose(w_c, w_np, rtol=1e-10)


def pid_numpy(
    e: np.ndarray, de: np.ndarray, dt: float, kp: float, ki: float, kd: float, imax: float, umax: float
) -> list[float]:
    """The firmware's PID (section 3.5) with clamped, conditional integration, written independently."""
    integ, out = 0.0, []
    lim = imax / ki
    for ek, dek in zip(e, de, strict=True):
        u_p = kp * ek + kd * dek
        u = u_p + ki * integ
        sat = abs(u) > umax
        if not (sat and ek * u > 0):
            integ = min(max(integ + ek * dt, -lim), lim)
            u = u_p + ki * integ
        out.append(min(max(u, -umax), umax))
    return out


def test_pid_matches_numpy() -> None:
    rng = np.random.default_rng(4)
    e = np.cumsum(rng.normal(0, 0.02, 3000))
    de = rng.normal(0, 0.5, 3000)
    pid = ffi.new(
        "fw_pid *", {"kp": 30.0, "ki": 10.0, "kd": 3.0, "i_max": 2.0, "out_max": 5.0, "integral": 0.0}
    )
    sat = ffi.new("int *")
    c_out = [lib.fw_pid_step(pid, float(a), float(b), 0.002, sat) for a, b in zip(e, de, strict=True)]
    np.testing.assert_allclose(
        c_out, pid_numpy(e, de, 0.002, 30.0, 10.0, 3.0, 2.0, 5.0), rtol=1e-12, atol=1e-12
    )
    assert max(abs(u) for u in c_out) == pytest.approx(5.0)


def test_trajectory_hash_matches_hashlib() -> None:
    """Host and firmware agree on the stored trajectory's format and hash (firmware/traj.h)."""
    n = 200
    t = np.arange(n) / 500.0
    samples = np.column_stack([t] + [np.sin(t + k) for k in range(9)])
    buf = ffi.new("uint8_t[]", lib.traj_image_size(n))
    out_len = ffi.new("size_t *")
    flat = ffi.new("double[]", samples.reshape(-1).tolist())
    assert lib.traj_encode(500, n, flat, buf, len(buf), out_len) == lib.TRAJ_OK
    img = bytes(ffi.buffer(buf, out_len[0]))
    assert img[:4] == b"OVFT"
    assert struct.unpack_from("<HHIIHH", img, 4) == (1, 64, 500, n, 10, 80)
    assert img[64:] == samples.astype("<f8").tobytes()
    assert img[32:64] == hashlib.sha256(img[:32] + img[64:]).digest()
    h = ffi.new("traj_header *")
    assert lib.traj_validate(buf, out_len[0], 500, h) == lib.TRAJ_OK
    assert lib.traj_id(h.hash) == int.from_bytes(img[32:40], "little")
