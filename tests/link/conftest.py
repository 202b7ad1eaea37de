"""Fixtures of the link tests: the firmware harness (native or ARM under qemu-arm) behind a pty relay."""

from __future__ import annotations

import atexit
import queue
import shutil
import signal
import subprocess
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest

from link.relay import Relay

ROOT = Path(__file__).resolve().parents[2]
NATIVE = ROOT / "build/native/link/fw_harness"
ARM = ROOT / "build/arm/link/fw_harness"
QEMU = shutil.which("qemu-arm-static") or shutil.which("qemu-arm")


@pytest.fixture(scope="session")
def harnesses() -> dict[str, Path]:
    if (ROOT / "Makefile").exists():  # (a copied tree for long runs brings its binaries along)
        targets = [str(NATIVE.relative_to(ROOT)), str(ARM.relative_to(ROOT))]
        subprocess.run(["make", "-s", "-C", str(ROOT), *targets], check=True)
    return {"native": NATIVE, "arm": ARM}


_LIVE: set[subprocess.Popen[bytes]] = set()


HANG_GUARD_S = 600.0  # waits for the harness's events fail only after this: a hang, not a slow machine


def _drain(proc: subprocess.Popen[bytes], lines: queue.Queue[bytes]) -> None:
    """Reads the harness's stderr to its end (a full pipe would block it), handing on its lines."""
    assert proc.stderr is not None
    for raw in proc.stderr:
        lines.put(raw)


@atexit.register
def _kill_leftovers() -> None:
    """A harness left running by a failed test would reopen a reused pty name and answer another test."""
    for p in list(_LIVE):
        if p.poll() is None:
            p.kill()
            p.wait()
        _LIVE.discard(p)


class Firmware:
    """One harness process serving fw_path; its trajectory file and log folder live in work."""

    def __init__(self, exe: Path, arm: bool, device: str, work: Path, extra: tuple[str, ...] = ()) -> None:
        self.exe, self.arm, self.device, self.work, self.extra = exe, arm, device, work, extra
        self.traj = work / "traj.bin"
        self.proc: subprocess.Popen[bytes] | None = None

    def start(self) -> Firmware:
        """Starts the harness and returns once its link server says it is serving (signal handlers set,
        the stored trajectory checked, the line open), however long a busy machine makes that take."""
        cmd = [str(self.exe), self.device, str(self.traj), str(self.work), *self.extra]
        if self.arm:
            assert QEMU, "qemu-arm not installed"
            cmd.insert(0, QEMU)
        self.proc = proc = subprocess.Popen(cmd, stderr=subprocess.PIPE)
        _LIVE.add(proc)
        assert proc.stderr is not None
        for raw in proc.stderr:
            if raw.startswith(b"link: serving"):
                break
        else:
            raise AssertionError(f"fw_harness exited before it was ready (status {proc.wait()})")
        self.lines: queue.Queue[bytes] = queue.Queue()
        threading.Thread(target=_drain, args=(proc, self.lines), daemon=True).start()
        return self

    def __enter__(self) -> Firmware:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def stall(self) -> None:
        """Stalls the harness's control loop (SIGUSR2); returns once the loop says it is stalled."""
        assert self.proc is not None
        self.proc.send_signal(signal.SIGUSR2)
        while not self.lines.get(timeout=HANG_GUARD_S).startswith(b"fw_harness: loop stalled"):
            pass

    def resume(self) -> None:
        """Lets the stalled loop run again."""
        assert self.proc is not None
        self.proc.send_signal(signal.SIGUSR2)

    def kill(self) -> None:
        if self.proc and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=5)

    def stop(self) -> None:
        if self.proc and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)

    def stored(self) -> bytes | None:
        return self.traj.read_bytes() if self.traj.exists() else None


@pytest.fixture(autouse=True)
def _no_leftover_harness() -> Iterator[None]:
    """Every harness a test started is gone after it, whether the test passed or not."""
    yield
    _kill_leftovers()


@pytest.fixture
def line() -> Iterator[Relay]:
    r = Relay().start()
    yield r
    r.stop()


@pytest.fixture
def firmware(harnesses: dict[str, Path], line: Relay, tmp_path: Path) -> Iterator[Firmware]:
    with Firmware(harnesses["native"], False, line.fw_path, tmp_path) as fw:
        yield fw
