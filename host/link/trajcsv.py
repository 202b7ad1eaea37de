"""Checks a trajectory CSV against the robot before anything is sent; encodes the firmware's image."""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from host import dynamics, fwconfig
from host._shared import ffi, lib
from host.link.columns import COLUMNS
from host.link.errors import TrajectoryError

Array = npt.NDArray[np.float64]

HEADER = COLUMNS
DEFAULT_CONFIG = Path(__file__).resolve().parents[2] / "firmware" / "ovf-fw.conf"


@dataclass(frozen=True)
class Limits:
    """What the robot accepts: the firmware's configuration, read by the firmware's own parser."""

    rate_hz: int
    joint_min: tuple[float, float, float]
    joint_max: tuple[float, float, float]
    joint_vmax: tuple[float, float, float]
    start_pos_max_m: float
    start_psi_max_rad: float
    source: str


def load_limits(path: Path | None) -> Limits:
    """The limits of the firmware configuration at path (firmware/ovf-fw.conf if None and present,
    else the firmware's defaults), parsed and checked exactly as the firmware does."""
    if path is None and DEFAULT_CONFIG.exists():
        path = DEFAULT_CONFIG
    try:
        c = fwconfig.defaults() if path is None else fwconfig.load(path)
    except fwconfig.ConfigError as exc:
        raise TrajectoryError(f"robot configuration: {exc}") from None
    j = c.joint
    return Limits(
        rate_hz=int(c.rate_hz),
        joint_min=(j[0].min_rad, j[1].min_rad, j[2].min_rad),
        joint_max=(j[0].max_rad, j[1].max_rad, j[2].max_rad),
        joint_vmax=(j[0].rate_max_rad_s, j[1].rate_max_rad_s, j[2].rate_max_rad_s),
        start_pos_max_m=c.start_pos_max_m,
        start_psi_max_rad=c.start_psi_max_rad,
        source="firmware defaults (firmware/config.c)" if path is None else str(path),
    )


def read_csv(path: Path) -> Array:
    """The table (n x 10); the header, the field count and every number are checked with their line."""
    try:
        f = path.open(newline="", encoding="utf-8")
    except OSError as exc:
        raise TrajectoryError(f"cannot read {path}: {exc.strerror or exc}") from None
    try:
        with f:
            # provenance lines ("# key: value") read as empty rows: line numbers stay the file's
            return _read_rows(csv.reader("\n" if ln.startswith("#") else ln for ln in f), path)
    except UnicodeDecodeError as exc:
        raise TrajectoryError(f"{path}: not UTF-8 text: not a `host plan` CSV ({exc.reason})") from None
    except csv.Error as exc:
        raise TrajectoryError(f"{path}: not a `host plan` CSV ({exc})") from None


def _read_rows(reader: Any, path: Path) -> Array:
    """The rows of a csv.reader with the header checked; every field a finite number."""
    rows: list[list[float]] = []
    header = next(reader, None)
    if header is None:
        raise TrajectoryError(f"{path}: empty file; expected the header {','.join(HEADER)}")
    if tuple(h.strip() for h in header) != HEADER:
        raise TrajectoryError(f"{path}:1: header is {','.join(header)!r}; expected {','.join(HEADER)!r}")
    for row in reader:
        line = reader.line_num
        if not row:
            continue
        if len(row) != len(HEADER):
            raise TrajectoryError(f"{path}:{line}: {len(row)} fields, expected {len(HEADER)}")
        try:
            vals = [float(v) for v in row]
        except ValueError:
            raise TrajectoryError(f"{path}:{line}: not a number in {','.join(row)!r}") from None
        bad = [HEADER[i] for i, v in enumerate(vals) if not math.isfinite(v)]
        if bad:
            raise TrajectoryError(f"{path}:{line}: non-finite {', '.join(bad)}")
        rows.append(vals)
    if len(rows) < 2:
        raise TrajectoryError(f"{path}: {len(rows)} sample(s); a trajectory needs at least 2")
    if len(rows) > lib.TRAJ_MAX_SAMPLES:
        raise TrajectoryError(
            f"{path}: {len(rows)} samples; the firmware stores at most {lib.TRAJ_MAX_SAMPLES} "
            f"({lib.TRAJ_MAX_SAMPLES / 500:.0f} s at 500 Hz): shorten the manoeuvre"
        )
    return np.asarray(rows, dtype=np.float64)


def sample_rate(table: Array, path: Path) -> int:
    """Checks t: starts at 0, strictly increasing, uniform; returns the (integer) rate in Hz."""
    t = table[:, 0]
    if abs(t[0]) > 1e-6:
        raise TrajectoryError(f"{path}:2: time starts at {t[0]:g} s; it must start at 0")
    dt = np.diff(t)
    k = int(np.argmin(dt))
    if dt[k] <= 0:
        raise TrajectoryError(f"{path}:{k + 3}: time is not increasing (t = {t[k]:.9g} then {t[k + 1]:.9g})")
    step = (t[-1] - t[0]) / (len(t) - 1)
    rate = int(np.rint(1.0 / step))
    if rate < 1 or abs(1.0 / rate - step) > 1e-9 * max(1.0, t[-1]) + 1e-12:
        raise TrajectoryError(f"{path}: sample period {step:.9g} s is not 1/N s for an integer rate N")
    err = np.abs(t - np.arange(len(t)) / rate)
    k = int(np.argmax(err))
    tol = lib.TRAJ_TIME_TOL_NS * 1e-9
    if err[k] > tol:
        raise TrajectoryError(
            f"{path}:{k + 2}: time is not uniform: t = {t[k]:.9f} s, expected {k / rate:.9f} s at {rate} Hz "
            f"(tolerance {tol * 1e6:g} us)"
        )
    return rate


def check_robot(
    table: Array, rate: int, fw_rate: int, limits: Limits, path: Path, params: dynamics.Params | None = None
) -> None:
    """Rate equals the firmware's, joints and joint rates within limits, start pose consistent."""
    if rate != fw_rate:
        raise TrajectoryError(
            f"{path}: sampled at {rate} Hz but the firmware's control rate is {fw_rate} Hz: "
            f"re-plan at {fw_rate} Hz (or change rate_hz in the firmware configuration)"
        )
    for j in range(3):
        col = table[:, lib.TRAJ_COL_THETA1 + j]
        lo, hi = limits.joint_min[j], limits.joint_max[j]
        bad = np.nonzero((col < lo) | (col > hi))[0]
        if bad.size:
            i = int(bad[0])
            raise TrajectoryError(
                f"{path}:{i + 2}: theta{j + 1} = {col[i]:.4f} rad at t = {table[i, 0]:.3f} s "
                f"is outside the joint "
                f"limits [{lo:g}, {hi:g}] rad ({limits.source})"
            )
        v = np.abs(np.diff(col)) * rate
        i = int(np.argmax(v))
        if v[i] > limits.joint_vmax[j]:
            raise TrajectoryError(
                f"{path}:{i + 3}: theta{j + 1} moves at {v[i]:.3f} rad/s at t = {table[i + 1, 0]:.3f} s, "
                f"above "
                f"the limit {limits.joint_vmax[j]:g} rad/s ({limits.source}): re-plan with a longer duration"
            )
    p = params or dynamics.Params()
    first = table[0]
    q = [first[lib.TRAJ_COL_X_CH + k] for k in range(3)] + [first[lib.TRAJ_COL_THETA1 + k] for k in range(3)]
    pose = dynamics.gripper_pose(p, q)
    dpos = math.hypot(pose[0] - first[lib.TRAJ_COL_X], pose[1] - first[lib.TRAJ_COL_Y])
    dpsi = abs(math.remainder(pose[2] - first[lib.TRAJ_COL_PSI], 2 * math.pi))
    if dpos > limits.start_pos_max_m or dpsi > limits.start_psi_max_rad:
        raise TrajectoryError(
            f"{path}:2: start pose inconsistent: the joints and chaser of the first sample "
            f"put the gripper at "
            f"({pose[0]:.4f}, {pose[1]:.4f}) m, {math.degrees(pose[2]):.2f} deg, the reference says "
            f"({first[1]:.4f}, {first[2]:.4f}) m, {math.degrees(first[3]):.2f} deg "
            f"(limits {limits.start_pos_max_m} m, {limits.start_psi_max_rad} rad): "
            "the firmware would refuse to start"
        )


def encode_image(table: Array, rate: int) -> bytes:
    """The firmware's binary trajectory image (firmware/traj.c via cffi), validated as the firmware will."""
    n = table.shape[0]
    size = int(lib.traj_image_size(n))
    samples = np.ascontiguousarray(table, dtype=np.float64)
    out = ffi.new("uint8_t[]", size)
    out_len = ffi.new("size_t *")
    st = lib.traj_encode(rate, n, ffi.cast("double *", ffi.from_buffer(samples)), out, size, out_len)
    if st != lib.TRAJ_OK:
        raise TrajectoryError(f"cannot encode the trajectory: {ffi.string(lib.traj_status_str(st)).decode()}")
    h = ffi.new("traj_header *")
    st = lib.traj_validate(out, out_len[0], rate, h)
    if st != lib.TRAJ_OK:
        raise TrajectoryError(f"trajectory image invalid: {ffi.string(lib.traj_status_str(st)).decode()}")
    return bytes(ffi.buffer(out, out_len[0]))


def image_id(image: bytes) -> tuple[int, bytes]:
    """(traj_id, embedded hash) of an image, as the firmware reports them."""
    h = image[32:64]
    return int(lib.traj_id(h)), h
