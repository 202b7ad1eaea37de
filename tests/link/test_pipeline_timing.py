"""The pipelined log download against a simulated line in simulated time: its timeouts cover the
replies' bytes on the line, so a download at line rate needs no retransmission (a timeout shorter
than the replies queued behind it resends requests and floods the line with repeated replies)."""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import pytest

from host._shared import lib
from host.link import client as client_mod
from host.link import framing, ops
from host.link.client import Client
from link.simclock import SimClockLine


class SimLine(SimClockLine):
    """A full-duplex line at `baud` (10 bits a byte) to a firmware that answers every request the
    moment it arrives, in sequence order like link_session (a repeat gets the cached last reply, a
    gap a RESYNC), and serves LOG_READ from `log`; the clock advances only as the host waits."""

    def __init__(self, baud: int, log: bytes, stall_at: int = -1, stall_s: float = 0.0) -> None:
        self.baud, self.log, self.port = baud, log, "sim"
        self.stall_at, self.stall_s, self.replies = stall_at, stall_s, 0  # one pause of the firmware
        super().__init__()
        self.up_free = self.down_free = 0.0
        self.dec = framing.Decoder()
        self.expected: int | None = None
        self.cached = b""
        self.frames_sent = 0

    def _t(self, n: int) -> float:
        return n * 10.0 / self.baud

    def _answer(self, r: framing.Reply) -> bytes:
        if r.type == lib.LINK_T_HELLO:
            self.expected = (r.seq + 1) & 0xFFFF
            return framing.request(lib.LINK_T_HELLO_REPLY, r.seq, version=framing.PROTO_VERSION,
                                   chunk_max=1024, window=8, max_traj_bytes=1, rate_hz=500)  # fmt: skip
        assert self.expected is not None
        behind = (self.expected - r.seq) & 0xFFFF
        if 0 < behind < 0x8000:
            return self.cached  # already processed: the cached reply (of the last one)
        if behind != 0:
            return framing.request(lib.LINK_T_RESYNC, (self.expected - 1) & 0xFFFF, expected=self.expected)
        self.expected = (self.expected + 1) & 0xFFFF
        if r.type == lib.LINK_T_LOG_INFO:
            out = framing.request(lib.LINK_T_LOG_INFO_REPLY, r.seq, size=len(self.log), id=1, complete=1)
        else:
            off, n = r.fields["offset"], r.fields["len"]
            data = self.log[off : off + n]
            out = framing.request(lib.LINK_T_DATA, r.seq, offset=off, len=len(data), data=data)
        self.cached = out
        return out

    def write(self, data: bytes) -> None:
        start = max(self.now, self.up_free)
        self.up_free = start + self._t(len(data))
        self.frames_sent += 1
        for r in self.dec.feed(data):  # (the host's requests decode with the same generic decoder)
            reply = self._answer(r)
            self.replies += 1
            if self.replies == self.stall_at:  # the board busy (or the host descheduled) for a moment
                self.down_free = max(self.up_free, self.down_free) + self.stall_s
            begin = max(self.up_free, self.down_free)
            self.down_free = begin + self._t(len(reply))
            self.down.append((self.down_free, reply))


LOG = bytes(range(256)) * 1200  # 300 kB: more than one batch of LOG_READs


def download(line: SimLine, monkeypatch: pytest.MonkeyPatch, tmp_path: Any) -> Client:
    """LOG downloaded over line in its simulated time, checked byte for byte; the client."""
    monkeypatch.setattr(client_mod, "time", SimpleNamespace(monotonic=lambda: line.now))
    c = Client(line, retries=8)
    c.connect()
    out = tmp_path / "run.csv"
    ops.download_log(c, out)
    assert out.read_bytes() == LOG
    return c


@pytest.mark.parametrize("baud", [115200, 921600])
def test_log_download_at_line_rate_needs_no_retransmission(
    baud: int, monkeypatch: pytest.MonkeyPatch, tmp_path: Any
) -> None:
    line = SimLine(baud, LOG)
    assert download(line, monkeypatch, tmp_path).retransmissions == 0
    # and at line rate: the simulated time is the bytes on the wire, within the framing overhead
    assert line.now <= 1.05 * len(LOG) * 10.0 / baud + 0.5


@pytest.mark.parametrize("baud", [115200, 921600])
def test_log_download_recovers_from_one_pause_without_flooding_the_line(
    baud: int, monkeypatch: pytest.MonkeyPatch, tmp_path: Any
) -> None:
    """A pause of the firmware longer than the timeout: the host resends what is outstanding once;
    the repeated replies must not keep the line so busy that every later timeout fires too."""
    line = SimLine(baud, LOG, stall_at=100, stall_s=1.0)
    c = download(line, monkeypatch, tmp_path)
    assert c.retransmissions <= 2 * c.window  # one go-back (or two), not a collapse
