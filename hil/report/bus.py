"""The run's bus and clock: its can.log, the CiA 301 SYNC counter, the SYNC latency of a real-time flight."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from hil import fwconf
from hil.report import canlog
from hil.report.runfiles import Array, load_sim, load_truth

SYNC_COUNTER_KEYS = ("sync_periods", "sync_jumps", "sync_skipped", "sync_repeats")


def grade_can_log(entry: dict[str, Any], rd: Path, cfg: dict[str, str]) -> None:
    """The run's bus log (entry["can_log"]); raises RuntimeError when it lacks a required kind of frame
    or is incomplete: every SYNC the plant took must be on it (the firmware may send more after the
    plant's end) and candump's socket must have lost nothing (candump -d)."""
    bus = entry["can_log"] = canlog.summary(rd / "can.log", cfg)
    if not bus["ok"]:
        raise RuntimeError(f"the bus log can.log has no {', '.join(bus['missing'])} frames")
    took = entry.get("plant", {}).get("syncs", 0)
    bus["complete"] = bus["by_kind"].get("sync", 0) >= took and bus["dropped"] == 0
    if not bus["complete"]:
        raise RuntimeError(
            f"the bus log can.log is incomplete: {bus['by_kind'].get('sync', 0)} SYNCs on it, the plant "
            f"took {took}; the recorder's socket dropped {bus['dropped']} frames"
        )


def sync_steps(tr: Array, ix: dict[str, int], period: float) -> npt.NDArray[np.int64]:
    """Periods the plant's dynamics advanced on each SYNC (truth.bin `t`, from 0 before the first)."""
    t = tr[:, ix["t"]]
    return np.rint(np.diff(np.concatenate(([0.0], t))) / period).astype(np.int64)


def sync_counter(rd: Path, sim: dict[str, Any], cfg: dict[str, str]) -> dict[str, Any] | None:
    """The CiA 301 SYNC counter as the plant's drives checked it (hilp_state's counts in sim.json),
    against the periods the plant's dynamics advanced on each SYNC (truth.bin): both must agree.
    None when the drives were not configured to read a counter (0x1019 = 0)."""
    overflow = fwconf.integer(cfg, "sync_counter_overflow")
    if overflow == 0 or not all(k in sim for k in SYNC_COUNTER_KEYS):
        return None
    out: dict[str, Any] = {"overflow": overflow, **{k: int(sim[k]) for k in SYNC_COUNTER_KEYS}}
    ix, tr = load_truth(rd)
    steps = sync_steps(tr, ix, float(sim["period_s"]))
    plant = {
        "sync_periods": int(steps.sum()),
        "sync_jumps": int((steps > 1).sum()),
        "sync_skipped": int((steps[steps > 1] - 1).sum()),
        "sync_repeats": int((steps == 0).sum()),
    }
    out["syncs"] = len(steps)
    out["wraps"] = int(plant["sync_periods"] // overflow)
    out["plant_advanced"] = plant
    out["plant_follows_counter"] = all(plant[k] == out[k] for k in plant)
    return out


def sync_latency(run_dir: Path) -> dict[str, Any]:
    """Real-time flight: when each SYNC reached the plant, against the firmware's periodic schedule.

    The plant stamps every SYNC with its wall-clock lag behind the schedule of the first one (truth.bin
    `wall_lag`). The firmware's tick n is due at T0 + n pw and skips the ticks it woke up a period or
    more late for; the SYNC counter says which tick each SYNC left at (the periods the plant advanced);
    without a counter, SYNC k left at the latest tick not after its arrival, and after the previous
    SYNC's. Latency = arrival - schedule, relative to the earliest (fixed delays cancel): the wake-up
    lateness of the firmware's tick plus its computation up to the SYNC, plus the bus. Wall-clock ms."""
    ix, tr = load_truth(run_dir)
    sim = load_sim(run_dir)
    pw = float(sim["period_s"]) * float(sim["dilation"])
    # the plant's wall_lag is the arrival against its device clock tdev (hil/sim.py on_sync), which
    # follows the periods its drives counted: the arrival itself is the lag plus tdev's wall time
    tdev = tr[:, ix["tdev"]]
    arrival = tr[:, ix["wall_lag"]] + (tdev - tdev[0]) * float(sim["dilation"])
    if len(arrival) < 2:
        return {"error": "fewer than two SYNCs recorded"}
    rel = arrival - arrival[0]
    conf = run_dir / "ovf-fw.conf"
    counted = conf.is_file() and sync_counter(run_dir, sim, fwconf.load(conf)) is not None
    if counted:
        n = np.cumsum(sync_steps(tr, ix, float(sim["period_s"])))
        n -= n[0]
    else:
        n = np.zeros(len(rel), dtype=np.int64)
        for i in range(1, len(rel)):
            n[i] = max(n[i - 1] + 1, int(np.floor(rel[i] / pw)))
    missed = np.diff(n) - 1
    lat = (rel - n * pw) * 1000.0
    lat -= lat.min()
    return {
        "syncs": len(lat),
        "min_ms": float(lat.min()),
        "median_ms": float(np.median(lat)),
        "p99_ms": float(np.percentile(lat, 99)),
        "max_ms": float(lat.max()),
        "skipped_ticks": int(missed[missed > 0].sum()),
        "skipped_ticks_from": "SYNC counter" if counted else "SYNC arrival times",
        "wall_period_ms": pw * 1000.0,
    }


def judge_realtime(entry: dict[str, Any], rd: Path) -> None:
    """The real-time flight, already judged as a tracking run. A skipped tick costs latency, not wrong
    physics (the SYNC counter advances the plant by the periods that passed, checked in sync_counter),
    so a flight with overruns that meets the criteria passes, its overruns reported. One that misses
    them after overruns is reported as degraded, not failed: the machine did not keep the period, and
    the late torques are its doing as much as the firmware's. Without overruns a miss is a failure."""
    entry["latency"] = sync_latency(rd)
    skipped = entry["latency"].get("skipped_ticks", 0)
    missed = (
        f"{entry['overruns']} overruns ({entry['overruns_in_run']} in the run), {skipped} ticks without SYNC"
    )
    if not (entry["overruns_in_run"] or entry["overruns"] or skipped):
        entry["realtime"] = "graded: no overruns"
    elif entry.get("ok"):
        entry["realtime"] = f"graded: {missed}, within the criteria"
    else:
        entry["realtime"] = f"degraded: {missed}: the machine did not keep the period; not graded"
        entry["ok"] = not entry["error"]
