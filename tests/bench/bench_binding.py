"""Benchmark: one RK4 step through the cffi binding (typed layer and raw lib) against the C figure."""

from __future__ import annotations

import sys
import time

import numpy as np

from host import dynamics
from host._shared import ffi, lib


def best_of(fn: object, n: int, reps: int = 5) -> float:
    assert callable(fn)
    best = float("inf")
    for _ in range(reps):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t0) / n)
    return best


def main() -> None:
    c_us = float(sys.argv[1]) if len(sys.argv) > 1 else float("nan")
    p = dynamics.Params()
    q = np.array([0.2, 0.7, 0.0, 1.405, -2.086, -0.890])
    qd = np.zeros(6)
    tau = np.array([0, 0, 0, 0.01, -0.01, 0.005])
    typed = best_of(lambda: dynamics.rk4_step(p, q, qd, tau, 1e-3), 20000) * 1e6
    qb, vb, tb = ffi.new("double[6]", list(q)), ffi.new("double[6]"), ffi.new("double[6]", list(tau))
    raw = best_of(lambda: lib.ffd_rk4_step(p.c, qb, vb, tb, 1e-3), 50000) * 1e6
    print(f"rk4_step_binding_raw_us {raw:.4f}")
    print(f"rk4_step_binding_typed_us {typed:.4f}")
    if c_us == c_us:
        print(f"ratio raw binding / C {raw / c_us:.2f}x, typed numpy layer / C {typed / c_us:.2f}x")


if __name__ == "__main__":
    main()
