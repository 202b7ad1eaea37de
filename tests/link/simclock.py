"""The host side of a simulated serial line: replies due at simulated times, a clock the host's waits move."""

from __future__ import annotations


class SimClockLine:
    """`down` holds (time the reply's last byte arrives, bytes), earliest first; read() waits for
    the first that is due within `timeout`, or lets the whole timeout pass."""

    def __init__(self) -> None:
        self.now = 0.0
        self.down: list[tuple[float, bytes]] = []

    def read(self, timeout: float) -> bytes:
        ready = [d for d in self.down if d[0] <= self.now + timeout]
        if not ready:
            self.now += timeout
            return b""
        self.now = max(self.now, ready[0][0])
        self.down.remove(ready[0])
        return ready[0][1]
