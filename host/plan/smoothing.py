"""Smoothing and re-timing of the planned path (section 3.4): spline in arc length, quintic time law."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy import interpolate

from host.plan import config

Array = npt.NDArray[np.float64]

# Largest number of planned points handed to the smoothing spline.
MAX_POINTS = 400


@dataclass(frozen=True)
class SmoothPath:
    """pose(u), u in [0, 1] the normalised arc length of the planned path; x, y m and psi rad."""

    spline: interpolate.BSpline  # of (x, y, rho psi) against u
    start: Array  # raw path end points, held exactly
    end: Array
    offset0: Array  # spline(0) - start and spline(1) - end, removed by a linear blend
    offset1: Array
    rho: float  # m per rad used to put psi on the same footing as x, y
    rms: float  # requested RMS deviation (m)
    max_deviation: float  # largest distance between the raw path and the smooth one (m, psi scaled by rho)

    def evaluate(self, u: Array, der: int = 0) -> Array:
        """Pose (der 0) or its derivatives with respect to u (der 1, 2), shape (len(u), 3)."""
        values = np.array(self.spline(u, nu=der), dtype=np.float64)
        if der == 0:
            values = values - np.outer(1.0 - u, self.offset0) - np.outer(u, self.offset1)
        elif der == 1:
            values = values + self.offset0 - self.offset1
        values[:, 2] /= self.rho
        return values


def arc_length(poses: Array, rho: float) -> Array:
    """Cumulative arc length of a pose polyline with ds^2 = dx^2 + dy^2 + (rho dpsi)^2."""
    d = np.diff(poses, axis=0)
    ds = np.sqrt(d[:, 0] ** 2 + d[:, 1] ** 2 + (rho * d[:, 2]) ** 2)
    return np.concatenate(([0.0], np.cumsum(ds)))


def smooth(
    poses: Array, rms: float = config.SMOOTHING_RMS, rho: float = config.ORIENTATION_WEIGHT
) -> SmoothPath:
    """Fits a quintic smoothing spline (FITPACK splprep, s = N rms^2) to the planned poses (N x 3).

    The end points are then held exactly by subtracting the spline's end offsets
    with a linear blend, so the re-timed reference starts at the initial pose and
    ends where the planner stopped (within its tolerance of the target).
    """
    s_cum = arc_length(poses, rho)
    keep = np.concatenate(([True], np.diff(s_cum) > 1e-12))  # drop repeated points
    pts = poses[keep]
    s_cum = s_cum[keep]
    total = float(s_cum[-1])
    if len(pts) < 7 or total <= 0.0:
        # Too short to smooth: a straight segment from start to end.
        pts = np.linspace(poses[0], poses[-1], 7)
        s_cum = arc_length(pts, rho)
        total = max(float(s_cum[-1]), 1e-12)
    u = s_cum / total
    if len(pts) > MAX_POINTS:
        # Resample the polyline uniformly in arc length (linear interpolation;
        # the planner's steps are ~1 mm, far below the smoothing scale).
        u_new = np.linspace(0.0, 1.0, MAX_POINTS)
        pts = np.column_stack([np.interp(u_new, u, pts[:, i]) for i in range(3)])
        u = u_new
    scaled = pts.copy()
    scaled[:, 2] *= rho
    tck, _ = interpolate.splprep(scaled.T, u=u, k=5, s=len(pts) * rms**2)
    spline = interpolate.BSpline(tck[0], np.array(tck[1]).T, tck[2])
    start, end = scaled[0], scaled[-1]
    sp0 = np.array(spline([0.0, 1.0]), dtype=np.float64)
    path = SmoothPath(
        spline=spline,
        start=start,
        end=end,
        offset0=sp0[0] - start,
        offset1=sp0[1] - end,
        rho=rho,
        rms=rms,
        max_deviation=0.0,
    )
    fitted = path.evaluate(u)
    fitted[:, 2] *= rho
    dev = float(np.max(np.linalg.norm(fitted - scaled, axis=1)))
    return SmoothPath(
        spline=spline,
        start=start,
        end=end,
        offset0=path.offset0,
        offset1=path.offset1,
        rho=rho,
        rms=rms,
        max_deviation=dev,
    )


def time_law(t: Array, t_f: float) -> tuple[Array, Array]:
    """u = 10 tau^3 - 15 tau^4 + 6 tau^5 (tau = t / t_f) and du/dt: zero speed, acceleration at the ends."""
    tau = np.clip(t / t_f, 0.0, 1.0)
    u = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)
    du = 30.0 * tau**2 * (1.0 - tau) ** 2 / t_f
    return u, du


def reference(path: SmoothPath, t: Array, t_f: float) -> Array:
    """Gripper reference at times t: rows [x, y, psi, vx, vy, omega]."""
    u, du = time_law(t, t_f)
    pose = path.evaluate(u)
    vel = path.evaluate(u, der=1) * du[:, None]
    return np.hstack((pose, vel))
