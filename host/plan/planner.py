"""The planner's driver: gamma sets (eq. 18), the bounded gain/step search, smoothing, simulation."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

from host.errors import DynamicsError, HostError, UsageError
from host.plan import config, ovf, simulate, smoothing
from host.plan.scenario import Scenario

# Smoothing widths (m of arc length) tried in order when the smoothed
# reference touches an obstacle (0: the planned path itself, splined).
SMOOTHING_LADDER = (config.SMOOTHING_SIGMA, config.SMOOTHING_SIGMA / 3.0, config.SMOOTHING_SIGMA / 10.0, 0.0)


def _kinematic() -> tuple[ovf.Setting, ...]:
    # The kinematic path does not depend on g_v; the step is the only knob.
    return tuple(
        ovf.Setting("kinematic", 1.0, config.DYNAMIC_STEP, config.STEP_POSITION * f, config.STEP_ANGLE * f)
        for f in (1.0, 0.5, 2.0, 0.25)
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
    """No gamma set reached the target collision-free within the search budget (exit status 1)."""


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
    reason = "the smoothed reference touches an obstacle"
    for sigma in SMOOTHING_LADDER:
        path = smoothing.smooth(poses, sigma=sigma)
        try:
            flight = simulate.follow(s, path, rate, n)
        except DynamicsError:
            reason = "the free-floating simulation of the smoothed reference meets a dynamic singularity"
            continue
        if flight.tracking_err > config.FOLLOW_TOLERANCE:
            reason = (
                f"the free-floating simulation departs from the smoothed reference by "
                f"{flight.tracking_err:.3g} m (near a dynamic singularity)"
            )
            continue
        if not s.obstacles or flight.min_clearance > s.margin:
            return path, flight
    return reason


def plan(s: Scenario, rate: float = config.DEFAULT_RATE_HZ, mode: str | None = None) -> Plan:
    """Plans the scenario; raises PlanningError (exit 1) with the best attempt's closest approach."""
    start = time.perf_counter()
    if not (math.isfinite(rate) and rate > 0.0):
        raise UsageError(f"--rate: expected a positive number of Hz, got {rate:g}")
    n = samples(s.duration, rate)
    mode = mode or s.mode
    for i, o in enumerate(s.obstacles):
        if ovf.point_in_obstacle(s.target_position, o):
            raise PlanningError(
                f"the target {list(s.target_position)} lies inside obstacles[{i}]: "
                "no collision-free trajectory can reach it"
            )
    attempts: list[ovf.Attempt] = []
    rejected: set[str] = set()  # why attempts that reached the target were not used
    m = len(s.obstacles)
    spent = 0
    exhausted = False
    # Every gamma set at the default setting first (eq. 18 order), then the
    # next setting of the ladder, until the total step budget is spent.
    for setting in settings_for(mode):
        for z in range(1, 2**m + 1):
            if spent >= config.SEARCH_STEPS:
                exhausted = True
                break
            default_max, _ = ovf.budget(setting)
            attempt = ovf.run(s, z, setting, max_steps=min(default_max, config.SEARCH_STEPS - spent))
            attempts.append(attempt)
            spent += attempt.steps
            if not attempt.reached:
                continue
            smoothed = _try_smoothing(s, attempt, rate, n)
            if isinstance(smoothed, str):
                rejected.add(smoothed)
                continue
            path, flight = smoothed
            return Plan(
                scenario=s,
                rate=rate,
                attempt=attempt,
                path=path,
                flight=flight,
                attempts=attempts,
                planning_time=time.perf_counter() - start,
            )
        if exhausted:
            break
    best = min(attempts, key=lambda a: (a.best_pos_err, a.best_psi_err))
    reasons = sorted({a.reason for a in attempts if not a.reached} | rejected)
    budget = f", search budget of {config.SEARCH_STEPS} steps spent" if exhausted else ""
    raise PlanningError(
        f"no gamma set reached the target collision-free ({len(attempts)} attempts over "
        f"{2**m} gamma set(s){budget}: {'; '.join(reasons)}); closest approach {best.best_pos_err:.4f} m "
        f"(orientation error {math.degrees(best.best_psi_err):.2f} deg) with gamma set z={best.z} "
        f"{list(best.gamma)}, {best.setting.describe()}"
    )
