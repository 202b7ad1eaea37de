"""Watching a flight: a /proc monitor of the plant and the firmware, and the machine-overload check."""

from __future__ import annotations

import contextlib
import json
import os
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from hil.rig.runs import HIL_RATE_HZ

MONITOR_PERIOD_S = 5.0
# Faults that a machine too slow for a real-time flight's period causes: heartbeat, TPDO, overrun.
COMM_FAULTS = (1 << 0) | (1 << 3) | (1 << 15)


def proc_usage(pid: int) -> tuple[float, int]:
    """(CPU seconds, resident kB) of a process, from /proc/PID/stat."""
    st = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    cpu = (int(st[11]) + int(st[12])) / os.sysconf("SC_CLK_TCK")
    rss = int(st[21]) * os.sysconf("SC_PAGE_SIZE") // 1024
    return cpu, rss


def mem_available() -> str | None:
    with contextlib.suppress(OSError):
        for ln in Path("/proc/meminfo").read_text().splitlines():
            if ln.startswith("MemAvailable"):
                return ln.split()[1] + "kB"
    return None


class Monitor:
    """Every MONITOR_PERIOD_S: free memory and the CPU seconds / RSS of each named process (a file)."""

    def __init__(self, path: Path, t0: float, pids: Callable[[], dict[str, int | None]]) -> None:
        self.path, self.t0, self.pids = path, t0, pids
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def line(self) -> str:
        parts = [f"{time.monotonic() - self.t0:7.1f}s"]
        avail = mem_available()
        if avail is not None:
            parts.append("avail " + avail)
        for name, pid in self.pids().items():
            if pid is None:
                continue
            with contextlib.suppress(OSError, IndexError, ValueError):
                cpu, rss = proc_usage(pid)
                parts.append(f"{name} cpu {cpu:.1f}s rss {rss}kB")
        return " ".join(parts)

    def _run(self) -> None:
        with self.path.open("w") as f:
            while not self._stop.is_set():
                f.write(self.line() + "\n")
                f.flush()
                self._stop.wait(MONITOR_PERIOD_S)

    def stop(self) -> None:
        self._stop.set()


def overload(result: dict[str, Any], run_dir: Path, kind: str, rc: int, dilation: float) -> str | None:
    """Why a real-time run failed for the machine rather than for the system under test, or None.

    Faults latched before the start command (run_id 0: firmware idle, no physics), a bring-up that did
    not reach IDLE while the plant lagged the nominal schedule by more than two wall-clock periods, or,
    in a tracking run, a communication fault (heartbeat, TPDO, overrun) while it lagged so: the machine
    did not keep up with the dilation.
    """
    st = result.get("status_end") or {}
    if rc != 0 and result.get("start_rc") not in (None, 0) and st.get("run_id", 1) == 0:
        return f"overload before the start (faults 0x{int(st.get('faults', 0)):x})"
    try:
        lag = float(json.loads((run_dir / "sim.json").read_text())["max_wall_lag_s"])
    except (OSError, ValueError, KeyError):
        return None
    behind = lag > 2.0 / HIL_RATE_HZ * dilation
    if rc != 0 and result.get("start_rc") is None and behind:  # the bring-up did not end in IDLE
        return f"no start: the plant lagged {lag:.2f} s behind the wall clock during the bring-up"
    if kind != "track" or not st:
        return None
    comm = int(st.get("faults", 0)) & COMM_FAULTS
    if comm and behind:
        return f"communication fault 0x{comm:x} while the plant lagged {lag:.2f} s behind the wall clock"
    return None
