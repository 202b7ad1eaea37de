"""The planner's driver: gamma sets (eq. 18), the bounded gain/step search, smoothing, simulation."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from host._shared import lib
from host.errors import DynamicsError, HostError, UsageError
from host.plan import collision, config, fallback, ovf, simulate, smoothing
from host.plan.scenario import Scenario

# Smoothing widths (m of arc length) tried in order when the smoothed
# reference touches an obstacle (0: the planned path itself, splined).
SMOOTHING_LADDER = (config.SMOOTHING_SIGMA, config.SMOOTHING_SIGMA / 3.0, config.SMOOTHING_SIGMA / 10.0, 0.0)


def _kinematic() -> tuple[ovf.Setting, ...]:
    # The kinematic path does not depend on g_v; the step is one knob, the other whether tau_A
    # goes on acting while eq. (11) switches F_A off (eq. 11 as printed first at every step).
    return tuple(
        ovf.Setting(
            "kinematic",
            1.0,
            config.DYNAMIC_STEP,
            config.STEP_POSITION * f,
            config.STEP_ANGLE * f,
            torque_blocked=torque,
        )
        for f in (1.0, 0.5, 2.0, 0.25)
        for torque in (False, True)
    )


def _dynamic() -> tuple[ovf.Setting, ...]:
    # Dynamic loop: the overall gain scale (times the printed g_v), halved
    # and doubled around the default, with the RK4 step.
    return tuple(
        ovf.Setting("dynamic", config.DYNAMIC_GAIN_SCALE * f, h, config.STEP_POSITION, config.STEP_ANGLE)
        for f, h in ((1.0, config.DYNAMIC_STEP), (0.5, config.DYNAMIC_STEP), (2.0, config.DYNAMIC_STEP / 2))
    )


def settings_for(mode: str) -> tuple[ovf.Setting, ...]:
    """The settings of the bounded, deterministic search, default first.

    "auto" (the default): the kinematic limit at its steps, then the dynamic
    loop at its gain scales as a last resort; "kinematic" / "dynamic": one only.
    """
    if mode == "kinematic":
        return _kinematic()
    if mode == "dynamic":
        return _dynamic()
    return _kinematic() + _dynamic()


class PlanningError(HostError):
    """No gamma set reached the target collision-free within the search budget (exit status 1).

    best: the attempt that came closest (drawn by `--plot` on failure)."""

    def __init__(
        self, message: str, best: ovf.Attempt | None = None, scenario: Scenario | None = None
    ) -> None:
        super().__init__(message)
        self.best = best
        self.scenario = scenario


@dataclass
class Plan:
    """A successful plan: the winning attempt, its smoothed reference and the simulated flight."""

    scenario: Scenario
    rate: float
    attempt: ovf.Attempt
    path: smoothing.SmoothPath
    flight: simulate.Flight
    attempts: list[ovf.Attempt] = field(default_factory=list)
    planning_time: float = 0.0  # s, wall time of plan()


def samples(duration: float, rate: float) -> int:
    """Number of intervals n with n / rate = t_f; the CSV has n + 1 rows."""
    n = round(duration * rate)
    if n < 1 or abs(n - duration * rate) > 1e-6 * max(1.0, duration * rate):
        raise UsageError(
            f"trajectory.duration = {duration:g} s is not a whole number of samples at {rate:g} Hz "
            f"(duration x rate must be an integer >= 1)"
        )
    return n


def _try_smoothing(
    s: Scenario, attempt: ovf.Attempt, rate: float, n: int
) -> tuple[smoothing.SmoothPath, simulate.Flight] | str:
    """Smooths the attempt's path and simulates it; the reason instead when no smoothing level works."""
    poses = attempt.path[:, 6:9]
    reason = "the smoothed reference collides"
    for sigma in SMOOTHING_LADDER:
        path = smoothing.smooth(poses, sigma=sigma)
        try:
            flight = simulate.follow(s, path, rate, n)
            if flight.tracking_err > config.FOLLOW_TOLERANCE:
                flight = simulate.follow(s, path, rate, n, config.FOLLOW_FINE_STEP)
        except DynamicsError:
            reason = "the free-floating simulation of the smoothed reference meets a dynamic singularity"
            continue
        if flight.tracking_err > config.FOLLOW_TOLERANCE:
            reason = (
                f"the free-floating simulation departs from the smoothed reference by "
                f"{flight.tracking_err:.3g} m (near a dynamic singularity)"
            )
            continue
        outside = _joint_outside(s, flight.q)
        if outside:
            reason = outside
            continue
        kind = flight.clearances.collision(s.model())
        if kind is None:
            return path, flight
        reason = f"the smoothed reference collides: {flight.clearances.describe(kind, s.model())}"
    return reason


def _joint_outside(s: Scenario, q: np.ndarray) -> str:
    """Which joint of the simulated flight leaves its range (empty when none)."""
    for j, (lo, hi) in enumerate(s.joint_ranges):
        theta = q[:, 3 + j]
        if theta.min() < lo or theta.max() > hi:
            return (
                f"the smoothed reference takes joint {j + 1} to [{math.degrees(theta.min()):.1f}, "
                f"{math.degrees(theta.max()):.1f}] deg, outside links[{j}].joint_range_deg"
            )
    return ""


def check_target(s: Scenario) -> None:
    """The gripper at p_T must lie outside every obstacle's safe zone (half width of link 3 + margin)."""
    zone = 0.5 * s.widths[2] + s.margin
    for i, o in enumerate(s.obstacles):
        d = collision.point_distance(s.target_position, o)
        if d <= 0.0:
            raise PlanningError(
                f"the target {list(s.target_position)} lies inside obstacles[{i}]: "
                "no collision-free trajectory can reach it"
            )
        if d <= zone:
            raise PlanningError(
                f"the target {list(s.target_position)} lies {d:.4f} m from obstacles[{i}], inside its "
                f"safe zone (half the width of link 3 + margin = {zone:.4f} m): reduce links[2].width or "
                "planner.margin, or move the target"
            )


PLANNERS = ("auto", "ovf", "fallback")


def _start(s: Scenario, why: str) -> ovf.Attempt:
    """The "attempt" of a target refused before any search: the initial state, with the reason."""
    q0 = np.asarray(s.q0, dtype=np.float64)
    pose = simulate.gripper_poses(s, q0[None, :])
    err = (
        s.target_position[0] - float(pose[0, 0]),
        s.target_position[1] - float(pose[0, 1]),
        float(np.angle(np.exp(1j * (s.target_orientation - float(pose[0, 2]))))),
    )
    clear = collision.path_clearances(s.params(), s.model(), q0)
    return ovf.Attempt(
        z=0,
        gamma=(),
        setting=fallback.SETTING,
        outcome=int(lib.OVF_INFEASIBLE),
        steps=0,
        path=np.hstack((q0[None, :], pose)),
        min_clearance=clear.value[collision.OBSTACLE],
        best_pos_err=float(np.hypot(err[0], err[1])),
        best_psi_err=abs(err[2]),
        final_err=err,
        plan_time=0.0,
        clearances=clear,
        collision_kind=None,
        why=why,
    )


@dataclass
class _Search:
    """What the search tried so far: every attempt, and why reached ones were not used."""

    attempts: list[ovf.Attempt] = field(default_factory=list)
    rejected: set[str] = field(default_factory=set)
    exhausted: bool = False

    def best(self) -> ovf.Attempt:
        return min(self.attempts, key=lambda a: (a.best_pos_err, a.best_psi_err))


def _accept(s: Scenario, attempt: ovf.Attempt, rate: float, n: int, search: _Search) -> Plan | None:
    """The plan of a reached attempt, None (reason recorded) when its smoothed reference fails."""
    smoothed = _try_smoothing(s, attempt, rate, n)
    if isinstance(smoothed, str):
        search.rejected.add(smoothed)
        return None
    path, flight = smoothed
    return Plan(scenario=s, rate=rate, attempt=attempt, path=path, flight=flight, attempts=search.attempts)


def _ovf_search(s: Scenario, mode: str, rate: float, n: int, search: _Search) -> Plan | None:
    """Every gamma set at the default setting first (eq. 18 order), then the next
    setting of the ladder, until the total step budget is spent."""
    m = len(s.obstacles)
    spent = 0
    for setting in settings_for(mode):
        for z in range(1, 2**m + 1):
            if spent >= config.SEARCH_STEPS:
                search.exhausted = True
                return None
            default_max, _ = ovf.budget(setting)
            attempt = ovf.run(s, z, setting, max_steps=min(default_max, config.SEARCH_STEPS - spent))
            search.attempts.append(attempt)
            spent += attempt.steps
            if attempt.reached and (found := _accept(s, attempt, rate, n, search)):
                return found
    return None


def _fallback_search(s: Scenario, rate: float, n: int, search: _Search) -> Plan | None:
    """The fallback planner with one step budget: the next seed gets what is left when the smoothed
    reference of a path fails."""
    left = config.FALLBACK_ITERATIONS
    for seed in range(config.FALLBACK_SEED, config.FALLBACK_SEED + config.FALLBACK_SEEDS):
        attempt = fallback.run(s, seed, left)
        search.attempts.append(attempt)
        if attempt.reached and (found := _accept(s, attempt, rate, n, search)):
            return found
        left -= attempt.setting.iterations
        if not attempt.reached or left <= 0:
            return None
    return None


def check_rates(p: Plan) -> None:
    """The simulated joint rates must stay within the scenario's limits; else the shortest feasible t_f."""
    s = p.scenario
    theta = p.flight.q[:, 3:6]
    if not math.isfinite(max(s.joint_rates)) or len(theta) < 2:
        return
    peak = np.max(np.abs(np.diff(theta, axis=0)), axis=0) * p.rate
    ratio = peak / np.asarray(s.joint_rates)
    j = int(np.argmax(ratio))
    if ratio[j] > 1.0:
        shortest = math.ceil(s.duration * float(ratio[j]) * 10.0) / 10.0
        raise PlanningError(
            f"trajectory.duration = {s.duration:g} s is too short for the joint rate limits: joint {j + 1} "
            f"would reach {math.degrees(peak[j]):.1f} deg/s > links[{j}].joint_rate_max_deg_s = "
            f"{math.degrees(s.joint_rates[j]):g}; the shortest feasible duration is {shortest:g} s",
            best=p.attempt,
            scenario=s,
        )


def _failure(s: Scenario, search: _Search, planner: str) -> PlanningError:
    best = search.best()
    reasons = sorted({a.reason for a in search.attempts if not a.reached} | search.rejected)
    budget = f", search budget of {config.SEARCH_STEPS} steps spent" if search.exhausted else ""
    m = len(s.obstacles)
    where = f"gamma set z={best.z} {list(best.gamma)}, " if best.setting.planner == "ovf" else ""
    tried = {"ovf": f"over {2**m} gamma set(s){budget}", "fallback": "of the fallback planner"}.get(
        planner, f"over {2**m} gamma set(s){budget} and the fallback planner"
    )
    who = {"ovf": "no gamma set", "fallback": "the fallback planner never"}.get(
        planner, "neither a gamma set of OVF nor the fallback planner"
    )
    return PlanningError(
        f"{who} reached the target collision-free ({len(search.attempts)} attempts {tried}: "
        f"{'; '.join(reasons)}); closest approach {best.best_pos_err:.4f} m "
        f"(orientation error {math.degrees(best.best_psi_err):.2f} deg) with "
        f"{where}{best.setting.describe()}",
        best=best,
        scenario=s,
    )


def plan(
    s: Scenario, rate: float = config.DEFAULT_RATE_HZ, mode: str | None = None, planner: str = "auto"
) -> Plan:
    """Plans the scenario; raises PlanningError (exit 1) with the best attempt's closest approach.

    planner: "auto" (OVF first, the fallback when OVF finds nothing), "ovf" or "fallback" only.
    """
    start = time.perf_counter()
    if not (math.isfinite(rate) and rate > 0.0):
        raise UsageError(f"--rate: expected a positive number of Hz, got {rate:g}")
    if planner not in PLANNERS:
        raise UsageError(f"--planner: expected one of {', '.join(PLANNERS)}, got {planner!r}")
    n = samples(s.duration, rate)
    check_target(s)
    why = fallback.infeasible(s)
    if why:
        raise PlanningError(f"no planner can reach the target: {why}", best=_start(s, why), scenario=s)
    search = _Search()
    found = None
    if planner in ("auto", "ovf"):
        found = _ovf_search(s, mode or s.mode, rate, n, search)
    if found is None and planner in ("auto", "fallback"):
        found = _fallback_search(s, rate, n, search)
    if found is None:
        raise _failure(s, search, planner)
    found.planning_time = time.perf_counter() - start
    check_rates(found)
    return found
