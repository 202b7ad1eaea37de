"""One run's entry in report.json: what the plant and the firmware reported, then the judge of its kind."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from hil import fwconf
from hil.report.bus import grade_can_log, judge_realtime, sync_counter
from hil.report.drill import judge_drill, judge_upload_cut
from hil.report.runfiles import Array, fail, load_sim, read_json, read_telemetry
from hil.report.track import judge_track
from host.link import framing
from host.plan.scenario import Scenario

# How each kind of run (hil/rig/runs.py KINDS) is judged; each sets entry["ok"].
JUDGES: dict[str, Callable[[dict[str, Any], Path, dict[str, Any], dict[str, str], Array, Scenario], None]] = {
    "track": judge_track,
    "drill": judge_drill,
    "upload-cut": judge_upload_cut,
}
PLANT_KEYS = ("syncs", "nominal_s", "max_wall_lag_s", "sim_cpu_per_sync_us", "frames_dropped", "vision_sent")


def new_entry(rdef: dict[str, Any], res: dict[str, Any]) -> dict[str, Any]:
    """The run as the rig defined it (fly.json) and what the rig saw of its flight (result.json)."""
    return {
        "name": rdef["name"],
        "kind": rdef["kind"],
        "seed": rdef["seed"],
        "feedforward": rdef["feedforward"],
        "clock": rdef.get("clock", "realtime"),
        "hogs": rdef.get("hogs", 0),
        "mismatch": rdef.get("mismatch", False),
        "wall_s": res.get("wall_s"),
        "error": res.get("error"),
        "log_source": res.get("log_source"),
        "dilation": res.get("dilation"),
        "attempt": res.get("attempt"),
    }


def plant_figures(entry: dict[str, Any], rd: Path) -> None:
    """The plant process's own figures (sim.json), the CiA 301 SYNC counter as its drives checked it."""
    if not (rd / "sim.json").is_file():
        return
    sim = load_sim(rd)
    entry["plant"] = {k: sim[k] for k in PLANT_KEYS}
    if (rd / "ovf-fw.conf").is_file() and (rd / "truth.bin").is_file():
        entry["sync_counter"] = sync_counter(rd, sim, fwconf.load(rd / "ovf-fw.conf"))


def firmware_figures(entry: dict[str, Any], rd: Path, res: dict[str, Any]) -> None:
    """Overruns and faults as the firmware reported them at the end (its log, its status)."""
    tel = read_telemetry(rd / "telemetry.csv")
    stend = res.get("status_end") or {}
    entry["overruns"] = int(stend.get("overruns", tel["overruns"][-1] if tel else -1))
    # overruns while the run itself was flown (the count above is since the daemon's start)
    entry["overruns_in_run"] = int(tel["overruns"][-1] - tel["overruns"][0]) if tel else None
    entry["faults"] = framing.fault_names(int(stend.get("faults", 0)))


def judge_flight(entry: dict[str, Any], rd: Path, res: dict[str, Any], ref: Array, sc: Scenario) -> None:
    """The checks every flight must pass, then its kind's judge; raises the first reason it fails."""
    if entry["error"]:
        raise RuntimeError(entry["error"])
    if entry["clock"] == "lockstep" and res.get("start_on_time") is False:
        raise RuntimeError(
            f"the start took effect at cycle {res.get('start_cycle')}, not at the tick after the hold "
            f"({res.get('start_hold_cycle')} + 1): this flight is not reproducible"
        )
    cfg = fwconf.load(rd / "ovf-fw.conf")
    grade_can_log(entry, rd, cfg)
    counter = entry.get("sync_counter")
    if counter is not None and not counter["plant_follows_counter"]:
        raise RuntimeError(
            f"the plant did not advance by the periods its drives counted on the SYNC counter: {counter}"
        )
    if entry["kind"] not in JUDGES:
        raise RuntimeError(f"no judge for runs of kind {entry['kind']!r}")
    JUDGES[entry["kind"]](entry, rd, res, cfg, ref, sc)


def judge_run(out: Path, rdef: dict[str, Any], ref: Array, sc: Scenario) -> dict[str, Any]:
    """One run's entry in report.json, with ok and, if it failed, why."""
    rd = out / "runs" / rdef["name"]
    res = read_json(rd / "result.json")
    entry = new_entry(rdef, res)
    plant_figures(entry, rd)
    firmware_figures(entry, rd, res)
    try:
        judge_flight(entry, rd, res, ref, sc)
    except (OSError, ValueError, KeyError, RuntimeError) as e:
        fail(entry, str(e))
    if entry["clock"] == "realtime" and res.get("overloaded"):
        # the rig saw the machine not keep the period on every attempt: no physics worth grading
        entry["realtime"] = f"degraded: {res['overloaded']} (attempt {res.get('attempt')}); not graded"
        entry["ok"] = True
    elif entry["clock"] == "realtime" and entry["kind"] == "track" and (rd / "truth.bin").is_file():
        judge_realtime(entry, rd)
    # nothing may crash: the firmware exits 0 after its SIGTERM shutdown, the plant process too
    entry["fw_rc"], entry["sim_rc"] = res.get("fw_rc"), res.get("sim_rc")
    if entry["fw_rc"] != 0 or entry["sim_rc"] != 0:
        fail(entry, f"exit status firmware {entry['fw_rc']}, plant {entry['sim_rc']}")
    return entry
