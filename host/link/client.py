"""Link client: protocol version first, then sequenced requests, a sliding window and bounded retries."""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from typing import Any, Protocol

from host._shared import lib
from host.link import framing
from host.link.errors import NoAnswerError, ProtocolError, RejectedError, VersionMismatchError
from host.link.framing import Reply


class Transport(Protocol):
    port: str
    baud: int

    def write(self, data: bytes) -> None: ...
    def read(self, timeout: float) -> bytes: ...


Progress = Callable[[int, int], None]


class Client:
    """One session with the firmware over a transport (see docs/link.md for the rules it follows)."""

    def __init__(self, transport: Transport, retries: int = 8, base_timeout: float = 0.3) -> None:
        self.t = transport
        self.retries = retries
        self.base_timeout = base_timeout
        self.seq = int.from_bytes(os.urandom(2), "little")
        self.dec = framing.Decoder()
        self.info: dict[str, Any] = {}
        self.window = 4
        self.retransmissions = 0
        self.in_progress_answers = (
            0  # IN_PROGRESS replies received: the firmware was still working on a request
        )
        self.last_in_progress: dict[str, Any] = {}
        self.on_in_progress: Callable[[dict[str, Any]], None] | None = (
            None  # called with each IN_PROGRESS's fields
        )

    # -- timing ---------------------------------------------------------------
    def line_time(self, nbytes: int) -> float:
        """Seconds the line needs for nbytes at 10 bits a byte."""
        return nbytes * 10.0 / self.t.baud

    def _timeout(self, outstanding_bytes: int, extra: float = 0.0) -> float:
        return self.base_timeout + 2.0 * self.line_time(outstanding_bytes + 64 * self.window) + extra

    def _next_seq(self) -> int:
        s = self.seq
        self.seq = (self.seq + 1) & 0xFFFF
        return s

    # -- session ----------------------------------------------------------------
    def connect(self) -> dict[str, Any]:
        """HELLO with a fresh nonce; checks the protocol version before anything else is sent."""
        nonce = int.from_bytes(os.urandom(4), "little")
        seq = self._next_seq()
        frame = framing.hello(seq, nonce)
        try:
            r = self._exchange(seq, frame, self._timeout(len(frame)), "HELLO")
        except NoAnswerError:
            raise NoAnswerError(
                f"no answer from the firmware on {self.t.port} at {self.t.baud} baud after "
                f"{self.retries + 1} tries: is ovf-fw running with the link enabled (serial_device), "
                "the cable connected, and the baud rate the same on both sides?"
            ) from None
        if r.type == lib.LINK_T_ERROR and r.fields["code"] == lib.LINK_E_VERSION:
            raise VersionMismatchError(
                f"protocol version mismatch: {r.fields['text']}; this host speaks version "
                f"{framing.PROTO_VERSION}: update the host tools or the firmware so both match"
            )
        if r.type != lib.LINK_T_HELLO_REPLY:
            raise ProtocolError(f"unexpected answer {r.name} to HELLO: is this the OVF firmware?")
        if r.fields["version"] != framing.PROTO_VERSION:
            raise VersionMismatchError(
                f"protocol version mismatch: firmware {r.fields['version']}, host {framing.PROTO_VERSION}"
            )
        self.info = r.fields
        self.window = max(1, min(int(r.fields["window"]), framing.WINDOW_MAX))
        return r.fields

    # -- single request -------------------------------------------------------------
    def _exchange(self, seq: int, frame: bytes, timeout: float, what: str) -> Reply:
        """The reply to one request, resent after each silent timeout; gives up after retries+1 timeouts
        in a row without any answer. IN_PROGRESS (the firmware still working on it) is an answer: it restarts
        the count, so the host waits as long as the firmware says it is working, however long that is."""
        silent = sent = 0
        self.last_in_progress = {}
        while silent <= self.retries:
            self.retransmissions += 1 if sent else 0
            sent += 1
            self.t.write(frame)
            deadline = time.monotonic() + timeout
            answered = False
            while True:
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                for r in self.dec.feed(self.t.read(left)):
                    if r.seq == seq and r.type == lib.LINK_T_IN_PROGRESS:
                        answered = True
                        self.in_progress_answers += 1
                        self.last_in_progress = r.fields
                        if self.on_in_progress:
                            self.on_in_progress(r.fields)
                        deadline = time.monotonic() + timeout  # ask again only after a silent timeout
                    elif r.seq == seq and r.type != lib.LINK_T_RESYNC:
                        return r
                    elif r.type == lib.LINK_T_RESYNC and r.fields["expected"] == seq:
                        deadline = 0.0  # firmware missed it: resend now
            silent = 0 if answered else silent + 1
        raise NoAnswerError(
            f"no answer to {what} from the firmware on {self.t.port} after {self.retries + 1} tries"
        )

    def request(self, build: Callable[[int], bytes], what: str, extra_timeout: float = 0.0) -> Reply:
        """One request, stop-and-wait; an ERROR reply raises RejectedError."""
        seq = self._next_seq()
        frame = build(seq)
        r = self._exchange(seq, frame, self._timeout(len(frame), extra_timeout), what)
        return self._check(r, what)

    def _check(self, r: Reply, what: str) -> Reply:
        if r.type == lib.LINK_T_ERROR:
            code = int(r.fields["code"])
            if code == lib.LINK_E_NO_SESSION:
                raise ProtocolError(
                    f"the firmware restarted during {what} (no session): run the command again"
                )
            raise RejectedError(
                f"firmware refused {what}: {r.fields['text']} [{framing.error_name(code)}]",
                code,
                r.fields["text"],
            )
        return r

    # -- pipelined requests -----------------------------------------------------------
    def pipeline(
        self,
        builds: Sequence[Callable[[int], bytes]],
        what: str,
        progress: Progress | None = None,
        sizes: Sequence[int] | None = None,
        reply_bytes: Sequence[int] | None = None,
    ) -> list[Reply]:
        """Sends the requests with up to `window` outstanding (go-back-N on loss); replies in order.

        The timeout covers the line time of what is outstanding both ways: the requests and, given
        reply_bytes (the data each reply carries, e.g. LOG_READ's), their replies. A timeout shorter
        than the replies queued on the line would resend requests whose answers are on their way,
        and the repeated answers would keep the line busy past every later timeout."""
        n = len(builds)
        s0 = self.seq
        self.seq = (self.seq + n) & 0xFFFF
        frames = [b((s0 + i) & 0xFFFF) for i, b in enumerate(builds)]
        # line bytes per request: its frame, plus its reply's data in a frame (worst-case framing)
        reply_frame = framing.MAX_ENCODED - framing.CHUNK_MAX
        wire = [len(f) + (reply_bytes[i] + reply_frame if reply_bytes else 0) for i, f in enumerate(frames)]
        replies: list[Reply | None] = [None] * n
        base = nxt = 0
        tries = 0
        last_goback = -1
        done_units = 0
        total_units = sum(sizes) if sizes else n
        deadline = 0.0
        while base < n:
            while nxt < n and nxt - base < self.window:
                self.t.write(frames[nxt])
                nxt += 1
                if nxt - base == 1 or deadline == 0.0:
                    deadline = time.monotonic() + self._timeout(sum(wire[base:nxt]))
            left = deadline - time.monotonic()
            progressed = False
            goback: int | None = None
            if left > 0:
                for r in self.dec.feed(self.t.read(min(left, 0.05))):
                    idx = (r.seq - s0) & 0xFFFF
                    if r.type == lib.LINK_T_IN_PROGRESS:
                        # still working on an earlier request: not processed, resent after the timeout;
                        # an answer all the same, so it does not count towards giving up
                        tries = 0
                        deadline = time.monotonic() + self._timeout(sum(wire[base:nxt]))
                        continue
                    if r.type == lib.LINK_T_RESYNC:
                        e = (r.fields["expected"] - s0) & 0xFFFF
                        if base <= e < nxt:
                            for k in range(base, e):
                                if replies[k] is None:
                                    replies[k] = Reply(lib.LINK_T_OK, (s0 + k) & 0xFFFF)
                            if e > base:
                                progressed = True
                                done_units += sum(sizes[base:e]) if sizes else e - base
                                base = e
                            if e != last_goback:
                                goback = e
                        continue
                    if not base <= idx < nxt:
                        continue  # a stale duplicate
                    self._check(r, what)
                    replies[idx] = r
                    for k in range(base, idx):
                        if replies[k] is None:  # acknowledged cumulatively (its own reply was lost)
                            replies[k] = Reply(lib.LINK_T_OK, (s0 + k) & 0xFFFF)
                    done_units += sum(sizes[base : idx + 1]) if sizes else idx + 1 - base
                    base = idx + 1
                    progressed = True
            if progressed:
                tries = 0
                deadline = time.monotonic() + self._timeout(sum(wire[base:nxt]))
                if progress:
                    progress(done_units, total_units)
            if goback is not None:
                last_goback = goback
                self.retransmissions += nxt - goback
                nxt = goback
                deadline = 0.0
                continue
            if not progressed and time.monotonic() >= deadline and base < n:
                tries += 1
                if tries > self.retries:
                    raise NoAnswerError(
                        f"{what}: no acknowledgement from the firmware on {self.t.port} after "
                        f"{self.retries + 1} tries (line too noisy, or the firmware stopped answering)"
                    )
                self.retransmissions += nxt - base
                nxt = base  # go back: resend everything outstanding
                last_goback = -1
                deadline = 0.0
        return [r for r in replies if r is not None]
