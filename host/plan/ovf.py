"""Typed wrapper over the C OVF core (host/chelper/ovf.c): builds the problem, runs one attempt."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from host._shared import ffi, lib
from host.plan import collision, config
from host.plan.scenario import OVF_KEYS, Scenario

Array = npt.NDArray[np.float64]

OUTCOMES = {
    lib.OVF_REACHED: "reached the target",
    lib.OVF_COLLISION: "a link hit an obstacle",  # other kinds: Attempt.reason
    lib.OVF_BUDGET: "step budget exhausted",
    lib.OVF_STALLED: "stalled (no progress towards the target)",
    lib.OVF_NUMERIC: "singular dynamic Jacobian or non-finite state",
    lib.OVF_BAD_ARG: "invalid problem",
    lib.OVF_JOINT_LIMIT: "a joint reached the end of its range",
    lib.OVF_INFEASIBLE: "no free arm configuration puts the gripper at the target",
}


def gamma_set(z: int, m: int) -> tuple[int, ...]:
    """gamma_1..gamma_m of the z-th set, eq. (18)."""
    return tuple(int(lib.ovf_gamma(z, i + 1)) for i in range(m))


def c_params(s: Scenario) -> Any:
    """The scenario's ffd_params (chaser and links)."""
    return s.params().c


@dataclass(frozen=True)
class Setting:
    """One point of the search: mode, overall gain scale (multiplies g_v) and step."""

    mode: str  # "kinematic", "dynamic" or "fallback" (the RRT of host/plan/fallback.py)
    gain_scale: float
    h: float  # s, dynamic RK4 step
    step_pos: float  # m, kinematic step
    step_ang: float  # rad, kinematic step
    seed: int = 0  # fallback only
    detail: str = ""  # fallback only: what the run used
    iterations: int = 0  # fallback only: tree edges used of the step budget
    torque_blocked: bool = False  # eq. (11) switches off F_A only; tau_A goes on acting (ovf_problem)

    @property
    def planner(self) -> str:
        return "fallback" if self.mode == "fallback" else "ovf"

    def describe(self) -> str:
        if self.mode == "fallback":
            return f"RRT-Connect in joint space under zero momentum, seed {self.seed}, {self.detail}"
        torque = ", tau_A acting while eq. (11) switches F_A off" if self.torque_blocked else ""
        if self.mode == "kinematic":
            return (
                f"kinematic limit (g_u -> inf), step {self.step_pos * 1e3:g} mm / "
                f"{self.step_ang * 1e3:g} mrad per step{torque}"
            )
        return (
            f"dynamic loop eqs. (21)-(22)-(4), g_v = {self.gain_scale:g} x printed, "
            f"RK4 step {self.h * 1e3:g} ms{torque}"
        )


@dataclass(frozen=True)
class Attempt:
    """The result of one run of the planning loop for one gamma set and setting."""

    z: int
    gamma: tuple[int, ...]
    setting: Setting
    outcome: int
    steps: int
    path: Array  # (steps + 1) x 9: q[6], pose[3]
    min_clearance: float
    best_pos_err: float
    best_psi_err: float
    final_err: tuple[float, float, float]
    plan_time: float
    clearances: collision.Clearances  # per kind along the path
    collision_kind: int | None  # the kind that stopped the loop on OVF_COLLISION
    why: str = ""  # the limiting constraint in words, when the outcome alone does not say it

    @property
    def reached(self) -> bool:
        return self.outcome == int(lib.OVF_REACHED)

    @property
    def reason(self) -> str:
        if self.why:
            return self.why
        kind = self.collision_kind
        if kind == collision.OBSTACLE:
            return f"a link hit an obstacle ({self.clearances.where(kind)})"
        if kind is not None:
            return f"{collision.KINDS[kind]} collision ({self.clearances.where(kind)})"
        return str(OUTCOMES.get(self.outcome, f"outcome {self.outcome}"))


def budget(setting: Setting) -> tuple[int, int]:
    """(max_steps, stall_steps) of one attempt with this setting."""
    if setting.mode == "kinematic":
        f = config.STEP_POSITION / setting.step_pos
        return round(config.MAX_STEPS * f), round(config.STALL_STEPS * f)
    return round(config.DYNAMIC_MAX_TIME / setting.h), round(config.DYNAMIC_STALL_TIME / setting.h)


def make_problem(s: Scenario, setting: Setting, max_steps: int, stall_steps: int) -> Any:
    """The C ovf_problem for one attempt."""
    pr = ffi.new("ovf_problem *")
    pr.params = c_params(s)[0]
    for key in OVF_KEYS:
        setattr(pr.k, key, s.ovf[key])
    pr.k.gv = s.ovf["gv"] * setting.gain_scale
    s.model().fill_c(pr.shape)
    pr.joint_lo = [lo for lo, _ in s.joint_ranges]
    pr.joint_hi = [hi for _, hi in s.joint_ranges]
    pr.joint_band = config.JOINT_BAND
    pr.target = [s.target_position[0], s.target_position[1], s.target_orientation]
    pr.tol_pos = s.tol_position
    pr.tol_psi = s.tol_orientation
    if setting.mode == "dynamic":
        pr.tol_pos = max(s.tol_position, config.DYNAMIC_TOL_POSITION)
        pr.tol_psi = max(s.tol_orientation, config.DYNAMIC_TOL_ORIENTATION)
    pr.h = setting.h
    pr.step_pos = setting.step_pos
    pr.step_ang = setting.step_ang
    pr.max_steps = max_steps
    pr.stall_steps = stall_steps
    pr.mode = lib.OVF_KINEMATIC if setting.mode == "kinematic" else lib.OVF_DYNAMIC
    pr.torque_blocked = int(setting.torque_blocked)
    return pr


def run(s: Scenario, z: int, setting: Setting, max_steps: int = 0, stall_steps: int = -1) -> Attempt:
    """Runs the planning loop (eqs. 11-22 and RK4) for gamma set z from the scenario's initial state."""
    default_max, default_stall = budget(setting)
    max_steps = max_steps or default_max
    stall_steps = default_stall if stall_steps < 0 else stall_steps
    m = len(s.obstacles)
    gamma = gamma_set(z, m)
    pr = make_problem(s, setting, max_steps, stall_steps)
    g = ffi.new("int[8]", list(gamma) + [1] * (8 - m))
    q0 = np.ascontiguousarray(s.q0, dtype=np.float64)
    path = np.empty((max_steps + 1, 9), dtype=np.float64)
    res = ffi.new("ovf_result *")
    lib.ovf_plan(
        pr, g, ffi.from_buffer("double[]", q0), ffi.from_buffer("double[]", path), max_steps + 1, res
    )
    return Attempt(
        z=z,
        gamma=gamma,
        setting=setting,
        outcome=int(res.outcome),
        steps=int(res.steps),
        path=path[: res.steps + 1].copy(),
        min_clearance=float(res.min_clearance) if m else math.inf,
        best_pos_err=float(res.best_pos_err),
        best_psi_err=float(res.best_psi_err),
        final_err=(float(res.final_err[0]), float(res.final_err[1]), float(res.final_err[2])),
        plan_time=float(res.plan_time),
        clearances=collision.Clearances.from_c(res.clear),
        collision_kind=int(res.collision_kind) if res.collision_kind >= 0 else None,
    )
