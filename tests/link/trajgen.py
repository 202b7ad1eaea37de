"""Synthetic, physically consistent trajectory CSVs for the link tests (gripper pose = FK of q)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from hil.paths import SCENARIO
from host import dynamics
from host.link.columns import CSV_HEADER
from host.plan import scenario

Q0 = scenario.load(SCENARIO).q0  # the paper's initial configuration


def table(duration: float = 2.0, rate: int = 500, amplitude: float = 0.2, phase: float = 0.0) -> np.ndarray:
    """Joints move by a smooth cosine bump; the chaser drifts slightly; gripper from forward kinematics."""
    p = dynamics.Params()
    n = round(duration * rate) + 1
    t = np.arange(n) / rate
    s = 0.5 - 0.5 * np.cos(np.pi * t / duration)
    rows = np.empty((n, 10))
    for i in range(n):
        q = np.array(Q0, dtype=float)
        q[3] += amplitude * s[i] * math.cos(phase)
        q[4] -= 0.7 * amplitude * s[i]
        q[5] += 0.5 * amplitude * s[i] * math.sin(phase + 1.0)
        q[0] += 0.01 * s[i]
        q[2] -= 0.02 * s[i]
        g = dynamics.gripper_pose(p, q)
        rows[i] = (t[i], g[0], g[1], g[2], q[3], q[4], q[5], q[0], q[1], q[2])
    return rows


def write(path: Path, rows: np.ndarray) -> Path:
    lines = [CSV_HEADER] + [f"{r[0]:.9f}," + ",".join(f"{v:.12g}" for v in r[1:]) for r in rows]
    path.write_text("\n".join(lines) + "\n")
    return path
