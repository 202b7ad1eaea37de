"""`make bench-plan`: paper scenario planning time in-process and from a cold CLI, time per RK4 step."""

from __future__ import annotations

import math
import os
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


def _features(s: scenario.Scenario) -> str:
    """What makes a generated scenario hard, in a few words."""
    parts = [f"{len(s.obstacles)} obstacle(s)"]
    if s.widths[0] > 0.0:
        parts.append(f"width {s.widths[0]:g}")
    if any(math.isfinite(lo) for lo, _ in s.joint_ranges):
        parts.append("joint ranges")
    if s.chaser_size[0] > 0.0:
        parts.append("chaser body")
    return ", ".join(parts)


def generated(n: int = GENERATED) -> int:
    """Plans n generated scenarios with every planner: success rate, median and p95 planning time
    (wall clock and CPU time of this process, so the load of other processes shows), the same over
    the successful runs (and their median CPU time), the infeasible ones' refusals, and why auto
    fails where it fails."""
    scenarios = generate.scenarios(scenario.load(PAPER), n)
    kinds = [generate.kind(s) for s in scenarios]
    feasible = [i for i, k in enumerate(kinds) if k == "feasible"]
    solved: dict[str, set[int]] = {}
    reasons: dict[int, str] = {}
    print(
        f"bench-plan: {n} generated scenarios (host/plan/generate.py, seed 2026): {len(feasible)} with a "
        f"free arm configuration at the target, {n - len(feasible)} infeasible by construction; "
        f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs"
    )
    print(
        f"  {'planner':<9} {'solved':>9} {'median':>10} {'p95':>10} {'cpu med':>10} {'cpu p95':>10} "
        f"{'median ok':>10} {'p95 ok':>10} {'cpu ok':>10} {'refused in':>10}"
    )
    for name in planner.PLANNERS[1:] + planner.PLANNERS[:1]:  # ovf, fallback, then auto
        times, cpu, ok_times, ok_cpu, refusals = [], [], [], [], []
        solved[name] = set()
        for i, s in enumerate(scenarios):
            t0, c0 = time.perf_counter(), time.process_time()
            try:
                planner.plan(s, planner=name)
                solved[name].add(i)
                ok_times.append(time.perf_counter() - t0)
                ok_cpu.append(time.process_time() - c0)
            except HostError as e:
                if name == "auto":
                    reasons[i] = str(e)
            dt = time.perf_counter() - t0
            if kinds[i] == "feasible":
                times.append(dt)
                cpu.append(time.process_time() - c0)
            else:
                refusals.append(dt)
        rate = f"{len(solved[name] & set(feasible))}/{len(feasible)}"
        print(
            f"  {name:<9} {rate:>9} {_ms(_percentile(times, 50))} {_ms(_percentile(times, 95))} "
            f"{_ms(_percentile(cpu, 50))} {_ms(_percentile(cpu, 95))} "
            f"{_ms(_percentile(ok_times, 50))} {_ms(_percentile(ok_times, 95))} "
            f"{_ms(_percentile(ok_cpu, 50))} {_ms(max(refusals, default=0.0))}"
        )
    wrong = sorted(i for i in solved["auto"] if kinds[i] != "feasible")
    missed = sorted((solved["ovf"] | solved["fallback"]) - solved["auto"])
    unsolved = sorted(set(feasible) - solved["auto"])
    print(f"  infeasible ones planned (must be none): {wrong or 'none'}")
    print(f"  solved by ovf or fallback but not by auto: {missed or 'none'}")
    print(f"  feasible, not solved by auto: {len(unsolved)}")
    for i in unsolved:
        print(f"    [{i}] {_features(scenarios[i])}: {reasons.get(i, '')[:160]}")
    print(f"  load average {os.getloadavg()[0]:.1f} at the end")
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
