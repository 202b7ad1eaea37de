"""`host plot run.csv`: telemetry vs reference like the paper's Figs. 2-5, final errors like Table 2."""

from __future__ import annotations

import argparse
import csv
import math
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from host.errors import HostError, UsageError

Array = npt.NDArray[np.float64]

# Column names accepted for each quantity (the firmware's telemetry CSV, docs/firmware.md; first match wins).
ALIASES: dict[str, tuple[str, ...]] = {
    "t": ("t", "time", "t_s"),
    "x_ref": ("x_ref", "xg_ref", "x_g_ref"),
    "y_ref": ("y_ref", "yg_ref", "y_g_ref"),
    "psi_ref": ("psi_ref", "psig_ref", "psi_g_ref"),
    "x": ("x", "x_g", "xg", "x_meas"),
    "y": ("y", "y_g", "yg", "y_meas"),
    "psi": ("psi", "psi_g", "psig", "psi_meas"),
    "theta1": ("theta1", "theta1_meas", "q1"),
    "theta2": ("theta2", "theta2_meas", "q2"),
    "theta3": ("theta3", "theta3_meas", "q3"),
    "psi_ch": ("psi_ch", "psi_ch_meas"),
}


def register(sub: Any) -> None:
    p = sub.add_parser("plot", help="plot a run's telemetry against the reference (paper Figs. 2-5, Table 2)")
    p.add_argument("log", type=Path, help="telemetry CSV of `host log`")
    p.add_argument("--reference", type=Path, help="the uploaded trajectory CSV (joints and chaser reference)")
    p.add_argument("-o", "--output", type=Path, help="PNG to write (default: the log's name with .png)")
    p.add_argument(
        "--target",
        type=float,
        nargs=3,
        metavar=("X", "Y", "PSI_DEG"),
        help="desired gripper pose p_T, psi_T (scenario [target]); default: the final reference",
    )
    p.set_defaults(func=run)


def read_table(path: Path) -> dict[str, Array]:
    try:
        with path.open(newline="", encoding="utf-8") as f:
            rows = list(csv.reader(f))
    except OSError as exc:
        raise UsageError(f"cannot read {path}: {exc.strerror or exc}") from None
    if len(rows) < 2:
        raise UsageError(f"{path}: no samples")
    header = [h.strip() for h in rows[0]]

    def num(v: str) -> float:
        try:
            return float(v)
        except ValueError:
            return float(int(v, 16))  # hex bit masks such as the faults column

    try:
        data = np.array([[num(v) for v in r] for r in rows[1:] if r], dtype=np.float64)
    except ValueError:
        raise UsageError(f"{path}: not a numeric CSV below its header") from None
    if data.ndim != 2 or data.shape[1] != len(header):
        raise UsageError(f"{path}: rows do not match the header's {len(header)} columns")
    return {h: data[:, i] for i, h in enumerate(header)}


def column(table: dict[str, Array], name: str, path: Path, required: bool = True) -> Array | None:
    for alias in ALIASES.get(name, (name,)):
        if alias in table:
            return table[alias]
    if required:
        raise UsageError(f"{path}: no column for {name} (looked for {', '.join(ALIASES.get(name, (name,)))})")
    return None


def final_errors(
    log: dict[str, Array], path: Path, target: tuple[float, float, float] | None
) -> dict[str, tuple[float, float]]:
    """Table 2: |desired - final| of the reference (planning) and of the run, X, Y (m), orientation (deg).
    The desired pose is `target` (x, y, psi in rad) or, without it, the final reference sample."""
    xr, yr, pr = (column(log, k, path) for k in ("x_ref", "y_ref", "psi_ref"))
    x, y, p = (column(log, k, path) for k in ("x", "y", "psi"))
    assert xr is not None and yr is not None and pr is not None and x is not None and y is not None
    assert p is not None
    tx, ty, tp = target if target is not None else (float(xr[-1]), float(yr[-1]), float(pr[-1]))

    def deg(a: float) -> float:
        return abs(math.degrees(math.remainder(a, 2 * math.pi)))

    return {
        "Position X [m]": (abs(float(xr[-1]) - tx), abs(float(x[-1]) - tx)),
        "Position Y [m]": (abs(float(yr[-1]) - ty), abs(float(y[-1]) - ty)),
        "Orientation [deg]": (deg(float(pr[-1]) - tp), deg(float(p[-1]) - tp)),
    }


def run(args: argparse.Namespace) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    log = read_table(args.log)
    ref = read_table(args.reference) if args.reference else None
    t = column(log, "t", args.log)
    assert t is not None
    get = {
        k: column(log, k, args.log, required=k in ("x_ref", "y_ref", "psi_ref", "x", "y", "psi"))
        for k in ALIASES
    }
    target = None
    if args.target is not None:
        target = (args.target[0], args.target[1], math.radians(args.target[2]))
    want = {
        "x": target[0] if target else float(get["x_ref"][-1]),  # type: ignore[index]
        "y": target[1] if target else float(get["y_ref"][-1]),  # type: ignore[index]
    }
    fig, ax = plt.subplots(3, 2, figsize=(11, 12))
    a = ax[0, 0]
    a.plot(get["x_ref"], get["y_ref"], "k--", label="reference")
    a.plot(get["x"], get["y"], "b", label="measured")
    a.plot([want["x"]], [want["y"]], "r+", ms=12, label="desired")
    a.set(xlabel="X [m]", ylabel="Y [m]", title="Fig. 2: gripper trajectory on the XY plane", aspect="equal")
    a.legend()
    for a, k, title in (
        (ax[0, 1], "x", "Fig. 3: gripper position X"),
        (ax[1, 0], "y", "Fig. 3: gripper position Y"),
    ):
        a.plot(t, get[f"{k}_ref"], "k--", label="reference")
        a.plot(t, get[k], "b", label="measured")
        a.axhline(want[k], color="r", lw=0.8, label="desired")
        a.set(xlabel="t [s]", ylabel=f"{k.upper()} [m]", title=title)
        a.legend()
    a = ax[1, 1]
    a.plot(t, np.degrees(get["psi_ref"]), "k--", label="reference")  # type: ignore[arg-type]
    a.plot(t, np.degrees(get["psi"]), "b", label="measured")  # type: ignore[arg-type]
    a.set(xlabel="t [s]", ylabel="psi_g [deg]", title="Fig. 4 (left): gripper orientation")
    a.legend()
    a = ax[2, 0]
    if get["psi_ch"] is not None:
        a.plot(t, np.degrees(get["psi_ch"]), "b", label="measured")
    if ref is not None:
        a.plot(ref["t"], np.degrees(ref["psi_ch"]), "k--", label="reference (simulation)")
    a.set(xlabel="t [s]", ylabel="psi_ch [deg]", title="Fig. 4 (right): chaser orientation")
    a.legend()
    a = ax[2, 1]
    for j, c in zip((1, 2, 3), ("b", "g", "m"), strict=True):
        th = get[f"theta{j}"]
        if th is not None:
            a.plot(t, np.degrees(th), c, label=f"theta{j}")
        if ref is not None:
            a.plot(ref["t"], np.degrees(ref[f"theta{j}"]), c + "--", lw=0.8, label=f"theta{j} reference")
    a.set(xlabel="t [s]", ylabel="joint angle [deg]", title="Fig. 5: manipulator joints")
    a.legend(fontsize=7)
    fig.tight_layout()
    out = args.output or args.log.with_suffix(".png")
    try:
        fig.savefig(out, dpi=90)
    except OSError as exc:
        raise HostError(f"cannot write {out}: {exc.strerror or exc}") from None
    plt.close(fig)
    errs = final_errors(log, args.log, target)
    desired = "the target" if target is not None else "the final reference"
    print(f"Table 2: gripper final positioning errors (absolute values, vs {desired}), {args.log}")
    print(f"{'Parameter':<20}{'Reference':>12}{'Run':>12}")
    for k, (ref_err, run_err) in errs.items():
        print(f"{k:<20}{ref_err:>12.4f}{run_err:>12.4f}")
    print(f"plot written to {out}")
    return 0
