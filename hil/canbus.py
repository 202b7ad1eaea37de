"""CAN access for the simulated drives: python-can's socketcan bus, or a bare AF_CAN raw socket (faster)."""

from __future__ import annotations

import socket
import struct
from typing import Protocol

_FRAME = struct.Struct("=IB3x8s")  # struct can_frame
_FILTER = struct.Struct("=II")
CAN_EFF_FLAG = 0x80000000
CAN_RTR_FLAG = 0x40000000
CAN_ERR_FLAG = 0x20000000
CAN_SFF_MASK = 0x7FF


class Port(Protocol):
    """What the drive simulation needs from the bus: filtered receive with timeout, send."""

    def recv(self, timeout: float) -> tuple[int, bytes] | None: ...

    def send(self, can_id: int, data: bytes) -> bool: ...

    def close(self) -> None: ...


class RawPort:
    """A SocketCAN raw socket: one system call per frame, no per-frame objects (used in the guest)."""

    def __init__(self, iface: str, ids: list[int] | None) -> None:
        """ids: the standard data frames received (None: every one)."""
        self.sock = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
        if ids is None:
            filt = _FILTER.pack(0, CAN_EFF_FLAG | CAN_RTR_FLAG)
        else:
            filt = b"".join(_FILTER.pack(i, CAN_SFF_MASK | CAN_EFF_FLAG | CAN_RTR_FLAG) for i in ids)
        self.sock.setsockopt(socket.SOL_CAN_RAW, socket.CAN_RAW_FILTER, filt)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.sock.bind((iface,))
        self._timeout: float | None = None
        self.tx_errors = 0

    def recv(self, timeout: float) -> tuple[int, bytes] | None:
        if timeout != self._timeout:
            self.sock.settimeout(timeout)
            self._timeout = timeout
        try:
            raw = self.sock.recv(16)
        except TimeoutError:
            return None
        can_id, dlc, data = _FRAME.unpack(raw)
        return can_id & CAN_SFF_MASK, data[:dlc]

    def send(self, can_id: int, data: bytes) -> bool:
        try:
            self.sock.send(_FRAME.pack(can_id, len(data), data))
            return True
        except OSError:
            self.tx_errors += 1
            return False

    def close(self) -> None:
        self.sock.close()


class PythonCanPort:
    """The same over python-can's socketcan interface (the project's CAN library; about 10x the cost)."""

    def __init__(self, iface: str, ids: list[int] | None) -> None:
        import can

        self._can = can
        self.bus = can.Bus(
            interface="socketcan",
            channel=iface,
            can_filters=[
                {"can_id": i, "can_mask": CAN_SFF_MASK if ids is not None else 0, "extended": False}
                for i in (ids if ids is not None else [0])
            ],
            receive_own_messages=False,
        )
        self.tx_errors = 0

    def recv(self, timeout: float) -> tuple[int, bytes] | None:
        msg = self.bus.recv(timeout)
        if msg is None or msg.is_error_frame or msg.is_remote_frame:
            return None
        return int(msg.arbitration_id), bytes(msg.data)

    def send(self, can_id: int, data: bytes) -> bool:
        try:
            self.bus.send(self._can.Message(arbitration_id=can_id, data=data, is_extended_id=False))
            return True
        except self._can.CanError:
            self.tx_errors += 1
            return False

    def close(self) -> None:
        self.bus.shutdown()


def open_port(kind: str, iface: str, ids: list[int] | None) -> Port:
    """A port receiving the standard data frames of ids (None: every one)."""
    if kind == "raw":
        return RawPort(iface, ids)
    if kind == "python-can":
        return PythonCanPort(iface, ids)
    raise ValueError(f"unknown CAN port kind {kind!r} (raw, python-can)")
