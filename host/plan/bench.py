"""`make bench-plan`: paper scenario planning time in-process and from a cold CLI, time per RK4 step."""

from __future__ import annotations

import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from host._shared import ffi, lib
from host.errors import HostError
from host.plan import config, csvout, generate, ovf, planner, scenario, simulate, smoothing

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "scenarios" / "paper.toml"
GENERATED = 200  # scenarios of the generated set


def _ms(seconds: float) -> str:
    return f"{seconds * 1e3:7.2f} ms"


def _median_time(fn: Callable[[], object], repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def _percentile(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else float("nan")


def generated(n: int = GENERATED) -> int:
    """Plans n generated scenarios with every planner: success rate, median and p95 planning time."""
    scenarios = generate.scenarios(scenario.load(PAPER), n)
    solved: dict[str, set[int]] = {}
    print(f"bench-plan: {n} generated scenarios (host/plan/generate.py, seed 2026)")
    print(f"  {'planner':<9} {'solved':>12} {'median':>10} {'p95':>10} {'median ok':>10} {'p95 ok':>10}")
    for name in planner.PLANNERS[1:] + planner.PLANNERS[:1]:  # ovf, fallback, then auto
        times, ok_times = [], []
        solved[name] = set()
        for i, s in enumerate(scenarios):
            t0 = time.perf_counter()
            try:
                planner.plan(s, planner=name)
                solved[name].add(i)
                ok_times.append(time.perf_counter() - t0)
            except HostError:
                pass
            times.append(time.perf_counter() - t0)
        rate = f"{len(solved[name])}/{n}"
        print(
            f"  {name:<9} {rate:>12} {_ms(_percentile(times, 50))} {_ms(_percentile(times, 95))} "
            f"{_ms(_percentile(ok_times, 50))} {_ms(_percentile(ok_times, 95))}"
        )
    missed = sorted((solved["ovf"] | solved["fallback"]) - solved["auto"])
    unsolved = sorted(set(range(n)) - solved["ovf"] - solved["fallback"] - solved["auto"])
    print(f"  solved by ovf or fallback but not by auto: {missed or 'none'}")
    print(f"  solved by no planner: {len(unsolved)} {unsolved[:20]}")
    return 0


def main() -> int:
    s = scenario.load(PAPER)
    planner.plan(s)  # warm-up (imports, caches)
    runs = []
    for _ in range(15):
        t0 = time.perf_counter()
        p = planner.plan(s)
        runs.append(time.perf_counter() - t0)
    print(f"bench-plan: paper scenario, {p.attempt.steps} integration steps, gamma set z = {p.attempt.z}")
    print(f"  in-process plan():         median {_ms(statistics.median(runs))}, best {_ms(min(runs))}")

    # Its parts (medians): planning loop, smoothing, simulation of the reference.
    setting = planner.settings_for(s.mode)[0]
    a = ovf.run(s, 1, setting)
    path = smoothing.smooth(a.path[:, 6:9])
    n = planner.samples(s.duration, config.DEFAULT_RATE_HZ)
    t_loop = _median_time(lambda: ovf.run(s, 1, setting), 9)
    t_smooth = _median_time(lambda: smoothing.smooth(a.path[:, 6:9]), 9)
    t_follow = _median_time(lambda: simulate.follow(s, path, config.DEFAULT_RATE_HZ, n), 9)
    print(f"    OVF loop (C):            {_ms(t_loop)} = {t_loop / a.steps * 1e6:.2f} us per step")
    print(f"    smoothing + re-timing:   {_ms(t_smooth)}")
    per = max(1, int(config.FOLLOW_MAX_STEP * config.DEFAULT_RATE_HZ + 1e-9))
    print(
        f"    simulation at {config.DEFAULT_RATE_HZ:g} Hz:   {_ms(t_follow)} "
        f"({n} rows, RK4 steps of {per} rows + Hermite rows, collision check)"
    )

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "paper.csv"
        table = csvout.rows(p.flight.t, p.flight.reference, p.flight.q)
        print(f"    CSV write:               {_ms(_median_time(lambda: csvout.write(out, table), 5))}")
        cold = []
        for _ in range(5):
            t0 = time.perf_counter()
            done = subprocess.run(
                [str(Path(sys.executable).parent / "host"), "plan", str(PAPER), "-o", str(out)],
                capture_output=True,
                text=True,
                check=False,
            )
            cold.append(time.perf_counter() - t0)
            if done.returncode != 0:
                print(done.stderr, file=sys.stderr)
                return 1
    cold_ms = _ms(statistics.median(cold))
    print(f"  cold CLI `host plan`:      median {cold_ms} (new process: imports + plan + CSV)")

    # One RK4 step of eq. (4) (ffd_rk4_step) in a C loop, no Python per step.
    params = ovf.c_params(s)
    q = np.ascontiguousarray(s.q0, dtype=np.float64)
    qd = np.zeros(6)
    torque = np.array([0.0, 0.0, 0.0, 0.01, -0.01, 0.005])
    steps = 100_000
    best = float("inf")
    for _ in range(5):
        t0 = time.perf_counter()
        st = lib.ovf_rk4_steps(
            params,
            ffi.from_buffer("double[]", q),
            ffi.from_buffer("double[]", qd),
            ffi.from_buffer("double[]", torque),
            1e-3,
            steps,
        )
        best = min(best, time.perf_counter() - t0)
        if st != lib.FFD_OK:
            print("bench-plan: RK4 step failed", file=sys.stderr)
            return 1
    print(f"  RK4 step of eq. (4):       {best / steps * 1e6:.3f} us (ffd_rk4_step, best of 5 x {steps})")
    return 0


if __name__ == "__main__":
    if "--generated" in sys.argv:
        sys.exit(generated(int(sys.argv[sys.argv.index("--generated") + 1])))
    sys.exit(main() or generated())
