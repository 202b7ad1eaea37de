"""The CAN side of `host drives`: a python-canopen network over python-can, node scan, SDO transfers."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import can
import canopen
from canopen.sdo.exceptions import SdoAbortedError, SdoCommunicationError

from host.drives import objects as o
from host.errors import HostError


class BusError(HostError):
    """The CAN interface cannot be opened or used: exit status 1, with what to check."""


class SdoTransferError(Exception):
    """An SDO transfer failed: abort code (0 for no answer) and the decoded text."""

    def __init__(self, code: int, text: str) -> None:
        super().__init__(text)
        self.code = code


def abort_text(code: int) -> str:
    """'SDO abort 0x06020000 (Object does not exist)' for any CiA 301 abort code."""
    desc = SdoAbortedError.CODES.get(code, "unknown abort code")
    return f"SDO abort 0x{code:08X} ({desc})"


@dataclass
class Seen:
    """What a scan saw of one node."""

    node: int
    sdo: bool = False  # answered the SDO probe of 0x1000
    nmt_state: int | None = None  # last heartbeat / boot-up byte
    boot_up: bool = False


NMT_STATES = {0x00: "boot-up", 0x04: "stopped", 0x05: "operational", 0x7F: "pre-operational"}


@dataclass
class Bus:
    """An open python-canopen network; close() (or `with`) shuts the python-can bus down."""

    channel: str
    bustype: str
    timeout_s: float
    bitrate: int | None = None
    net: Any = None
    nodes: dict[int, Any] = field(default_factory=dict)

    def __enter__(self) -> Bus:
        kwargs: dict[str, Any] = {"interface": self.bustype, "channel": self.channel}
        if self.bitrate is not None:
            kwargs["bitrate"] = self.bitrate
        net = canopen.Network()
        try:
            net.connect(**kwargs)
        except (OSError, can.CanError, ValueError, ImportError, NotImplementedError) as exc:
            hint = (
                f"is it up? `ip link set {self.channel} up type can bitrate 1000000` (or a vcan: "
                f"`ip link add dev {self.channel} type vcan`), or pick another with --interface/--bustype"
                if self.bustype == "socketcan"
                else "check --bustype/--channel against python-can's interface list"
            )
            raise BusError(
                f"cannot open CAN interface {self.channel!r} ({self.bustype}): {exc}; {hint}"
            ) from exc
        self.net = net
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def close(self) -> None:
        if self.net is not None:
            try:
                self.net.disconnect()
            except (OSError, can.CanError):
                pass
            self.net = None

    def send(self, cob: int, data: bytes) -> None:
        """Sends one frame; a full transmit queue is retried for up to timeout_s."""
        deadline = time.monotonic() + self.timeout_s
        while True:
            try:
                self.net.send_message(cob, data)
                return
            except can.CanOperationError as exc:
                if time.monotonic() > deadline:
                    raise BusError(
                        f"{self.channel}: cannot send 0x{cob:03X}: {exc} (bus off or unplugged?)"
                    ) from exc
                time.sleep(0.002)

    def scan(self, ids: range, listen_s: float) -> dict[int, Seen]:
        """Nodes that answer an SDO upload of 0x1000 or send a heartbeat / boot-up within listen_s."""
        seen: dict[int, Seen] = {}
        lock = threading.Lock()

        def on_sdo(cob: int, _data: bytearray, _ts: float) -> None:
            with lock:
                seen.setdefault(cob - 0x580, Seen(cob - 0x580)).sdo = True

        def on_hb(cob: int, data: bytearray, _ts: float) -> None:
            if len(data) < 1:
                return
            with lock:
                s = seen.setdefault(cob - 0x700, Seen(cob - 0x700))
                s.nmt_state = data[0] & 0x7F
                s.boot_up = s.boot_up or data[0] == 0

        for n in ids:
            self.net.subscribe(0x580 + n, on_sdo)
            self.net.subscribe(0x700 + n, on_hb)
        try:
            t0 = time.monotonic()
            for n in ids:  # upload initiate 0x1000:00
                self.send(0x600 + n, bytes([0x40, 0x00, 0x10, 0x00, 0, 0, 0, 0]))
            time.sleep(max(0.0, listen_s - (time.monotonic() - t0)))
        finally:
            for n in ids:
                self.net.unsubscribe(0x580 + n, on_sdo)
                self.net.unsubscribe(0x700 + n, on_hb)
        with lock:
            return {n: seen[n] for n in sorted(seen) if n in ids}

    def node(self, n: int, od: Any = None) -> Any:
        if n not in self.nodes:
            node = canopen.RemoteNode(n, od if od is not None else canopen.ObjectDictionary())  # type: ignore[no-untyped-call]
            node.sdo.RESPONSE_TIMEOUT = self.timeout_s
            node.sdo.MAX_RETRIES = 1
            self.net.add_node(node)
            self.nodes[n] = node
        return self.nodes[n]

    def _transfer(self, n: int, ob: o.Obj, go: Callable[[Any], bytes | None]) -> bytes | None:
        """One SDO transfer; an answer that belongs to an earlier, timed-out request (a slow node) is
        dropped and the request made again, twice at most."""
        for attempt in range(3):
            try:
                return go(self.node(n).sdo)
            except SdoAbortedError as exc:
                raise SdoTransferError(exc.code, abort_text(exc.code)) from exc
            except SdoCommunicationError as exc:
                if "instead" in str(exc) and attempt < 2:
                    time.sleep(self.timeout_s)  # let the late answers arrive, then ask again
                    continue
                raise SdoTransferError(0, f"no SDO answer within {self.timeout_s:g} s ({exc})") from exc
        raise AssertionError("unreachable")

    def upload(self, n: int, ob: o.Obj) -> int:
        """ob of node n, decoded; SdoTransferError on an abort or no answer."""
        data = self._transfer(n, ob, lambda sdo: bytes(sdo.upload(ob.index, ob.sub)))
        try:
            return o.decode(data or b"", ob.data_type)
        except ValueError as exc:
            raise SdoTransferError(0, f"bad answer: {exc}") from exc

    def download(self, n: int, ob: o.Obj, value: int) -> None:
        data = o.encode(value, ob.data_type)
        self._transfer(n, ob, lambda sdo: sdo.download(ob.index, ob.sub, data))

    def nmt(self, n: int, command: int) -> None:
        """NMT command (0x01 start, 0x80 pre-operational, 0x81 reset node, 0x82 reset communication)."""
        self.send(0x000, bytes([command, n]))
