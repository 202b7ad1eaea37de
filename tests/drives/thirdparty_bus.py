"""Test fixtures: third-party (python-canopen LocalNode) drives on a python-can virtual bus, a fake clock."""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import canopen

from hil.thirdparty.drive import Cia402Drive
from hil.thirdparty.joint import SimpleJoint, Units

REPO = Path(__file__).resolve().parents[2]
EDS = REPO / "drives" / "ovf-drive.eds"
FW_CONF = REPO / "firmware" / "ovf-fw.conf"
_channels = itertools.count()
QUIET_S = 0.05  # frames(): the bus is quiet after this long without a frame


def wait_until(cond: Callable[[], bool], timeout: float = 10.0) -> bool:
    """Polls cond until it holds (the virtual bus delivers in a thread): generous, for a busy machine."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.002)
    return cond()


@dataclass
class Clock:
    t: float = 100.0

    def __call__(self) -> float:
        return self.t


@dataclass
class Rig:
    """Drives on one virtual channel, with a raw python-can bus on it to play the master."""

    channel: str
    net: Any
    master: Any
    clock: Clock
    drives: dict[int, Cia402Drive] = field(default_factory=dict)
    joints: dict[int, SimpleJoint] = field(default_factory=dict)
    log: list[tuple[int, bytes]] = field(default_factory=list)  # every frame frames() returned

    def send(self, cob: int, data: bytes) -> None:
        self.master.send(can.Message(arbitration_id=cob, data=data, is_extended_id=False))

    def frames(self, timeout: float = 0.2) -> list[tuple[int, bytes]]:
        """Every frame until the bus has been quiet for QUIET_S (the first awaited up to timeout s).
        Heartbeats are returned but do not count as traffic: a producer time near QUIET_S (e.g.
        0x1017 = 50 ms) would otherwise keep the bus from ever being quiet."""
        out: list[tuple[int, bytes]] = []
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0 and (m := self.master.recv(left)) is not None:
            out.append((m.arbitration_id, bytes(m.data)))
            if not 0x701 <= m.arbitration_id <= 0x77F:
                deadline = time.monotonic() + QUIET_S
        self.log.extend(out)
        return out

    def host_args(self) -> list[str]:
        return ["--bustype", "virtual", "--channel", self.channel, "--timeout", "2", "--listen", "0.5"]


def make_rig(
    units: dict[int, Units] | None = None, nodes: tuple[int, ...] = (1, 2, 3), eds: Path = EDS
) -> Rig:
    channel = f"drives-test-{next(_channels)}-{time.monotonic_ns()}"
    net = canopen.Network()
    net.connect(interface="virtual", channel=channel)
    master = can.Bus(interface="virtual", channel=channel)
    rig = Rig(channel, net, master, Clock())
    for n in nodes:
        u = (units or {}).get(n, Units())
        rig.joints[n] = SimpleJoint(u)
        rig.drives[n] = Cia402Drive(net, n, eds, rig.joints[n], u, clock=rig.clock)
    for d in rig.drives.values():
        d.power_on()
    return rig


def close(rig: Rig) -> None:
    for d in rig.drives.values():
        d.stop()
    rig.net.disconnect()
    rig.master.shutdown()
