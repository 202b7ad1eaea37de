"""Ending a child process of the rig: SIGTERM, a grace period, then SIGKILL."""

from __future__ import annotations

import signal
import subprocess


def terminate(p: subprocess.Popen[bytes], grace_s: float) -> None:
    """SIGTERM p if it still runs; SIGKILL it if it has not exited after grace_s; reap it either way."""
    if p.poll() is not None:
        return
    p.send_signal(signal.SIGTERM)
    try:
        p.wait(grace_s)
    except subprocess.TimeoutExpired:
        p.kill()
        p.wait()
