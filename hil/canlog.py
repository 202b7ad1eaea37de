"""Recording a HIL run's bus in can-utils `candump -L` format (can.log); hil/report/canlog.py reads it."""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import IO

from hil import procs

CANDUMP = "candump"  # can-utils
# candump's socket receive buffer (bytes; it asks SO_RCVBUFFORCE, root in the guest, else up to
# net.core.rmem_max, which hil/vm/init.sh raises): ~8000 frames, seconds of a lockstep flight while
# the recorder is descheduled.
RCVBUF = 1 << 23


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
