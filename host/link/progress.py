"""Progress of transfers: one rewritten line on a terminal, a few plain lines otherwise; rate and ETA."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import TextIO


def eta_text(seconds: float) -> str:
    """Remaining time as "ETA 7 s", "ETA 3 min 05 s" (whole seconds, rounded up)."""
    s = max(0, int(-(-seconds // 1)))
    return f"ETA {s} s" if s < 60 else f"ETA {s // 60} min {s % 60:02d} s"


class Progress:
    def __init__(
        self,
        label: str,
        stream: TextIO | None = None,
        quiet: bool = False,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.label = label
        self.clock = clock
        self.stream = stream or sys.stderr
        self.quiet = quiet
        self.tty = self.stream.isatty()
        self.t0 = clock()
        self.first = 0  # bytes already there when the transfer started (a resumed download)
        self.last_pct = -1
        self.last_draw = 0.0
        self.last_stage = ""

    def __call__(self, done: int, total: int) -> None:
        if self.quiet or total <= 0:
            return
        pct = int(100 * done / total)
        now = self.clock()
        # the rate of this transfer only: bytes a resumed download started with do not count
        rate = (done - self.first) / max(now - self.t0, 1e-9)
        text = f"{self.label}: {pct:3d}% {done}/{total} B {rate / 1000:.1f} kB/s"
        if done < total and rate > 0:
            text += f", {eta_text((total - done) / rate)}"
        if self.tty:
            if now - self.last_draw > 0.1 or done == total:
                self.stream.write("\r" + text + "\x1b[K")
                self.stream.flush()
                self.last_draw = now
        elif pct // 25 != self.last_pct // 25 or done == total:
            self.stream.write(text + "\n")
        self.last_pct = pct

    def working(self, stage: str, elapsed_s: float) -> None:
        """The firmware reports it is still working on a request (IN_PROGRESS): what, and for how long."""
        if self.quiet:
            return
        text = f"{self.label}: firmware {stage} ({elapsed_s:.1f} s)"
        if self.tty:
            self.stream.write("\r" + text + "\x1b[K")
            self.stream.flush()
        elif stage != self.last_stage:
            self.stream.write(text + "\n")
        self.last_stage = stage

    def start(self, done: int) -> None:
        """The transfer begins at done bytes (a resumed download): rate and ETA count from there."""
        self.first = done
        self.t0 = self.clock()

    def finish(self) -> None:
        if not self.quiet and self.tty:
            self.stream.write("\n")
            self.stream.flush()
