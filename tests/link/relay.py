"""A serial line between two ptys: paced at a baud rate, adapter turnaround, byte-stream faults."""

from __future__ import annotations

import heapq
import os
import random
import select
import threading
import time
import tty
from dataclasses import dataclass, field

SLICE = 64  # bytes per USB packet of a serial adapter


@dataclass
class Faults:
    """Probabilities per frame (delimited by 0x00) or per byte, for one direction of the line."""

    bitflip: float = 0.0  # per byte: flip one bit
    drop: float = 0.0  # per byte: lose it
    dup: float = 0.0  # per byte: deliver it twice
    truncate: float = 0.0  # per frame: cut it short (the rest is lost)
    garbage: float = 0.0  # per frame: random bytes before it
    reorder: float = 0.0  # per frame: swap it with the next one
    stall_after: float | None = None  # seconds after start: stop delivering for stall_for seconds
    stall_for: float = 0.0
    counts: dict[str, int] = field(default_factory=dict)

    def any(self) -> bool:
        return bool(
            self.bitflip
            or self.drop
            or self.dup
            or self.truncate
            or self.garbage
            or self.reorder
            or self.stall_after is not None
        )

    def hit(self, name: str) -> None:
        self.counts[name] = self.counts.get(name, 0) + 1


class _Direction(threading.Thread):
    def __init__(self, src: int, dst: int, relay: Relay, faults: Faults, rng: random.Random) -> None:
        super().__init__(daemon=True)
        self.src, self.dst, self.relay, self.faults, self.rng = src, dst, relay, faults, rng
        self.queue: list[tuple[float, int, bytes]] = []
        self.n = 0
        self.line_free = 0.0
        self.pending = b""
        self.held: bytes | None = None
        self.bytes_in = 0
        self.lost = 0

    def _mangle(self, unit: bytes) -> bytes:
        f, rng = self.faults, self.rng
        if f.garbage and rng.random() < f.garbage:
            f.hit("garbage")
            unit = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 40))) + unit
        if f.truncate and len(unit) > 2 and rng.random() < f.truncate:
            f.hit("truncate")
            unit = unit[: rng.randrange(1, len(unit) - 1)]
        if f.bitflip or f.drop or f.dup:
            out = bytearray()
            for b in unit:
                r = rng.random()
                if r < f.drop:
                    f.hit("drop")
                    continue
                if r < f.drop + f.bitflip:
                    f.hit("bitflip")
                    b ^= 1 << rng.randrange(8)
                out.append(b)
                if rng.random() < f.dup:
                    f.hit("dup")
                    out.append(b)
            unit = bytes(out)
        return unit

    def _schedule(self, data: bytes, now: float) -> None:
        baud, turn = self.relay.baud, self.relay.turnaround
        for i in range(0, len(data), SLICE):
            part = data[i : i + SLICE]
            if baud:
                start = max(now, self.line_free)
                self.line_free = start + len(part) * 10.0 / baud
                at = self.line_free + turn
            else:
                at = now + turn
            self.n += 1
            heapq.heappush(self.queue, (at, self.n, part))

    def _units(self, data: bytes) -> list[bytes]:
        """Splits the stream at frame delimiters so frame-level faults hit whole frames."""
        self.pending += data
        units = []
        while True:
            k = self.pending.find(0, 1)
            if k < 0:
                break
            units.append(self.pending[: k + 1])
            self.pending = self.pending[k + 1 :]
        if len(self.pending) > 4096:
            units.append(self.pending)
            self.pending = b""
        return units

    def run(self) -> None:
        f = self.faults
        while not self.relay.stopping:
            now = time.monotonic()
            timeout = 0.02
            if self.queue:
                timeout = max(0.0, min(timeout, self.queue[0][0] - now))
            r, _, _ = select.select([self.src], [], [], timeout)
            now = time.monotonic()
            if r:
                try:
                    data = os.read(self.src, 4096)
                except OSError:
                    data = b""
                self.bytes_in += len(data)
                if data:
                    if not f.any():
                        self._schedule(data, now)
                    else:
                        for unit in self._units(data):
                            unit = self._mangle(unit)
                            if f.reorder and self.held is None and self.rng.random() < f.reorder:
                                f.hit("reorder")
                                self.held = unit
                                continue
                            self._schedule(unit, now)
                            if self.held is not None:
                                self._schedule(self.held, now)
                                self.held = None
            stalled = (
                f.stall_after is not None
                and self.relay.t0 + f.stall_after <= now < self.relay.t0 + f.stall_after + f.stall_for
            )
            while self.queue and self.queue[0][0] <= now and not stalled:
                _, _, part = heapq.heappop(self.queue)
                self._write(part)
            if stalled:
                f.hit("stall") if "stall" not in f.counts else None

    def _write(self, data: bytes) -> None:
        """Delivers to the receiving pty; if its peer has not read for 0.2 s (dead), the bytes are lost,
        as on a real line, where a powered-off receiver exerts no back-pressure."""
        give_up = time.monotonic() + 0.2
        while data and not self.relay.stopping:
            try:
                k = os.write(self.dst, data)
                data = data[k:]
            except BlockingIOError:
                if time.monotonic() > give_up:
                    self.lost += len(data)
                    return
                select.select([], [self.dst], [], 0.01)
            except OSError:
                return


class Relay:
    """Two pty pairs joined by a paced, optionally faulty line. host_path and fw_path are the tty names."""

    def __init__(
        self,
        baud: int | None = None,
        turnaround: float = 0.0,
        to_fw: Faults | None = None,
        to_host: Faults | None = None,
        seed: int = 0,
    ) -> None:
        self.baud = baud
        self.turnaround = turnaround
        self.stopping = False
        self.t0 = time.monotonic()
        self.to_fw = to_fw or Faults()
        self.to_host = to_host or Faults()
        self._fds: list[int] = []
        hm, hs = os.openpty()
        fm, fs = os.openpty()
        for s in (hs, fs):
            tty.setraw(s)
        for m in (hm, fm):
            os.set_blocking(m, False)
        self._fds = [hm, hs, fm, fs]
        self.host_path = os.ttyname(hs)
        self.fw_path = os.ttyname(fs)
        rng = random.Random(seed)
        self._up = _Direction(hm, fm, self, self.to_fw, random.Random(rng.random()))
        self._down = _Direction(fm, hm, self, self.to_host, random.Random(rng.random()))

    def start(self) -> Relay:
        self.t0 = time.monotonic()
        self._up.start()
        self._down.start()
        return self

    def stop(self) -> None:
        self.stopping = True
        for t in (self._up, self._down):
            if t.is_alive():
                t.join(timeout=2)
        for fd in self._fds:
            try:
                os.close(fd)
            except OSError:
                pass

    @property
    def bytes_to_fw(self) -> int:
        return self._up.bytes_in

    def __enter__(self) -> Relay:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
