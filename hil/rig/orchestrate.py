"""Flying every run: parallel slots (each its own vcan, UDP port, ptys and process), retries, fly.json."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from dataclasses import asdict
from pathlib import Path

from hil import hogs
from hil.paths import REPO
from hil.rig import procedure
from hil.rig.flight import LOCKSTEP_NICE, Flight, initial_state
from hil.rig.monitor import overload
from hil.rig.prepare import TRAJ, TRAJ_ALT, log
from hil.rig.runs import DILATION, RunDef

ATTEMPTS = 2  # a real-time run the machine did not keep up with (overload) is flown once more
RETRY_DILATION = 1.5  # a real-time run the machine did not keep up with flies once more, this much slower
STAGGER_S = 5.0  # between the start-ups of the parallel slots (imports, firmware boot, upload)


def fly_one(out: Path, rd: RunDef, port_kind: str, dil: float, iface: str, slot: int) -> int:
    """One run in this process (a slot of fly_all): its own vcan interface, UDP port and ptys."""
    mode = os.environ.get("RUN_ON_VCAN", "direct")
    if os.geteuid() == 0:
        # `host upload` and the status polls must not starve a real-time flight: this process runs at
        # nice 10, its plant and firmware at -5 (lockstep ones at LOCKSTEP_NICE).
        os.nice(10)
    busy = hogs.start(rd.hogs, LOCKSTEP_NICE)
    if busy:
        log(f"{rd.name}: {len(busy)} CPU hog(s) beside this flight")
    try:
        return fly_attempts(out, rd, port_kind, dil, iface, slot, mode)
    finally:
        hogs.stop(busy)


def attempt(fl: Flight, out: Path) -> int:
    """One attempt at the run; an error is recorded in its result (the report fails the rig)."""
    traj = out / TRAJ
    try:
        procedure.fly(fl, traj, out / TRAJ_ALT, initial_state(traj))
        return 0
    except Exception as e:
        fl.result["error"] = repr(e)
        log(f"{fl.rd.name}: ERROR {e!r}")
        return 1
    finally:
        fl.close()


def fly_attempts(out: Path, rd: RunDef, port_kind: str, dil: float, iface: str, slot: int, mode: str) -> int:
    """The run; once more if the machine did not keep up (a real-time run: slower)."""
    rc = 1
    for n in range(ATTEMPTS):
        fl = Flight(rd, out, mode, iface, dil, port_kind, slot)
        fl.result["attempt"] = n + 1
        rc = attempt(fl, out)
        # lockstep flights do not depend on the machine: flown once
        why = None if fl.lockstep else overload(fl.result, fl.dir, rd.kind, rc, fl.dilation)
        if why is None:
            break
        if n == ATTEMPTS - 1:  # the last attempt is the run's result, overloaded or not
            fl.result["overloaded"] = why
            fl.save()
            break
        fl.result["retried_because"] = why
        fl.save()
        shutil.move(str(fl.dir), str(fl.dir.with_name(f"{fl.dir.name}.attempt{n + 1}")))
        dil *= RETRY_DILATION
        log(f"{rd.name}: {why}; once more with dilation {dil:g}")
    return rc


def make_iface(name: str) -> bool:
    """A further vcan interface for a parallel slot (root only, as in the guest)."""
    if Path(f"/sys/class/net/{name}").exists():
        return True
    if os.geteuid() != 0 or shutil.which("ip") is None:
        return False
    ok = subprocess.run(["ip", "link", "add", "dev", name, "type", "vcan"], check=False).returncode == 0
    return ok and subprocess.run(["ip", "link", "set", "up", name], check=False).returncode == 0


def slot_ifaces(iface0: str, parallel: int) -> list[str]:
    """iface0 and up to parallel - 1 further vcan interfaces (as many as can be made)."""
    ifaces = [iface0]
    for i in range(1, parallel):
        name = f"vcan{i}" if iface0 != f"vcan{i}" else f"vcanx{i}"
        if not make_iface(name):
            break
        ifaces.append(name)
    return ifaces


def slot_command(out: Path, rd: RunDef, port_kind: str, dil: float, iface: str, slot: int) -> list[str]:
    """`python -m hil.rig fly-one` of a run in a slot (its RunDef in a file beside the runs)."""
    spec = out / "runs" / f".{rd.name}.json"
    spec.write_text(json.dumps(asdict(rd)))
    return [
        sys.executable, "-m", "hil.rig", "fly-one", "--out", str(out), "--run-spec", str(spec),
        "--port-kind", port_kind, "--dilation", str(dil), "--iface", iface, "--slot", str(slot),
    ]  # fmt: skip


def run_slots(
    out: Path, runs: list[RunDef], port_kind: str, dil: float, ifaces: list[str]
) -> tuple[dict[str, float], int]:
    """Every run in its own process, one per slot at a time; (wall s per run, failed processes)."""
    pending = list(runs)
    running: dict[int, tuple[subprocess.Popen[bytes], RunDef, float]] = {}
    walls: dict[str, float] = {}
    errors = 0
    while pending or running:
        for slot, iface in enumerate(ifaces):
            if slot in running or not pending:
                continue
            rd = pending.pop(0)
            cmd = slot_command(out, rd, port_kind, dil, iface, slot)
            running[slot] = (subprocess.Popen(cmd, cwd=REPO), rd, time.monotonic())
            time.sleep(STAGGER_S)
        for slot, (p, rd, ts) in list(running.items()):
            if p.poll() is not None:
                errors += p.returncode != 0
                walls[rd.name] = round(time.monotonic() - ts, 1)
                del running[slot]
        time.sleep(0.5)
    return walls, errors


def fly_all(out: Path, runs: list[RunDef], port_kind: str, dilation: float | None, parallel: int) -> int:
    """Every run, up to `parallel` at a time (each on its own vcan interface), one process per run."""
    mode = os.environ.get("RUN_ON_VCAN", "direct")
    dil = dilation if dilation is not None else DILATION.get(mode, DILATION["guest"])
    t0 = time.monotonic()
    ifaces = slot_ifaces(os.environ.get("RUN_ON_VCAN_IFACE", "vcan0"), parallel)
    log(f"{len(runs)} runs, {len(ifaces)} at a time on {', '.join(ifaces)} ({mode}, dilation {dil:g})")
    (out / "runs").mkdir(parents=True, exist_ok=True)
    walls, errors = run_slots(out, runs, port_kind, dil, ifaces)
    wall = time.monotonic() - t0
    fly = {
        "mode": mode,
        "dilation": dil,
        "parallel": len(ifaces),
        "wall_s": wall,
        "run_wall_s": walls,
        "runs": [asdict(r) for r in runs],
        "errors": errors,
    }
    (out / "fly.json").write_text(json.dumps(fly, indent=1))
    log(f"flew {len(runs)} runs in {wall:.1f} s ({mode}, dilation {dil:g}, {len(ifaces)} in parallel)")
    return 0
