"""A HIL run's bus in can-utils `candump -L` format (can.log) and what is on it, read with python-can."""

from __future__ import annotations

import io
import os
import re
import shutil
import subprocess
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import can

from hil import fwconf, procs
from hil.sim import LOCKSTEP_COB_ID

CANDUMP = "candump"  # can-utils
# candump's socket receive buffer (bytes; it asks SO_RCVBUFFORCE, root in the guest, else up to
# net.core.rmem_max, which hil/vm/init.sh raises): ~8000 frames, seconds of a lockstep flight while
# the recorder is descheduled.
RCVBUF = 1 << 23
COB_NMT = 0x000
# CiA 301 function codes (bits 10..7 of an 11-bit COB-id) of the frames that are not configured ids.
FC_EMCY, FC_SDO_TX, FC_SDO_RX, FC_HEARTBEAT = 0x080, 0x580, 0x600, 0x700
# A run's bus log must show the master's network management, its SYNC and both PDO directions.
REQUIRED = ("nmt", "sync", "rpdo", "tpdo")
# candump -d: "DROPCOUNT: dropped 3 CAN frames on 'vcan0' socket (total drops 7)" (SO_RXQ_OVFL)
DROPCOUNT = re.compile(r"^DROPCOUNT: .*\(total drops (\d+)\)")


@dataclass
class Recording:
    """A running `candump -L -d`: it writes to a file in the local temporary directory (tmpfs in the
    guest: never waiting on the 9p share of the run directory while frames queue on its socket), moved
    to `path` when it stops."""

    proc: subprocess.Popen[bytes]
    tmp: Path
    path: Path


def record(iface: str, path: Path) -> Recording:
    """`candump -L -d iface` (log format, socket overflows reported) until stop()."""
    exe = shutil.which(CANDUMP)
    if exe is None:
        raise RuntimeError(f"{CANDUMP} not found: apt-get install can-utils")
    fd, name = tempfile.mkstemp(prefix=f"can-{path.parent.name}-", suffix=".log")
    out: IO[bytes] = os.fdopen(fd, "wb")
    try:
        cmd = [exe, "-L", "-d", "-r", str(RCVBUF), iface]
        # a batch task: the frames queue on its 8 MiB socket buffer and it takes them in bursts instead of
        # preempting the flight's processes for every frame (the report fails a log that lost any)
        rec = subprocess.Popen(cmd, stdout=out, stderr=subprocess.DEVNULL, preexec_fn=procs.batch)
        return Recording(rec, Path(name), path)
    finally:
        out.close()  # the child holds its own descriptor


def idle(pid: int) -> tuple[bool, int]:
    """(sleeping, CPU ticks used) of a process, from /proc/PID/stat."""
    st = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return st[0] == "S", int(st[11]) + int(st[12])


def stop(rec: Recording, timeout: float = 120.0) -> bool:
    """Ends a recording once candump has written everything queued on its socket (it does not drain
    the socket on SIGTERM, and a busy machine may leave it far behind the bus): after the bus went
    quiet, it is drained when it sleeps (in select: nothing left to read) twice, 0.5 s apart, without
    using CPU in between. True if it drained within timeout; it is signalled either way, and the log is
    moved to its place."""
    p = rec.proc
    t_end = time.monotonic() + timeout
    drained, last = False, -1
    while p.poll() is None and time.monotonic() < t_end:
        try:
            sleeping, ticks = idle(p.pid)
        except (OSError, IndexError, ValueError):
            break
        if sleeping and ticks == last:
            drained = True
            break
        last = ticks if sleeping else -1
        time.sleep(0.5)
    procs.terminate(p, 10)
    shutil.move(rec.tmp, rec.path)
    return drained


def classify(cfg: dict[str, str]) -> Callable[[int], str]:
    """The kind of a frame by its COB-id, with the ids of the run's firmware configuration."""
    named = {COB_NMT: "nmt", fwconf.integer(cfg, "sync_cob_id"): "sync", LOCKSTEP_COB_ID: "lockstep-release"}
    for j in (1, 2, 3):
        named[fwconf.integer(cfg, f"joint{j}_rpdo_cob_id")] = "rpdo"
        named[fwconf.integer(cfg, f"joint{j}_tpdo_cob_id")] = "tpdo"
    by_function = {FC_EMCY: "emcy", FC_SDO_TX: "sdo-tx", FC_SDO_RX: "sdo-rx", FC_HEARTBEAT: "heartbeat"}

    def kind(cob: int) -> str:
        return named.get(cob) or by_function.get(cob & 0x780, "other")

    return kind


def summary(path: Path, cfg: dict[str, str]) -> dict[str, Any]:
    """Frames per kind in a candump -L log (python-can's log reader), and whether the required are there."""
    kind = classify(cfg)
    counts: dict[str, int] = {}
    counters: list[int] = []  # the SYNCs' CiA 301 counter bytes
    first = last = None
    text = path.read_text()
    complete = text[: text.rfind("\n") + 1]  # a line cut off by a killed candump is not a frame
    lines = complete.splitlines(keepends=True)
    frames = [ln for ln in lines if ln.startswith("(")]  # candump's own remarks are not frames
    drops = [int(m.group(1)) for ln in lines if (m := DROPCOUNT.match(ln))]
    with can.CanutilsLogReader(io.StringIO("".join(frames))) as reader:
        for msg in reader:
            if msg.is_error_frame:
                k = "error"
            else:
                k = "other" if msg.is_extended_id else kind(int(msg.arbitration_id))
            counts[k] = counts.get(k, 0) + 1
            if k == "sync" and msg.dlc == 1:
                counters.append(int(msg.data[0]))
            first = msg.timestamp if first is None else first
            last = msg.timestamp
    missing = [k for k in REQUIRED if not counts.get(k)]
    return {
        "path": path.name,
        "torn_tail": len(complete) != len(text),
        "other_lines": len(lines) - len(frames),
        "frames": sum(counts.values()),
        "by_kind": dict(sorted(counts.items())),
        "wall_s": None if first is None or last is None else round(last - first, 6),
        "sync_counter": {
            "syncs_with_counter": len(counters),
            "min": min(counters, default=None),
            "max": max(counters, default=None),
        },
        "missing": missing,
        "ok": not missing,
        # frames the recorder's socket queue overflowed with (candump -d): the log is incomplete
        "dropped": max(drops, default=0),
    }
