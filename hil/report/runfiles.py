"""A flown run's files as the report reads them (sim.json, truth.bin, telemetry.csv), and fail()."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from hil import plant
from hil.paths import REPO
from host import dynamics
from host._shared import lib

Array = npt.NDArray[np.float64]

# State codes in truth.bin: the C drive model's hilp_cia402 (hil/plant/plant.h).
OP_ENABLED = lib.HILP_OPERATION_ENABLED
QUICK_STOP = lib.HILP_QUICK_STOP_ACTIVE
FAULT_REACTION = lib.HILP_FAULT_REACTION


def read_json(path: Path) -> dict[str, Any]:
    """A JSON file the rig wrote; {} when there is none."""
    return json.loads(path.read_text()) if path.is_file() else {}


def load_sim(run_dir: Path) -> dict[str, Any]:
    """The plant process's summary of its flight (sim.json)."""
    sim: dict[str, Any] = json.loads((run_dir / "sim.json").read_text())
    return sim


def load_truth(run_dir: Path) -> tuple[dict[str, int], Array]:
    """The plant's record, one row per SYNC (truth.bin), and the column of each field (sim.json)."""
    fields: list[str] = load_sim(run_dir)["fields"]
    raw = np.fromfile(run_dir / "truth.bin", dtype=np.float64)
    return {f: i for i, f in enumerate(fields)}, raw.reshape(-1, len(fields))


def per_drive(tr: Array, ix: dict[str, int], name: str) -> Array:
    """The columns name0, name1, ... of truth.bin (one per drive, or per coordinate of q)."""
    cols: list[int] = []
    while f"{name}{len(cols)}" in ix:
        cols.append(ix[f"{name}{len(cols)}"])
    return tr[:, cols]


def drives_enabled(tr: Array, ix: dict[str, int]) -> npt.NDArray[np.bool_]:
    """The rows at which every drive was in Operation enabled."""
    enabled: npt.NDArray[np.bool_] = np.all(per_drive(tr, ix, "state") == OP_ENABLED, axis=1)
    return enabled


def true_body(run_dir: Path) -> dynamics.Params | None:
    """The body a mismatch run's plant integrated (its drawn truth, sim.json); None: the nominal one."""
    sim = load_sim(run_dir)
    return plant.true_body(sim["mismatch"]["true_body"]) if "mismatch" in sim else None


def read_telemetry(path: Path) -> dict[str, Array] | None:
    """The firmware's log (telemetry.csv) by column; None when there is none or it cannot be read."""
    if not path.is_file():
        return None
    with path.open() as f:
        header = f.readline().strip().split(",")
    conv: dict[int | str, Callable[[str], Any]] = {header.index("faults"): lambda s: float(int(s, 16))}
    try:
        a = np.loadtxt(path, delimiter=",", skiprows=1, converters=conv, ndmin=2)
    except ValueError:
        return None
    return {h: a[:, i] for i, h in enumerate(header)} if a.size else None


def shown(path: Path) -> str:
    """A path for report.json: relative to the repository when it is inside it."""
    return str(path.relative_to(REPO)) if path.is_relative_to(REPO) else str(path)


def fail(entry: dict[str, Any], why: str) -> None:
    """Mark a run (or check) failed; the first reason given stays."""
    entry["ok"] = False
    entry["error"] = entry["error"] or why
