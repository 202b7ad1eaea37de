"""The simulated free-floating plant: eq. (4) via the shared C dynamics, current-loop lag, friction, tilt."""

from __future__ import annotations

import math
from typing import Any

from hil.disturb import Disturbances
from host._shared import ffi, lib

SUBSTEP_S = 0.002  # RK4 step of eq. (4); each SYNC period is split into equal steps no longer than this


class Plant:
    """State q, qd of eq. (1)-(2); advanced only by step(), i.e. by nominal periods on the firmware's SYNC.

    Per step, for each RK4 sub-step: the joint torque follows the drives' commands through a first-order
    current-loop lag, harmonic-drive friction opposes the joint rates (smoothed Coulomb + viscous, held
    constant over the sub-step), the table tilt pushes the chaser CoM with a constant force, and one
    ffd_rk4_step of eq. (4) integrates. Everything else (the drives' torque limits, encoder quantisation)
    is the drives' business (hil/cia402.py).
    """

    def __init__(self, q0: list[float], dist: Disturbances, params: Any = None) -> None:
        if params is None:
            params = ffi.new("ffd_params *")
            lib.ffd_params_paper(params)
        self.p = params
        self.q = ffi.new("double[6]", q0)
        self.qd = ffi.new("double[6]")
        self.Q = ffi.new("double[6]")
        self.tau = [0.0, 0.0, 0.0]  # torque the current loops deliver now, N m at the joints
        self.d = dist
        ang = math.radians(dist.tilt_direction_deg)
        self.Q[0] = dist.tilt_force_n * math.cos(ang)
        self.Q[1] = dist.tilt_force_n * math.sin(ang)
        self.t = 0.0
        self.steps = 0
        self._pose = ffi.new("double[3]")
        self._pts = ffi.new("double[8]")

    def step(self, tau_cmd: list[float], h: float) -> None:
        """Advance by h seconds (one SYNC period) with the drives' torque commands held."""
        n = max(1, math.ceil(h / SUBSTEP_S - 1e-9))
        hs = h / n
        lag = self.d.current_lag_s
        a = 1.0 if lag <= 0 else 1.0 - math.exp(-hs / lag)
        a2 = 1.0 if lag <= 0 else 1.0 - math.exp(-hs / (2 * lag))  # to the sub-step's midpoint
        fc, fv, vs = self.d.coulomb_nm, self.d.viscous_nms, self.d.friction_vel_rad_s
        q, qd, Q, tau = self.q, self.qd, self.Q, self.tau
        for _ in range(n):
            for j in range(3):
                mid = tau[j] + a2 * (tau_cmd[j] - tau[j])  # the lagged torque held at its mid-step value
                tau[j] += a * (tau_cmd[j] - tau[j])
                w = qd[3 + j]
                Q[3 + j] = mid - fc * math.tanh(w / vs) - fv * w if vs > 0 else mid - fv * w
            st = lib.ffd_rk4_step(self.p, q, qd, Q, hs)
            if st != lib.FFD_OK:
                raise FloatingPointError(f"plant: ffd_rk4_step failed with status {st} at t={self.t:.4f}")
        self.t += h
        self.steps += 1

    def theta(self, j: int) -> float:
        return float(self.q[3 + j])

    def dtheta(self, j: int) -> float:
        return float(self.qd[3 + j])

    def gripper_pose(self) -> tuple[float, float, float]:
        lib.ffd_gripper_pose(self.p, self.q, self._pose)
        return float(self._pose[0]), float(self._pose[1]), float(self._pose[2])

    def chaser_pose(self) -> tuple[float, float, float]:
        return float(self.q[0]), float(self.q[1]), float(self.q[2])

    def state(self) -> list[float]:
        return [float(self.q[i]) for i in range(6)] + [float(self.qd[i]) for i in range(6)]
