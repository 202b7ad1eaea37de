"""The transfer progress line: rate of this transfer and the time left."""

from __future__ import annotations

import io

from host.link.progress import Progress, eta_text


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_eta_from_the_rate_so_far() -> None:
    clock, out = Clock(), io.StringIO()
    p = Progress("log", out, clock=clock)
    clock.t += 2.0
    p(1000, 4000)  # 500 B/s: 3000 B left take 6 s
    assert out.getvalue() == "log:  25% 1000/4000 B 0.5 kB/s, ETA 6 s\n"
    clock.t += 6.0
    p(4000, 4000)
    assert out.getvalue().splitlines()[-1] == "log: 100% 4000/4000 B 0.5 kB/s"  # done: no ETA


def test_a_resumed_transfer_counts_from_where_it_resumed() -> None:
    clock, out = Clock(), io.StringIO()
    p = Progress("log", out, clock=clock)
    clock.t += 50.0  # the session set-up, not part of the transfer
    p.start(2000)
    clock.t += 1.0
    p(2100, 4000)  # 100 B in 1 s; the 2000 B already on disk are not a rate
    assert out.getvalue() == "log:  52% 2100/4000 B 0.1 kB/s, ETA 19 s\n"


def test_eta_text() -> None:
    assert eta_text(0.2) == "ETA 1 s"
    assert eta_text(59.0) == "ETA 59 s"
    assert eta_text(185.0) == "ETA 3 min 05 s"
