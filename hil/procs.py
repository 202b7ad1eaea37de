"""The rig's child processes: a function of this interpreter in a forked child (Forked), and ending one."""

from __future__ import annotations

import contextlib
import gc
import os
import signal
import subprocess
import sys
import time
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import IO, Protocol

WAIT_POLL_S = 0.05  # Forked.wait with a timeout: how often it looks


class Proc(Protocol):
    """What the rig asks of a child: subprocess.Popen, or Forked."""

    @property
    def pid(self) -> int: ...

    @property
    def returncode(self) -> int | None: ...

    def poll(self) -> int | None: ...

    def wait(self, timeout: float | None = None) -> int: ...

    def send_signal(self, sig: int) -> None: ...

    def kill(self) -> None: ...


class Forked:
    """main() in a child forked from this process, without exec: nothing imported again (in the TCG
    guest a fresh interpreter importing the plant costs seconds of CPU). Its stdin and stdout are pipes
    to this process (binary file objects, as Popen's), its stderr the given file; cwd is its working
    directory and preexec runs in the child first (as Popen's preexec_fn). main's return value is the
    exit status; an exception is printed to its stderr and exits 1. Nothing of this process's call
    stack runs in the child: it ends with os._exit, whatever happens."""

    def __init__(
        self, main: Callable[[], int], stderr: IO[bytes], cwd: Path, preexec: Callable[[], None] | None = None
    ) -> None:
        in_r, in_w = os.pipe()
        out_r, out_w = os.pipe()
        sys.stdout.flush()
        sys.stderr.flush()
        pid = os.fork()
        if pid == 0:  # the child: never returns
            _child(main, in_r, out_w, stderr.fileno(), (in_w, out_r), cwd, preexec)
        os.close(in_r)
        os.close(out_w)
        self._pid = pid
        self._rc: int | None = None
        self.stdin: IO[bytes] = os.fdopen(in_w, "wb")
        self.stdout: IO[bytes] = os.fdopen(out_r, "rb")

    @property
    def pid(self) -> int:
        return self._pid

    @property
    def returncode(self) -> int | None:
        return self._rc

    def _reap(self, flags: int) -> int | None:
        if self._rc is None:
            pid, status = os.waitpid(self._pid, flags)
            if pid == self._pid:
                self._rc = os.waitstatus_to_exitcode(status)  # -N for signal N, as Popen's
        return self._rc

    def poll(self) -> int | None:
        return self._reap(os.WNOHANG)

    def wait(self, timeout: float | None = None) -> int:
        if timeout is None:
            rc = self._reap(0)
            assert rc is not None
            return rc
        t_end = time.monotonic() + timeout
        while (rc := self._reap(os.WNOHANG)) is None:
            if time.monotonic() >= t_end:
                raise subprocess.TimeoutExpired(f"forked child {self._pid}", timeout)
            time.sleep(WAIT_POLL_S)
        return rc

    def send_signal(self, sig: int) -> None:
        if self.poll() is None:
            os.kill(self._pid, sig)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)


def _child(
    main: Callable[[], int],
    stdin_fd: int,
    stdout_fd: int,
    stderr_fd: int,
    parents: tuple[int, ...],
    cwd: Path,
    preexec: Callable[[], None] | None,
) -> None:
    rc = 1
    try:
        for fd in parents:
            os.close(fd)
        os.dup2(stdin_fd, 0)
        os.dup2(stdout_fd, 1)
        os.dup2(stderr_fd, 2)
        os.close(stdin_fd)
        os.close(stdout_fd)
        sys.stdin = open(0, closefd=False)  # the child's own standard streams
        sys.stdout = open(1, "w", buffering=1, closefd=False)
        sys.stderr = open(2, "w", buffering=1, closefd=False)
        for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGCHLD):
            signal.signal(sig, signal.SIG_DFL)
        os.chdir(cwd)
        gc.freeze()  # the parent's objects: never collected here (no finalizer of theirs runs)
        if preexec is not None:
            preexec()
        rc = main()
    except SystemExit as e:
        rc = e.code if isinstance(e.code, int) else 1
    except BaseException:
        traceback.print_exc()
    finally:
        try:
            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os._exit(rc)


def batch() -> None:
    """This process as a batch task (SCHED_BATCH, its nice level kept), if the system has the policy: a
    wake-up does not preempt the task running on its CPU. Beside a lockstep flight's two sides and its
    bus recorder, which wake each other with every frame, that turns a context switch per frame (each
    one a TLB flush under TCG) into one per burst; the time each gets stays its nice level's share."""
    with contextlib.suppress(OSError, AttributeError):
        os.sched_setscheduler(0, os.SCHED_BATCH, os.sched_param(0))


def terminate(p: Proc, grace_s: float) -> None:
    """SIGTERM p if it still runs; SIGKILL it if it has not exited after grace_s; reap it either way."""
    if p.poll() is not None:
        return
    p.send_signal(signal.SIGTERM)
    try:
        p.wait(grace_s)
    except subprocess.TimeoutExpired:
        p.kill()
        p.wait()
