"""Fixtures of the link tests: the firmware harness (native or ARM under qemu-arm) behind a pty relay."""

from __future__ import annotations

import shutil
import subprocess
import time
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


class Firmware:
    """One harness process serving fw_path; its trajectory file and log folder live in work."""

    def __init__(self, exe: Path, arm: bool, device: str, work: Path, extra: tuple[str, ...] = ()) -> None:
        self.exe, self.arm, self.device, self.work, self.extra = exe, arm, device, work, extra
        self.traj = work / "traj.bin"
        self.proc: subprocess.Popen[bytes] | None = None

    def start(self) -> Firmware:
        cmd = [str(self.exe), self.device, str(self.traj), str(self.work), *self.extra]
        if self.arm:
            assert QEMU, "qemu-arm not installed"
            cmd.insert(0, QEMU)
        self.proc = subprocess.Popen(cmd, stderr=subprocess.DEVNULL)
        time.sleep(0.5 if self.arm else 0.15)
        return self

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


@pytest.fixture
def line() -> Iterator[Relay]:
    r = Relay().start()
    yield r
    r.stop()


@pytest.fixture
def firmware(harnesses: dict[str, Path], line: Relay, tmp_path: Path) -> Iterator[Firmware]:
    fw = Firmware(harnesses["native"], False, line.fw_path, tmp_path).start()
    yield fw
    fw.stop()
