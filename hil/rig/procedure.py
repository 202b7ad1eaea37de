"""What a flight does, per run kind: the lockstep schedule of holds and commands, or the real-time one.

A new kind of run is one entry in PROCEDURES (and its judge in hil/report/judge.py JUDGES)."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hil import fwconf
from hil.rig.flight import Flight, first_cycle
from hil.rig.runs import (
    AFTER_FAULT_S,
    DRILL_RECORD_S,
    HOLD_END_AFTER_S,
    HOLD_START_S,
    LINK_RUNS,
    START_AT_S,
)
from host._shared import lib

CUT_AFTER_BYTES = 40_000  # upload-cut: the cable is pulled after this much of the second upload
END_HOLD_GAP_S = 2.0  # lockstep: nominal time between the end hold and a kind's further hold


def track_record_s(traj: Path, cfg: dict[str, str]) -> float:
    """The trajectory, the firmware's hold at its end and HOLD_END_AFTER_S (nominal s)."""
    duration = float(traj.read_text().rstrip().rsplit("\n", 1)[1].split(",")[0])
    return duration + fwconf.num(cfg, "hold_after_end_s") + HOLD_END_AFTER_S


def cut_upload(fl: Flight, traj_alt: Path, before: dict[str, Any]) -> None:
    """An upload of B cut after CUT_AFTER_BYTES; A must still be stored afterwards (lockstep: while the
    clock stands)."""
    r = fl.result
    sent0 = fl.link.bytes_to_fw
    fl.link.cut_after(CUT_AFTER_BYTES)
    r["cut_upload_rc"] = fl.host("upload", str(traj_alt), "--quiet", "--retries", "2")
    r["cut_after_bytes"] = fl.link.bytes_to_fw - sent0
    size = traj_alt.stat().st_size if traj_alt.exists() else 0
    fl.event(f"cable cut after {r['cut_after_bytes']} bytes of the second upload (csv {size} bytes)")
    if not fl.lockstep:
        time.sleep(2.0)
    fl.link.reconnect()
    after = fl.held_status() if fl.lockstep else fl.wait_state({lib.FW_STATE_IDLE}, 60.0)
    r["traj_before"] = before["traj_sha"]
    r["traj_after"] = None if after is None else after["traj_sha"]
    r["previous_intact"] = after is not None and after["traj_sha"] == before["traj_sha"]


def stop_at_hold(fl: Flight) -> None:
    """The previous trajectory flies after the cut: stop it at the end hold."""
    fl.result["stop_rc"] = fl.command_at_hold(lib.LINK_T_STOP, "STOP")


@dataclass(frozen=True)
class Procedure:
    """One kind of run."""

    record_s: Callable[[Path, dict[str, str]], float]  # lockstep: nominal s from the start to the end hold
    realtime_s: float  # real-time: nominal s the run takes at most (the wait is 3 x this, dilated, + 60 s)
    after_s: float = 0.0  # real-time: nominal s recorded after the run ended
    at_idle: Callable[[Flight, Path, dict[str, Any]], None] | None = None  # before the start command
    at_end: Callable[[Flight], None] | None = None  # lockstep: at the end hold; one more hold follows


PROCEDURES: dict[str, Procedure] = {
    "track": Procedure(track_record_s, realtime_s=20.0 + 10.0),
    "drill": Procedure(lambda traj, cfg: DRILL_RECORD_S, realtime_s=START_AT_S + 5.0, after_s=AFTER_FAULT_S),
    "upload-cut": Procedure(
        lambda traj, cfg: START_AT_S, realtime_s=START_AT_S, at_idle=cut_upload, at_end=stop_at_hold
    ),
}


def fly(fl: Flight, traj: Path, traj_alt: Path, q0: list[float]) -> dict[str, Any]:
    """The run of fl on its clock."""
    return (fly_lockstep if fl.lockstep else fly_realtime)(fl, traj, traj_alt, q0)


def lockstep_holds(proc: Procedure, traj: Path, cfg: dict[str, str], via_link: bool) -> list[float]:
    """The nominal times at which the plant holds the firmware's clock (hil/sim.py Spec.holds)."""
    t_end = HOLD_START_S + proc.record_s(traj, cfg)
    holds = [HOLD_START_S, t_end] + ([t_end + END_HOLD_GAP_S] if proc.at_end else [])
    return ([0.0] if via_link else []) + holds


def start_lockstep(fl: Flight, traj: Path, q0: list[float], proc: Procedure) -> bool:
    """Config, plant, firmware; the trajectory uploaded at the first tick (LINK_RUNS) or stored before
    the start. True if this run exercises the link."""
    conf = fl.write_config()
    via_link = fl.rd.name in LINK_RUNS
    if not via_link:
        fl.store_trajectory(traj)
    fl.start_sim(conf, q0, holds=lockstep_holds(proc, traj, fwconf.load(conf), via_link))
    fl.start_fw(conf)
    if via_link:
        fl.wait_hold(120.0)
        fl.result["upload_rc"] = fl.host("upload", str(traj), "--quiet")
        if fl.result["upload_rc"] != 0:
            raise RuntimeError("host upload failed")
        fl.resume()
    return via_link


def fly_lockstep(fl: Flight, traj: Path, traj_alt: Path, q0: list[float]) -> dict[str, Any]:
    """The start command at HOLD_START_S, the end at a fixed nominal time: every flight of a seed the
    same, however fast or busy the machine. `host upload` and `host log` in the runs that exercise the
    link (LINK_RUNS), the firmware's own run log elsewhere (the link costs more wall time than the flight)."""
    r = fl.result
    proc = PROCEDURES[fl.rd.kind]
    via_link = start_lockstep(fl, traj, q0, proc)
    r["start_hold_cycle"] = fl.wait_hold(600.0)
    st = fl.held_status()
    if st is None or st["state"] != lib.FW_STATE_IDLE:
        r["status_end"] = st
        raise RuntimeError(f"firmware not idle at t = {HOLD_START_S} s: status {st}")
    fl.event("firmware idle")
    if proc.at_idle is not None:
        proc.at_idle(fl, traj_alt, st)
    r["start_rc"] = fl.command_at_hold(lib.LINK_T_START, "START")
    if r["start_rc"] != 0:
        r["status_end"] = fl.held_status()
        raise RuntimeError(f"host start failed; firmware status {r['status_end']}")
    run_id = st["run_id"] + 1  # the run this start began
    fl.wait_hold(3600.0)
    if proc.at_end is not None:
        proc.at_end(fl)
        fl.wait_hold(600.0)
    st = fl.held_status()
    if st is None or st["run_id"] != run_id:
        raise RuntimeError(f"status at the end hold: {st}")
    fl.event(f"run ended in state {st['state']}, faults 0x{st['faults']:x}")
    r["status_end"] = st
    if via_link:
        fl.fetch_log()
    else:
        fl.own_log()
    r["start_cycle"] = first_cycle(fl.dir / "telemetry.csv")
    r["start_on_time"] = r["start_cycle"] == r["start_hold_cycle"] + 1
    return r


def upload_cut_realtime(fl: Flight, traj: Path, traj_alt: Path) -> dict[str, Any]:
    """Upload A, then B with the cable pulled half-way: A must still be stored and fly."""
    r = fl.result
    r["upload_rc"] = fl.host("upload", str(traj), "--quiet")
    before = fl.status()
    assert before is not None
    cut_upload(fl, traj_alt, before)
    # The previous trajectory still flies: start it, stop it after a while.
    r["start_rc"] = fl.host("start")
    time.sleep(START_AT_S * fl.dilation)
    r["stop_rc"] = fl.host("stop")
    r["status_end"] = fl.wait_state({lib.FW_STATE_IDLE, lib.FW_STATE_FAULT}, 60.0)
    fl.fetch_log()
    return r


def fly_realtime(fl: Flight, traj: Path, traj_alt: Path, q0: list[float]) -> dict[str, Any]:
    """The board's periodic clock, dilated: upload, start, wait for the run's end over the link."""
    conf = fl.write_config()
    fl.start_sim(conf, q0)
    fl.start_fw(conf)
    st = fl.wait_state({lib.FW_STATE_IDLE}, 60.0 + 10.0 * fl.dilation)
    if st is None:
        raise RuntimeError("firmware never reached IDLE (drives not seen?)")
    fl.event("firmware idle")
    r = fl.result
    if fl.rd.kind == "upload-cut":
        return upload_cut_realtime(fl, traj, traj_alt)
    r["upload_rc"] = fl.host("upload", str(traj), "--quiet")
    if r["upload_rc"] != 0:
        raise RuntimeError("host upload failed")
    r["start_rc"] = fl.host("start")
    if r["start_rc"] != 0:
        r["status_end"] = fl.status()
        raise RuntimeError(f"host start failed; firmware status {r['status_end']}")
    st0 = fl.status()
    run_id = None if st0 is None else st0["run_id"]
    proc = PROCEDURES[fl.rd.kind]
    budget = proc.realtime_s * fl.dilation * 3 + 60
    st = fl.wait_state({lib.FW_STATE_IDLE, lib.FW_STATE_FAULT}, budget, lambda s: s["run_id"] == run_id)
    time.sleep(proc.after_s * fl.dilation)  # drills: the drives must stay safe afterwards
    if st is None:
        raise RuntimeError("the run did not end in time")
    fl.event(f"run ended in state {st['state']}, faults 0x{st['faults']:x}")
    r["status_end"] = st
    fl.fetch_log()
    return r
