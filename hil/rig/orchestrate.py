"""Flying every run: parallel slots (each its own vcan, UDP port, ptys and process), retries, fly.json."""

from __future__ import annotations

import json
import multiprocessing
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import asdict
from pathlib import Path
from types import FrameType

from hil import hogs
from hil.rig import procedure
from hil.rig.flight import LOCKSTEP_NICE, Flight, initial_state
from hil.rig.monitor import overload
from hil.rig.prepare import TRAJ, TRAJ_ALT, log
from hil.rig.runs import DILATION, RunDef

ATTEMPTS = 2  # a real-time run the machine did not keep up with (overload) is flown once more
RETRY_DILATION = 1.5  # a real-time run the machine did not keep up with flies once more, this much slower
# At least this long between two start-ups of parallel slots when a real-time run is among them (its
# clock does not wait for a plant and firmware booting beside it); lockstep start-ups are not spread.
STAGGER_S = 5.0
# One attempt of a lockstep run takes ~30 s on an idle 2-core machine and was seen at ~500 s at load
# ~30; one still going after this is hung. The margin: the guest's clock, which measures it, ran at
# 0.45x the host's on a loaded machine (and ahead of it in tests/drives). A real-time run's own waits
# (hil/rig/procedure.py) add at most REALTIME_BUDGET_NOMINAL_S nominal seconds, dilated.
ATTEMPT_BUDGET_S = 1800.0
REALTIME_BUDGET_NOMINAL_S = 120.0
KILL_GRACE_S = 60.0  # a run over its budget: SIGTERM (its flight ends its processes), then SIGKILL


def run_budget_s(rd: RunDef, dil: float) -> float:
    """Wall seconds every attempt of a run may take together before the rig ends it as hung."""
    if rd.clock == "lockstep":  # flown once
        return ATTEMPT_BUDGET_S
    return sum(
        ATTEMPT_BUDGET_S + REALTIME_BUDGET_NOMINAL_S * dil * RETRY_DILATION**n for n in range(ATTEMPTS)
    )


def fly_budget_s(runs: list[RunDef], dil: float, parallel: int) -> float:
    """Wall seconds the fly step may take: every run within its budget on `parallel` slots (the greedy
    schedule's bound: the budgets' sum over the slots plus the longest), plus KILL_GRACE_S each."""
    budgets = [run_budget_s(r, dil) + KILL_GRACE_S for r in runs] or [0.0]
    return sum(budgets) / max(1, parallel) + max(budgets)


def fly_one(out: Path, rd: RunDef, port_kind: str, dil: float, iface: str, slot: int, cpu: int | None) -> int:
    """One run in this process (a slot of fly_all): its own vcan interface, UDP port and ptys; a lockstep
    run's plant and firmware on CPU cpu."""
    mode = os.environ.get("RUN_ON_VCAN", "direct")
    if os.geteuid() == 0:
        # `host upload` and the status polls must not starve a real-time flight: this process runs at
        # nice 10, its plant and firmware at -5 (lockstep ones at LOCKSTEP_NICE).
        os.nice(10)
    busy = hogs.start(rd.hogs, LOCKSTEP_NICE)
    if busy:
        log(f"{rd.name}: {len(busy)} CPU hog(s) beside this flight")
    try:
        return fly_attempts(out, rd, port_kind, dil, iface, slot, mode, cpu)
    finally:
        hogs.stop(busy)


class RunTerminatedError(Exception):
    """SIGTERM: the run went over its budget (run_slots)."""


def _terminated(signum: int, _frame: FrameType | None) -> None:
    raise RunTerminatedError(f"signal {signum}: the run went over its wall-clock budget")


def attempt(fl: Flight, out: Path) -> int:
    """One attempt at the run; an error is recorded in its result (the report fails the rig)."""
    traj = out / TRAJ
    try:
        procedure.fly(fl, traj, out / TRAJ_ALT, initial_state(traj))
        return 0
    except RunTerminatedError as e:  # no second attempt
        fl.result["error"] = repr(e)
        log(f"{fl.rd.name}: ERROR {e!r}")
        raise
    except Exception as e:
        fl.result["error"] = repr(e)
        log(f"{fl.rd.name}: ERROR {e!r}")
        return 1
    finally:
        fl.close()


def fly_attempts(
    out: Path, rd: RunDef, port_kind: str, dil: float, iface: str, slot: int, mode: str, cpu: int | None
) -> int:
    """The run; once more if the machine did not keep up (a real-time run: slower)."""
    rc = 1
    for n in range(ATTEMPTS):
        fl = Flight(rd, out, mode, iface, dil, port_kind, slot, cpu)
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


def cpus() -> list[int]:
    """The CPUs this process may run on."""
    return sorted(os.sched_getaffinity(0))


def place(cpus: list[int], flying: list[int | None]) -> int:
    """The CPU for a lockstep run beside the runs flying on `flying` (None: not pinned): the one with
    the fewest of them, the lowest of those. A lockstep run's plant and firmware pin their sending
    threads to one CPU (docs/hil.md "Lockstep"); left to chance, two runs on one CPU of two can leave
    the other idle for a whole flight."""
    return min(cpus, key=lambda c: (flying.count(c), c))


class Slot:
    """A run flying in its process; ended with SIGTERM (then SIGKILL) once over its budget."""

    def __init__(
        self, p: multiprocessing.process.BaseProcess, rd: RunDef, t0: float, budget_s: float, cpu: int | None
    ) -> None:
        self.p, self.rd, self.t0, self.budget_s, self.cpu = p, rd, t0, budget_s, cpu
        self.terminated_at: float | None = None

    def done(self) -> bool:
        if not self.p.is_alive():
            self.p.join()
            return True
        now = time.monotonic()
        if self.terminated_at is None and now - self.t0 > self.budget_s:
            log(f"{self.rd.name}: still flying after its budget of {self.budget_s:.0f} s wall: ending it")
            self.terminated_at = now
            self.p.terminate()
        elif self.terminated_at is not None and now - self.terminated_at > KILL_GRACE_S:
            self.p.kill()
        return False

    @property
    def failed(self) -> bool:
        return self.p.exitcode != 0


def slot_process(
    out: Path, rd: RunDef, port_kind: str, dil: float, iface: str, slot: int, cpu: int | None
) -> Slot:
    """fly_one of a run in a child forked from this process: the rig's modules are imported already
    (in the TCG guest a fresh interpreter importing them costs ~7 s of CPU per run)."""
    ctx = multiprocessing.get_context("fork")
    sys.stdout.flush()
    sys.stderr.flush()

    def child() -> None:
        signal.signal(signal.SIGTERM, _terminated)  # over its budget: the flight's clean-up still runs
        sys.exit(fly_one(out, rd, port_kind, dil, iface, slot, cpu))

    p = ctx.Process(target=child, name=rd.name, daemon=False)
    p.start()
    return Slot(p, rd, time.monotonic(), run_budget_s(rd, dil), cpu)


def run_slots(
    out: Path, runs: list[RunDef], port_kind: str, dil: float, ifaces: list[str], slot_base: int = 0
) -> tuple[dict[str, float], int]:
    """Every run in its own process, one per slot at a time, each lockstep run on the least busy CPU,
    start-ups at least STAGGER_S apart beside a real-time run; (wall s per run, failed processes)."""
    pending = list(runs)
    running: dict[int, Slot] = {}
    walls: dict[str, float] = {}
    errors = 0
    last_start = -STAGGER_S
    mine = cpus()
    t_begin = time.monotonic()
    while pending or running:
        for slot, iface in enumerate(ifaces):
            if slot in running or not pending:
                continue
            realtime = any(r.clock == "realtime" for r in [pending[0], *(s.rd for s in running.values())])
            if realtime and time.monotonic() - last_start < STAGGER_S:
                continue
            rd = pending.pop(0)
            cpu = place(mine, [s.cpu for s in running.values()]) if rd.clock == "lockstep" else None
            running[slot] = slot_process(out, rd, port_kind, dil, iface, slot_base + slot, cpu)
            last_start = time.monotonic()
            on = "" if cpu is None else f" on CPU {cpu}"
            log(f"{rd.name}: flies in slot {slot_base + slot}{on} (fly step +{last_start - t_begin:.1f} s)")
        for slot, sl in list(running.items()):
            if sl.done():
                errors += sl.failed
                walls[sl.rd.name] = round(time.monotonic() - sl.t0, 1)
                since = time.monotonic() - t_begin
                log(f"{sl.rd.name}: slot free after {walls[sl.rd.name]} s (fly step +{since:.1f} s)")
                del running[slot]
        time.sleep(0.25)
    return walls, errors


def fly_all(
    out: Path,
    runs: list[RunDef],
    port_kind: str,
    dilation: float | None,
    parallel: int,
    slot_base: int = 0,
    fly_json: str = "fly.json",
) -> int:
    """Every run, up to `parallel` at a time (each on its own vcan interface), one process per run;
    slots numbered from slot_base (their UDP ports), the summary in out/fly_json."""
    mode = os.environ.get("RUN_ON_VCAN", "direct")
    dil = dilation if dilation is not None else DILATION.get(mode, DILATION["guest"])
    t0 = time.monotonic()
    ifaces = slot_ifaces(os.environ.get("RUN_ON_VCAN_IFACE", "vcan0"), parallel)
    log(f"{len(runs)} runs, {len(ifaces)} at a time on {', '.join(ifaces)} ({mode}, dilation {dil:g})")
    (out / "runs").mkdir(parents=True, exist_ok=True)
    walls, errors = run_slots(out, runs, port_kind, dil, ifaces, slot_base)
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
    (out / fly_json).write_text(json.dumps(fly, indent=1))
    log(f"flew {len(runs)} runs in {wall:.1f} s ({mode}, dilation {dil:g}, {len(ifaces)} in parallel)")
    return 0
