"""report.json: how many runs end within the target on the plant's truth, error percentiles, sensitivity."""

from __future__ import annotations

import itertools
import math
from typing import Any

import numpy as np

from campaign.runner import Run
from hil.report.criteria import MAX_ERR_PSI_DEG, MAX_ERR_X_M, MAX_ERR_Y_M

# Capture tolerance on the plant's truth: the HIL rig's pass criteria.
TARGET = {"x_m": MAX_ERR_X_M, "y_m": MAX_ERR_Y_M, "psi_deg": MAX_ERR_PSI_DEG}
# The keys of report.json, in order: the schema (docs/campaign.md).
KEYS = (
    "scenario",
    "runs",
    "within_target",
    "target",
    "collisions",
    "faults",
    "final_error",
    "rms_tracking_mm",
    "min_clearance_mm",
    "sensitivity",
    "worst_seeds",
)
AXES = ("x_mm", "y_mm", "psi_deg")
N_WORST = 10


def final_error(run: Run) -> tuple[float, float, float]:
    """Signed final error of the true gripper against the target: mm, mm, deg."""
    e = run["final_error"]
    return 1e3 * float(e[0]), 1e3 * float(e[1]), math.degrees(float(e[2]))


def clean(run: Run) -> bool:
    """Completed, no fault, no collision, plant integrated without error."""
    return bool(run["completed"]) and not run["faults"] and not run["collision"] and run["plant_status"] == 0


def within(run: Run) -> bool:
    """A clean run ending within the capture tolerance of the target on the truth."""
    ex, ey, ep = final_error(run)
    return (
        clean(run)
        and abs(ex) <= 1e3 * TARGET["x_m"]
        and abs(ey) <= 1e3 * TARGET["y_m"]
        and abs(ep) <= TARGET["psi_deg"]
    )


def badness(run: Run) -> float:
    """Largest final error relative to its tolerance; a run that is not clean is worse than any."""
    ex, ey, ep = final_error(run)
    rel = max(abs(ex) / (1e3 * TARGET["x_m"]), abs(ey) / (1e3 * TARGET["y_m"]), abs(ep) / TARGET["psi_deg"])
    return rel + (0.0 if clean(run) else 1e6)


def percentiles(values: list[float]) -> dict[str, float | None]:
    if not values:
        return {"p50": None, "p95": None, "p99": None, "max": None}
    a = np.asarray(values, dtype=np.float64)
    return {
        "p50": float(np.percentile(a, 50)),
        "p95": float(np.percentile(a, 95)),
        "p99": float(np.percentile(a, 99)),
        "max": float(a.max()),
    }


def low_tail(values: list[float]) -> dict[str, float | None]:
    """Clearance: the small end matters."""
    if not values:
        return {"min": None, "p1": None, "p5": None, "p50": None}
    a = np.asarray(values, dtype=np.float64)
    return {
        "min": float(a.min()),
        "p1": float(np.percentile(a, 1)),
        "p5": float(np.percentile(a, 5)),
        "p50": float(np.percentile(a, 50)),
    }


def sensitivity(runs: list[Run]) -> dict[str, dict[str, float]]:
    """Per drawn value, the correlation of the value with each signed final error over the clean runs.

    r^2 is the share of that error's variance the drawn value explains on its own (the drawn values
    are independent, so the shares of a linear plant add up to the whole). Values never drawn
    (switched off) are left out.
    """
    ok = [r for r in runs if clean(r)]
    if len(ok) < 3:
        return {}
    names = list(ok[0]["drawn"])
    X = np.array([[float(r["drawn"][n]) for n in names] for r in ok])
    E = np.array([final_error(r) for r in ok])
    out: dict[str, dict[str, float]] = {}
    for i, n in enumerate(names):
        x = X[:, i]
        if float(np.std(x)) == 0.0:
            continue
        row: dict[str, float] = {}
        for k, axis in enumerate(AXES):
            e = E[:, k]
            row[axis] = 0.0 if float(np.std(e)) == 0.0 else float(np.corrcoef(x, e)[0, 1])
        out[n] = row
    return out


def build(scenario: str, runs: list[Run]) -> dict[str, Any]:
    """report.json for the runs (exactly KEYS)."""
    faults: dict[str, int] = {}
    for r in runs:
        for name in r["faults"]:
            faults[name] = faults.get(name, 0) + 1
    errs = [final_error(r) for r in runs]
    clear = [1e3 * float(r["min_clearance_m"]) for r in runs if r["min_clearance_m"] is not None]
    worst = sorted(runs, key=badness, reverse=True)[:N_WORST]
    rep: dict[str, Any] = {
        "scenario": scenario,
        "runs": len(runs),
        "within_target": sum(1 for r in runs if within(r)),
        "target": dict(TARGET),
        "collisions": sum(1 for r in runs if r["collision"]),
        "faults": dict(sorted(faults.items())),
        "final_error": {axis: percentiles([abs(e[k]) for e in errs]) for k, axis in enumerate(AXES)},
        "rms_tracking_mm": percentiles([1e3 * float(r["rms_tracking_m"]) for r in runs]),
        "min_clearance_mm": low_tail(clear),
        "sensitivity": sensitivity(runs),
        "worst_seeds": [int(r["seed"]) for r in worst if badness(r) > 0.0],
    }
    assert tuple(rep) == KEYS
    return rep


def check(rep: dict[str, Any], runs: int) -> list[str]:
    """What is wrong with a report that should hold `runs` runs (empty: nothing)."""
    bad: list[str] = []
    if tuple(rep) != KEYS:
        bad.append(f"keys {list(rep)} are not {list(KEYS)}")
        return bad
    if rep["runs"] != runs:
        bad.append(f"runs {rep['runs']} != {runs}")
    if rep["target"] != TARGET:
        bad.append(f"target {rep['target']} != {TARGET}")
    if not 0 <= rep["within_target"] <= rep["runs"]:
        bad.append(f"within_target {rep['within_target']} outside 0..{rep['runs']}")
    for axis in AXES:
        p = rep["final_error"].get(axis, {})
        vals = [p.get(k) for k in ("p50", "p95", "p99", "max")]
        if any(v is None for v in vals) or not all(a <= b for a, b in itertools.pairwise(vals)):
            bad.append(f"final_error.{axis} percentiles not ordered: {p}")
    if not isinstance(rep["faults"], dict) or any(int(v) < 1 for v in rep["faults"].values()):
        bad.append(f"faults {rep['faults']} not a name -> count table")
    if any(not -1.0 <= v <= 1.0 for row in rep["sensitivity"].values() for v in row.values()):
        bad.append("sensitivity correlations outside [-1, 1]")
    return bad
