"""Free-floating simulation of the smoothed gripper reference (eq. 10, zero momentum), collision check."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from host._shared import ffi, lib
from host.errors import DynamicsError
from host.plan import collision, config, ovf, smoothing
from host.plan.scenario import Scenario

Array = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Flight:
    """The simulated system at the output rate."""

    t: Array  # (n + 1,)
    reference: Array  # (n + 1) x 6: x, y, psi, vx, vy, omega of the gripper reference
    q: Array  # (n + 1) x 6: x_ch, y_ch, psi_ch, theta1..3
    clearances: collision.Clearances  # per kind, rows of the internal grid
    row_time: float  # s, time between two rows of that grid
    final_err: tuple[float, float, float]  # target - simulated gripper at t_f
    tracking_err: float  # largest |FK(q) - reference| in position (m)

    @property
    def min_clearance(self) -> float:
        """m, smallest link-obstacle clearance (inf without obstacles)."""
        return self.clearances.value[collision.OBSTACLE]

    def worst_time(self, kind: int = collision.OBSTACLE) -> float:
        """s, when the closest approach of that kind occurs."""
        return self.clearances.row[kind] * self.row_time


def follow(
    s: Scenario, path: smoothing.SmoothPath, rate: float, n: int, max_step: float = config.FOLLOW_MAX_STEP
) -> Flight:
    """Integrates thd = J_D^-1 ([v_g; w_g]_ref + k (pose_ref - pose)) with RK4, sampled at the output rate.

    RK4 steps of at most max_step (RK4 of the feedback term
    needs k h < 2.8): several output intervals per step at high rates (rows in
    between by cubic Hermite interpolation), output intervals split at low ones.
    """
    sub = max(1, math.ceil((1.0 / rate) / max_step - 1e-9))
    n_int = n * sub
    h = 1.0 / (rate * sub)
    per_step = max(1, math.floor(max_step / h + 1e-9))  # intervals per RK4 step
    t_f = n / rate
    # The reference on the half-interval grid, only where the C loop reads it:
    # every interval end, and the midpoints of the RK4 steps (per_step intervals).
    ref_half = np.full((2 * n_int + 1, 6), np.nan)
    ref_half[::2] = smoothing.reference(path, np.arange(n_int + 1, dtype=np.float64) * h, t_f)
    starts = np.arange(0, n_int, per_step)
    mids = 2 * starts + np.minimum(per_step, n_int - starts)
    odd = mids[mids % 2 == 1]
    if odd.size:
        ref_half[odd] = smoothing.reference(path, odd * (0.5 * h), t_f)
    q_int = np.empty((n_int + 1, 6), dtype=np.float64)
    params = ovf.c_params(s)
    q0 = np.ascontiguousarray(s.q0, dtype=np.float64)
    st = lib.ovf_follow(
        params,
        ffi.from_buffer("double[]", q0),
        n_int,
        h,
        per_step,
        ffi.from_buffer("double[]", ref_half),
        config.FOLLOW_GAIN,
        ffi.from_buffer("double[]", q_int),
    )
    if st != lib.FFD_OK:
        raise DynamicsError(
            "the free-floating simulation of the smoothed reference failed "
            "(dynamic Jacobian singular along the path)"
        )
    q_out = np.ascontiguousarray(q_int[::sub])
    reference = np.ascontiguousarray(ref_half[:: 2 * sub])
    # Collisions are checked on every internal row, not only the output rows.
    clearances = collision.path_clearances(s.params(), s.model(), q_int)
    poses = gripper_poses(s, q_out)
    final = poses[-1]
    err_psi = float(np.angle(np.exp(1j * (s.target_orientation - final[2]))))
    track = float(np.max(np.hypot(poses[:, 0] - reference[:, 0], poses[:, 1] - reference[:, 1])))
    track = max(track, float(np.max(np.abs(poses[:, 2] - reference[:, 2]))) * config.ORIENTATION_WEIGHT)
    if not math.isfinite(track):
        track = math.inf
    return Flight(
        t=np.arange(n + 1, dtype=np.float64) / rate,
        reference=reference,
        q=q_out,
        clearances=clearances,
        row_time=h,
        final_err=(s.target_position[0] - final[0], s.target_position[1] - final[1], err_psi),
        tracking_err=track,
    )


def gripper_poses(s: Scenario, q: Array) -> Array:
    """Forward kinematics [x_g, y_g, psi_g] of every row of q (eqs. 7-8)."""
    qa = np.ascontiguousarray(q, dtype=np.float64).reshape(-1, 6)
    out = np.empty((len(qa), 3), dtype=np.float64)
    lib.ovf_gripper_poses(
        ovf.c_params(s), ffi.from_buffer("double[]", qa), len(qa), ffi.from_buffer("double[]", out)
    )
    return out
