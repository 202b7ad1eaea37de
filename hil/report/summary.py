"""The Table-2 summary of the graded runs, the mismatch runs beside them, and the report's text summary."""

from __future__ import annotations

import contextlib
import math
from pathlib import Path
from typing import Any

from hil.report.runfiles import load_sim


def stats(values: list[float]) -> dict[str, float | None]:
    """min, max and average of values (None each when there are none)."""
    if not values:
        return {"min": None, "max": None, "avg": None}
    return {"min": float(min(values)), "max": float(max(values)), "avg": float(sum(values) / len(values))}


def table(group: list[dict[str, Any]]) -> dict[str, Any]:
    """Table 2 (final error) and the tracking, clearance, drift and overrun figures of a group of runs."""
    mt = [r["metrics"] for r in group if "metrics" in r and "final_error" in r["metrics"]]
    fe = [m["final_error"] for m in mt]
    tk = [r["metrics"]["tracking"] for r in group if "metrics" in r and "tracking" in r["metrics"]]
    return {
        "n": len(fe),
        "x_m": stats([e["x_m"] for e in fe]),
        "y_m": stats([e["y_m"] for e in fe]),
        "psi_deg": stats([e["psi_deg"] for e in fe]),
        "rms_tracking_m": stats([t["rms_pos_m"] for t in tk]),
        "max_tracking_m": stats([t["max_pos_m"] for t in tk]),
        "min_clearance_m": stats([m["min_clearance_m"] for m in mt]),
        "chaser_drift_max_deg": stats([m["chaser_drift"]["max_vs_planner_deg"] for m in mt]),
        "overruns": stats([float(r["overruns"]) for r in group]),
        "overruns_in_run": stats(
            [float(r["overruns_in_run"]) for r in group if r["overruns_in_run"] is not None]
        ),
    }


def mismatch_row(out: Path, r: dict[str, Any]) -> dict[str, Any]:
    """A mismatch run beside the nominal ones: its final error on the truth against the campaign's
    target, and the drawn values that matter most (camera bias, drift)."""
    row: dict[str, Any] = {"seed": r["seed"], "ok": r["ok"], "within_target": r.get("within_target"),
                           "faults": r.get("faults")}  # fmt: skip
    m = r.get("metrics", {})
    row["final_error"] = m.get("final_error")
    row["min_clearance_m"] = m.get("min_clearance_m")
    with contextlib.suppress(OSError, ValueError, KeyError):
        drawn = load_sim(out / "runs" / r["name"])["mismatch"]["drawn"]
        row["drawn"] = {k: v for k, v in drawn.items() if k.startswith(("vision_bias", "drift"))}
    return row


# The rows of the text table: report.json key, label, scale, decimals.
TABLE_ROWS = [
    *((key, f"final {short:4s} [{unit:3s}]   ", scale, 4) for key, short, unit, scale in (
        ("x_m", "x", "mm", 1000), ("y_m", "y", "mm", 1000), ("psi_deg", "psi", "deg", 1))),
    *((key, f"{label:22s}", scale, digits) for key, label, scale, digits in (
        ("rms_tracking_m", "RMS tracking [mm]", 1000, 3),
        ("max_tracking_m", "max tracking [mm]", 1000, 3),
        ("min_clearance_m", "min clearance [mm]", 1000, 3),
        ("chaser_drift_max_deg", "chaser drift [deg]", 1, 4))),
]  # fmt: skip


# What the summary's tables measure, beside `host plot`'s Table 2 of the same runs (figures.py), which
# is the firmware's view: the gripper pose it logged (camera and encoders) at its last RUNNING row.
TRUTH_TITLE = (
    "  Table 2 on the simulated truth (the plant's gripper at the end of the hold; `host plot`'s "
    "Table 2 is the firmware's logged view):"
)


def table_lines(rep: dict[str, Any]) -> list[str]:
    """The Table-2 summary of the graded runs, feed-forward on and off, on the simulated truth."""
    lines: list[str] = [TRUTH_TITLE] if any(t["n"] for t in rep["table2"].values() if "n" in t) else []
    for key, title in (("feedforward_on", "feed-forward on"), ("feedforward_off", "feed-forward off")):
        t = rep["table2"][key]
        if not t["n"]:
            continue
        lines.append(f"  {title}: {t['n']} runs            min        max        avg")
        for name, label, scale, digits in TABLE_ROWS:
            lines.append(
                f"    {label}" + "  ".join(f"{t[name][k] * scale:9.{digits}f}" for k in ("min", "max", "avg"))
            )
    return lines


def mismatch_lines(rep: dict[str, Any]) -> list[str]:
    """The mismatch runs' final errors, on the true body their plant integrated."""
    lines = []
    for name, m in rep.get("mismatch", {}).items():
        fe = m.get("final_error")
        err = (
            "no final error"
            if not fe
            else (f"X {fe['x_m'] * 1000:.3f} mm, Y {fe['y_m'] * 1000:.3f} mm, psi {fe['psi_deg']:.4f} deg")
        )
        verdict = "within target" if m.get("within_target") else "NOT within target"
        lines.append(f"  {name}: final error on its true body (simulated truth) {err} -> {verdict}")
    return lines


def realtime_lines(rep: dict[str, Any]) -> list[str]:
    """The real-time flights' SYNC latency and the SYNC counter of every run."""
    lines = []
    for name, rt in rep["realtime"].items():
        lat = rt.get("latency") or {}
        fig = "/".join(f"{lat.get(k, math.nan):.2f}" for k in ("min_ms", "median_ms", "p99_ms", "max_ms"))
        lines.append(
            f"  {name}: SYNC latency min/median/p99/max {fig} ms wall, {rt['overruns']} overruns "
            f"-> {rt['realtime']}"
        )
    counters = rep["sync_counter"]
    if counters:
        follow = [n for n, c in counters.items() if c["plant_follows_counter"]]
        jumps = {n: c["sync_jumps"] for n, c in counters.items() if c["sync_jumps"]}
        lines.append(
            f"  SYNC counter 1..{max(c['overflow'] for c in counters.values())} in {len(counters)} runs: "
            f"the plant followed it in {len(follow)}; jumps (skipped ticks) {jumps or 'none'}"
        )
    return lines


def hog_count(hogs: int) -> str:
    """RunDef.hogs in words (-1: one per CPU, hil/hogs.py)."""
    return "one CPU hog per CPU" if hogs < 0 else f"{hogs} CPU hog{'s' if hogs != 1 else ''}"


def comparison_lines(rep: dict[str, Any]) -> list[str]:
    """The hogs' runs against their twins and, if asked for, this rig output against another."""
    lines = []
    for c in rep["reproducibility"]:
        same = {f: "identical" if c.get(f) else "DIFFERS" for f in ("truth.bin", "telemetry.csv")}
        lines.append(
            f"  {c['run']} ({hog_count(c['hogs'])}) vs {c['twin']}: truth.bin {same['truth.bin']}, "
            f"telemetry.csv {same['telemetry.csv']}"
        )
    if "compared" in rep:
        cmp = rep["compared"]
        identical = [c["run"] for c in cmp["runs"] if c["ok"]]
        why = "" if cmp["ok"] else " -> DIFFERS: " + cmp.get("error", str(cmp["runs"]))
        lines.append(
            f"  compared with {cmp['with']}: {len(identical)} of {len(cmp['runs'])} lockstep runs "
            f"byte-identical with the same verdict{why}"
        )
    return lines


def drill_line(name: str, d: dict[str, Any] | None) -> str:
    """One drill's reaction and verdict."""
    if d is None:
        return f"  {name}: no result"
    if "invalid" in d:
        return f"  {name}: INVALID: {d['invalid']}"
    if "reaction_cycles" in d:
        return (
            f"  {name}: commanded safe after {d['reaction_cycles']} cycles, drives safe after "
            f"{d['safe_cycles']} (bound {d['bound_cycles']}), fault {d['fw_first_fault']} "
            f"-> {'ok' if d['ok'] else 'FAIL'}"
        )
    return f"  {name}: {d}"


def summary_text(rep: dict[str, Any]) -> str:
    """What `make hil` prints: the report.json figures that matter, and the verdict."""
    lines = [
        "HIL report (build/hil/report.json)",
        *table_lines(rep),
        *mismatch_lines(rep),
        *realtime_lines(rep),
        *comparison_lines(rep),
    ]
    lines += [drill_line(name, d) for name, d in rep["drills"].items()]
    lines.append(
        f"  rig wall time: {rep['rig']['wall_s']} s, flights {rep['rig']['fly_wall_s']} s "
        f"({rep['rig']['mode']}, dilation {rep['rig']['dilation']})"
    )
    lines.append("  PASS" if rep["pass"] else f"  FAIL: {', '.join(rep['failures']) or 'no runs'}")
    return "\n".join(lines)
