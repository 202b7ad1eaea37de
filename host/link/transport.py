"""Serial transport over pyserial, with the OS reason (and errno) of every port failure turned into advice."""

from __future__ import annotations

import errno as _errno
import select
import time

import serial
from serial.tools import list_ports

from host.env import BAUD_RATES
from host.link.errors import NoAnswerError, PortError


def _known_ports() -> str:
    names = sorted(p.device for p in list_ports.comports())
    return ", ".join(names) if names else "none found"


def _open_error(port: str, exc: serial.SerialException) -> PortError:
    e = exc.errno if isinstance(exc.errno, int) else None
    if e == _errno.ENOENT or e == _errno.ENODEV or e == _errno.ENXIO:
        return PortError(
            f"serial port {port} does not exist: is the USB serial adapter plugged in? "
            f"(ports seen: {_known_ports()})",
            e,
        )
    if e == _errno.EACCES or e == _errno.EPERM:
        return PortError(
            f"no permission to open {port}: add your user to the 'dialout' group (then log in again)", e
        )
    if e in (_errno.EBUSY, _errno.EAGAIN, _errno.EWOULDBLOCK) or "lock" in str(exc).lower():
        return PortError(
            f"serial port {port} is busy: another program holds it (find it with `fuser {port}`)",
            e if e is not None else _errno.EBUSY,
        )
    return PortError(f"cannot open serial port {port}: {exc}", e)


class SerialTransport:
    """A raw 8N1 serial line, opened exclusively; read() waits at most the given time."""

    def __init__(self, port: str, baud: int = 115200, write_timeout: float = 5.0) -> None:
        if baud not in BAUD_RATES:
            raise PortError(f"unsupported baud rate {baud}: use one of {', '.join(map(str, BAUD_RATES))}")
        self.port = port
        self.baud = baud
        try:
            self._ser = serial.Serial(
                port,
                baud,
                timeout=0,
                write_timeout=write_timeout,
                exclusive=True,
                rtscts=False,
                xonxoff=False,
            )
        except serial.SerialException as exc:
            raise _open_error(port, exc) from None
        except OSError as exc:
            raise _open_error(port, serial.SerialException(exc.errno, str(exc))) from None
        try:
            self._ser.reset_input_buffer()
        except (serial.SerialException, OSError, AttributeError):
            pass

    def write(self, data: bytes) -> None:
        try:
            self._ser.write(data)
        except serial.SerialTimeoutException:
            raise NoAnswerError(
                f"could not send on {self.port}: the line is stalled (peer not reading, or flow control on)"
            ) from None
        except (serial.SerialException, OSError) as exc:
            raise PortError(
                f"write to {self.port} failed: {exc} (adapter unplugged?)", getattr(exc, "errno", None)
            ) from None

    def read(self, timeout: float) -> bytes:
        """Whatever arrives within timeout seconds (b'' if nothing)."""
        try:
            fd = self._ser.fileno()
            deadline = time.monotonic() + max(0.0, timeout)
            while True:
                n = self._ser.in_waiting
                if n:
                    return bytes(self._ser.read(n))
                left = deadline - time.monotonic()
                if left <= 0:
                    return b""
                ready, _, _ = select.select([fd], [], [], left)
                if ready:
                    n = self._ser.in_waiting
                    if n == 0:
                        # readable without data: hang-up of a pty peer; behave like silence
                        time.sleep(min(left, 0.01))
        except (serial.SerialException, OSError) as exc:
            raise PortError(
                f"read from {self.port} failed: {exc} (adapter unplugged?)", getattr(exc, "errno", None)
            ) from None

    def close(self) -> None:
        try:
            self._ser.close()
        except (serial.SerialException, OSError):
            pass

    def __enter__(self) -> SerialTransport:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
