"""Progress display for transfers: one rewritten line on a terminal, a few plain lines otherwise."""

from __future__ import annotations

import sys
import time
from typing import TextIO


class Progress:
    def __init__(self, label: str, stream: TextIO | None = None, quiet: bool = False) -> None:
        self.label = label
        self.stream = stream or sys.stderr
        self.quiet = quiet
        self.tty = self.stream.isatty()
        self.t0 = time.monotonic()
        self.last_pct = -1
        self.last_draw = 0.0

    def __call__(self, done: int, total: int) -> None:
        if self.quiet or total <= 0:
            return
        pct = int(100 * done / total)
        now = time.monotonic()
        rate = done / max(now - self.t0, 1e-9)
        text = f"{self.label}: {pct:3d}% {done}/{total} B {rate / 1000:.1f} kB/s"
        if self.tty:
            if now - self.last_draw > 0.1 or done == total:
                self.stream.write("\r" + text)
                self.stream.flush()
                self.last_draw = now
        elif pct // 25 != self.last_pct // 25 or done == total:
            self.stream.write(text + "\n")
        self.last_pct = pct

    def finish(self) -> None:
        if not self.quiet and self.tty:
            self.stream.write("\n")
            self.stream.flush()
