"""Simulated external vision system: 76-byte UDP pose datagrams (docs/can.md section 9), noise, latency."""

from __future__ import annotations

import math
import random
import socket
import struct
import zlib
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

Pose = tuple[float, float, float]

MAGIC = b"OVFV"
VERSION = 1
FLAGS_BOTH = 3
LENGTH = 76
_BODY = struct.Struct("<4sHHIIQ6d")  # 72 bytes, then the CRC
CLOCK_EPOCH_US = 7_000_000_000  # the vision system's monotonic clock is not the firmware's


def encode(
    seq: int,
    timestamp_us: int,
    gripper: tuple[float, float, float],
    chaser: tuple[float, float, float],
    flags: int = FLAGS_BOTH,
) -> bytes:
    body = _BODY.pack(MAGIC, VERSION, flags, seq & 0xFFFFFFFF, 0, timestamp_us, *gripper, *chaser)
    return body + struct.pack("<I", zlib.crc32(body) & 0xFFFFFFFF)


def decode(buf: bytes) -> tuple[int, int, tuple[float, ...], tuple[float, ...]]:
    """(seq, timestamp_us, gripper, chaser) of a valid datagram; ValueError otherwise."""
    if len(buf) != LENGTH:
        raise ValueError(f"length {len(buf)}")
    if zlib.crc32(buf[:72]) & 0xFFFFFFFF != struct.unpack_from("<I", buf, 72)[0]:
        raise ValueError("crc")
    magic, ver, flags, seq, res, ts, *vals = _BODY.unpack_from(buf)
    if magic != MAGIC or ver != VERSION or flags != FLAGS_BOTH or res != 0:
        raise ValueError("header")
    return seq, ts, tuple(vals[:3]), tuple(vals[3:])


@dataclass
class Frame:
    due: float  # nominal time at which the datagram leaves the vision system
    exposure: float
    data: bytes


class VisionSystem:
    """Exposes a frame every 1/rate s of nominal time and delivers it `latency` s later, with noise.

    The rig calls expose() at every SYNC with the plant's true poses; frames whose exposure time
    passed are taken (the plant state is known only at SYNC instants, so the exposure is the first
    SYNC at or after the nominal frame time) and queued; poll() sends those that are due.
    freeze() makes the camera repeat its last datagram (same sequence number and timestamp).
    view, if given, is what the camera makes of a true pose before its noise (its bias,
    hil.plant.Camera): applied alike to the gripper and the chaser.
    """

    def __init__(
        self,
        rate_hz: float,
        latency_s: float,
        noise_m: float,
        noise_rad: float,
        seed: int,
        port: int,
        host: str = "127.0.0.1",
        view: Callable[[Pose], Pose] | None = None,
    ) -> None:
        self.view = view
        self.period = 1.0 / rate_hz
        self.latency = latency_s
        self.noise_m = noise_m
        self.noise_rad = noise_rad
        self.rng = random.Random(seed)
        self.next_exposure = 0.0
        self.seq = 0
        self.queue: deque[Frame] = deque()
        self.addr = (host, port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.frozen: bytes | None = None
        self.freeze_at: float | None = None
        self.sent = 0
        self.last: bytes | None = None

    def close(self) -> None:
        self.sock.close()

    def expose(
        self, t: float, gripper: tuple[float, float, float], chaser: tuple[float, float, float]
    ) -> None:
        if t + 1e-9 < self.next_exposure:
            return
        while self.next_exposure <= t + 1e-9:
            self.next_exposure += self.period
        g = gripper if self.view is None else self.view(gripper)
        c = chaser if self.view is None else self.view(chaser)
        if self.noise_m > 0 or self.noise_rad > 0:
            gs = self.rng.gauss
            g = (g[0] + gs(0.0, self.noise_m), g[1] + gs(0.0, self.noise_m), g[2] + gs(0.0, self.noise_rad))
            c = (c[0] + gs(0.0, self.noise_m), c[1] + gs(0.0, self.noise_m), c[2] + gs(0.0, self.noise_rad))
        self.seq += 1
        ts = CLOCK_EPOCH_US + round(t * 1e6)
        self.queue.append(Frame(t + self.latency, t, encode(self.seq, ts, g, c)))

    def poll(self, t: float) -> int:
        """Send every datagram due at nominal time t; the number sent."""
        n = 0
        while self.queue and self.queue[0].due <= t + 1e-9:
            fr = self.queue.popleft()
            data = fr.data
            if self.freeze_at is not None and fr.exposure >= self.freeze_at:
                if self.frozen is None:
                    self.frozen = self.last if self.last is not None else data
                data = self.frozen
            self._send(data)
            self.last = data
            n += 1
        return n

    def _send(self, data: bytes) -> None:
        try:
            self.sock.sendto(data, self.addr)
            self.sent += 1
        except OSError:
            pass  # nobody listening yet (ECONNREFUSED on loopback): a camera does not care


def pose_error(a: tuple[float, ...], b: tuple[float, ...]) -> float:
    return math.hypot(a[0] - b[0], a[1] - b[1])
