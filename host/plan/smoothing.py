"""Smoothing and re-timing of the planned path (section 3.4): Gaussian in arc length, spline, quintic law."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from host._shared import ffi, lib
from host.plan import config

Array = npt.NDArray[np.float64]

# Points the planned path is resampled to (uniform in arc length) before smoothing.
POINTS = 400


@dataclass(frozen=True)
class SmoothPath:
    """pose(u), u in [0, 1] the normalised arc length of the planned path: a natural cubic spline in u."""

    knots: Array  # (POINTS,) u values
    values: Array  # (POINTS, 3) smoothed x, y, psi at the knots
    second: Array  # (POINTS, 3) second derivatives d2/du2 at the knots
    sigma: float  # m, width of the Gaussian in arc length (0: none)
    length: float  # m, arc length of the planned path (psi weighted by rho)
    max_deviation: float  # m, largest distance raw path - smooth path (psi weighted by rho)

    def evaluate(self, u: Array, der: int = 0) -> Array:
        """Pose (der 0) or d pose / du (der 1) at u, shape (len(u), 3)."""
        if der not in (0, 1):
            raise ValueError("der must be 0 or 1")
        return self.evaluate_both(u)[der]

    def evaluate_both(self, u: Array) -> tuple[Array, Array]:
        """(pose, d pose / du) at u, each (len(u), 3): one interval search for both."""
        k, y, m = self.knots, self.values, self.second
        uc = np.clip(np.asarray(u, dtype=np.float64), 0.0, 1.0)
        i = np.clip(np.searchsorted(k, uc, side="right") - 1, 0, len(k) - 2)
        h = (k[i + 1] - k[i])[:, None]
        a = (k[i + 1][:, None] - uc[:, None]) / h
        b = 1.0 - a
        y0, y1, m0, m1 = y[i], y[i + 1], m[i], m[i + 1]
        pose: Array = a * y0 + b * y1 + ((a**3 - a) * m0 + (b**3 - b) * m1) * (h**2 / 6.0)
        slope: Array = (y1 - y0) / h + ((1.0 - 3.0 * a**2) * m0 + (3.0 * b**2 - 1.0) * m1) * (h / 6.0)
        return pose, slope


def arc_length(poses: Array, rho: float) -> Array:
    """Cumulative arc length of a pose polyline with ds^2 = dx^2 + dy^2 + (rho dpsi)^2."""
    d = np.diff(poses, axis=0)
    ds = np.sqrt(d[:, 0] ** 2 + d[:, 1] ** 2 + (rho * d[:, 2]) ** 2)
    return np.concatenate(([0.0], np.cumsum(ds)))


def _natural_second_derivatives(k: Array, y: Array) -> Array:
    """Second derivatives of the natural cubic spline through (k, y) (tridiagonal solve in C)."""
    kk = np.ascontiguousarray(k, dtype=np.float64)
    yy = np.ascontiguousarray(y, dtype=np.float64)
    m = np.zeros_like(yy)
    work = np.zeros(len(kk))
    lib.ovf_spline_second(
        len(kk),
        ffi.from_buffer("double[]", kk),
        ffi.from_buffer("double[]", yy),
        ffi.from_buffer("double[]", m),
        ffi.from_buffer("double[]", work),
    )
    return m


def _gaussian(values: Array, sigma_pts: float) -> Array:
    """Gaussian smoothing along axis 0 with odd reflection at both ends (end points stay fixed)."""
    if sigma_pts <= 0.0:
        return values.copy()
    half = max(1, int(np.ceil(4.0 * sigma_pts)))
    half = min(half, len(values) - 1)
    j = np.arange(-half, half + 1, dtype=np.float64)
    w = np.exp(-0.5 * (j / sigma_pts) ** 2)
    w /= w.sum()
    head = 2.0 * values[0] - values[half:0:-1]
    tail = 2.0 * values[-1] - values[-2 : -half - 2 : -1]
    padded = np.vstack((head, values, tail))
    out = np.empty_like(values)
    for c in range(values.shape[1]):
        out[:, c] = np.convolve(padded[:, c], w, mode="valid")
    return out


def smooth(
    poses: Array, sigma: float = config.SMOOTHING_SIGMA, rho: float = config.ORIENTATION_WEIGHT
) -> SmoothPath:
    """Smooths the planned poses (N x 3) with a Gaussian of width sigma (m of arc length).

    The path is resampled uniformly in arc length, smoothed with odd reflection
    at its ends (so the first and last poses are kept exactly: the reference
    starts at the initial pose and ends where the planner stopped, within its
    tolerance of the target) and interpolated by a natural cubic spline, whose
    velocity and acceleration are continuous.
    """
    s_cum = arc_length(poses, rho)
    total = float(s_cum[-1])
    scaled = poses.copy()
    scaled[:, 2] *= rho
    u_knots = np.linspace(0.0, 1.0, POINTS)
    if total <= 1e-12:
        resampled = np.repeat(scaled[:1], POINTS, axis=0)
    else:
        u_raw = s_cum / total
        keep = np.concatenate(([True], np.diff(u_raw) > 0.0))
        resampled = np.column_stack([np.interp(u_knots, u_raw[keep], scaled[keep, c]) for c in range(3)])
    spacing = total / (POINTS - 1) if total > 0.0 else 1.0
    smoothed = _gaussian(resampled, sigma / spacing if total > 0.0 else 0.0)
    values = smoothed.copy()
    values[:, 2] /= rho
    second = _natural_second_derivatives(u_knots, values)
    path = SmoothPath(u_knots, values, second, sigma, total, 0.0)
    if total > 0.0:
        fitted = path.evaluate(s_cum / total)
        fitted[:, 2] *= rho
        dev = float(np.max(np.linalg.norm(fitted - scaled, axis=1)))
    else:
        dev = 0.0
    return SmoothPath(u_knots, values, second, sigma, total, dev)


def time_law(t: Array, t_f: float) -> tuple[Array, Array]:
    """u = 10 tau^3 - 15 tau^4 + 6 tau^5 (tau = t / t_f) and du/dt: zero speed, acceleration at the ends."""
    tau = np.clip(t / t_f, 0.0, 1.0)
    u = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)
    du = 30.0 * tau**2 * (1.0 - tau) ** 2 / t_f
    return u, du


def reference(path: SmoothPath, t: Array, t_f: float) -> Array:
    """Gripper reference at times t: rows [x, y, psi, vx, vy, omega] (time_law and the spline, in C)."""
    tt = np.ascontiguousarray(t, dtype=np.float64)
    out = np.empty((len(tt), 6), dtype=np.float64)
    lib.ovf_spline_reference(
        len(path.knots),
        ffi.from_buffer("double[]", np.ascontiguousarray(path.knots)),
        ffi.from_buffer("double[]", np.ascontiguousarray(path.values)),
        ffi.from_buffer("double[]", np.ascontiguousarray(path.second)),
        t_f,
        ffi.from_buffer("double[]", tt),
        len(tt),
        ffi.from_buffer("double[]", out),
    )
    return out
