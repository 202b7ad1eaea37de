"""A commit that takes as long as the firmware's storage needs: the host waits while the firmware answers
IN_PROGRESS, and gives up only once it stops answering (simulated time; then the real link server)."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import pytest

from host._shared import lib
from host.link import client as client_mod
from host.link import framing, ops, trajcsv
from host.link.client import Client
from host.link.errors import NoAnswerError
from link import trajgen
from link.conftest import Firmware
from link.relay import Relay
from link.simclock import SimClockLine

SHA = bytes(range(32))


class SimCommit(SimClockLine):
    """A firmware in simulated time that stores a commit for `work_s` seconds: the COMMIT and every
    retransmission of it meanwhile are answered IN_PROGRESS (the stage advancing), then COMMITTED is
    sent by itself (and answers every later retransmission). It dies at `dies_at` s if given: silent
    from then on. Replies take `latency` s; the clock advances only as the host waits."""

    def __init__(self, work_s: float, dies_at: float | None = None, lose_final: bool = False) -> None:
        self.work_s, self.dies_at, self.lose_final = work_s, dies_at, lose_final
        self.port, self.baud, self.latency = "sim", 921600, 0.002
        super().__init__()
        self.dec = framing.Decoder()
        self.commit_at: float | None = None
        self.commit_seq = 0
        self.commits_received = 0
        self.final = b""

    def _alive(self, t: float) -> bool:
        return self.dies_at is None or t < self.dies_at

    def _in_progress(self, seq: int) -> bytes:
        assert self.commit_at is not None
        elapsed = self.now - self.commit_at
        stage = min(lib.LINK_STAGE_TAKEOVER, 1 + int(7 * elapsed / self.work_s))
        return framing.request(
            lib.LINK_T_IN_PROGRESS,
            seq,
            working_seq=self.commit_seq,
            working_type=lib.LINK_T_UPLOAD_COMMIT,
            stage=stage,
            elapsed_ms=int(elapsed * 1000),
        )

    def _done_at(self) -> float:
        assert self.commit_at is not None
        return self.commit_at + self.work_s

    def write(self, data: bytes) -> None:
        if not self._alive(self.now):
            return
        for r in self.dec.feed(data):
            if r.type == lib.LINK_T_HELLO:
                reply = framing.request(lib.LINK_T_HELLO_REPLY, r.seq, version=framing.PROTO_VERSION,
                                        chunk_max=1024, window=8, max_traj_bytes=1, rate_hz=500)  # fmt: skip
            elif r.type == lib.LINK_T_UPLOAD_COMMIT:
                self.commits_received += 1
                if self.commit_at is None:
                    self.commit_at, self.commit_seq = self.now, r.seq
                    self.final = framing.request(lib.LINK_T_COMMITTED, r.seq, id=7, bytes=100, sha=SHA)
                    if not self.lose_final and self._alive(self._done_at()):
                        self.down.append((self._done_at() + self.latency, self.final))
                reply = self.final if self.now >= self._done_at() else self._in_progress(r.seq)
            else:
                raise AssertionError(f"unexpected request {r.name}")
            self.down.append((self.now + self.latency, reply))
            self.down.sort(key=lambda d: d[0])


def _client(line: SimCommit, monkeypatch: pytest.MonkeyPatch, retries: int) -> Client:
    monkeypatch.setattr(client_mod, "time", SimpleNamespace(monotonic=lambda: line.now))
    c = Client(line, retries=retries)
    c.connect()
    return c


@pytest.mark.parametrize("lose_final", [False, True])
def test_the_host_waits_as_long_as_the_firmware_works(
    monkeypatch: pytest.MonkeyPatch, lose_final: bool
) -> None:
    """Ten minutes of storage, far beyond any per-try timeout times the retries: COMMITTED arrives
    (by itself, or, if that frame was lost, as the answer to the next retransmission)."""
    line = SimCommit(work_s=600.0, lose_final=lose_final)
    c = _client(line, monkeypatch, retries=2)
    stages: list[int] = []
    c.on_in_progress = lambda f: stages.append(int(f["stage"]))
    r = c.request(lambda s: framing.upload_commit(s, SHA), "UPLOAD_COMMIT")
    assert r.type == lib.LINK_T_COMMITTED and r.fields["sha"] == SHA
    assert 600.0 <= line.now < 600.0 + 3 * c._timeout(100)  # done when the firmware was, not later
    assert stages and stages == sorted(stages) and stages[-1] == lib.LINK_STAGE_TAKEOVER
    assert c.in_progress_answers == len(stages) and line.commits_received == c.retransmissions + 1


def test_the_host_gives_up_once_the_firmware_stops_answering(monkeypatch: pytest.MonkeyPatch) -> None:
    """The firmware answers IN_PROGRESS for 30 s, then dies: the host gives up after retries + 1
    silent timeouts counted from its last answer, and says what the firmware was doing."""
    line = SimCommit(work_s=600.0, dies_at=30.0)
    c = _client(line, monkeypatch, retries=3)
    with pytest.raises(NoAnswerError, match="after 4 tries"):
        c.request(lambda s: framing.upload_commit(s, SHA), "UPLOAD_COMMIT")
    t = c._timeout(100)
    assert 30.0 + 3 * t <= line.now <= 30.0 + 5 * t + 0.01
    assert c.last_in_progress["working_seq"] == line.commit_seq


def test_retransmitted_commits_are_answered_in_progress_while_storing(
    firmware: Firmware, line: Relay, tmp_path: Path
) -> None:
    """The real link server, its control loop stalled (SIGUSR2): the commit waits for the loop to take
    the image over. The host resends COMMIT every 50 ms; each is answered IN_PROGRESS and not processed
    again; the test lets the loop run again only after three such answers, one of them from the wait
    for the loop, then COMMITTED follows."""
    image = trajcsv.encode_image(trajgen.table(2.0), 500)
    seen: list[tuple[str, float]] = []
    released: list[bool] = []

    def working(stage: str, seconds: float) -> None:
        seen.append((stage, seconds))
        if len(seen) >= 3 and stage == framing.stage_name(lib.LINK_STAGE_TAKEOVER) and not released:
            released.append(True)
            firmware.resume()  # the loop runs again: it takes the image over

    with ops.session(line.host_path, 115200, retries=200) as c:
        while ops.status(c)["state"] != lib.FW_STATE_IDLE:  # the loop's first snapshot
            pass
        firmware.stall()
        c.base_timeout = 0.05  # resend often: every resend during the commit must get IN_PROGRESS
        res = ops.upload(c, image, working=working)
        assert firmware.stored() == image and not res.pending
        assert len(seen) >= 3, "no retransmission reached the firmware during its commit"
        assert c.in_progress_answers == len(seen)
        assert seen[-1][0] == framing.stage_name(lib.LINK_STAGE_TAKEOVER)
        assert [t for _, t in seen] == sorted(t for _, t in seen) and seen[-1][1] > 0
        st = ops.status(c)  # the session goes on normally after the commit
        tid, _ = trajcsv.image_id(image)
        assert st["has_traj"] and st["traj_id"] == tid and st["state"] == lib.FW_STATE_IDLE


def test_a_command_is_answered_in_progress_until_the_loop_takes_it(
    firmware: Firmware, line: Relay, tmp_path: Path
) -> None:
    """START with the control loop stalled: the firmware answers each resend IN_PROGRESS (waiting for
    the loop) instead of giving up after a fixed time; the test lets the loop run after three such
    answers; START is then answered OK, and the run was started once."""
    image = trajcsv.encode_image(trajgen.table(0.5), 500)
    seen: list[dict[str, int]] = []

    def working(fields: dict[str, int]) -> None:
        seen.append(dict(fields))
        if len(seen) == 3:
            firmware.resume()  # the loop runs again and takes the command

    with ops.session(line.host_path, 115200, retries=200) as c:
        ops.upload(c, image)
        firmware.stall()
        c.base_timeout = 0.05
        c.on_in_progress = working
        ops.command(c, lib.LINK_T_START, "START")
        c.on_in_progress = None
        assert len(seen) >= 3
        assert {(f["working_type"], f["stage"]) for f in seen} == {(lib.LINK_T_START, lib.LINK_STAGE_COMMAND)}
        while not ops.log_info(c)[2]:  # the run's end (the harness flies it in a few cycles)
            pass
        assert ops.status(c)["run_id"] == 1  # started once, however often START was resent
