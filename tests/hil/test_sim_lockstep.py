"""HIL plant in lockstep without a bus: a scripted firmware over a socket pair, frames late or reordered."""

from __future__ import annotations

import socket
import struct
import threading
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hil import fwconf
from hil.canbus import RawPort
from hil.paths import SCENARIO
from hil.report import load_truth
from hil.sim import (
    LOCKSTEP_COB_ID,
    RELEASE,
    RELEASE_TAKES_COMMAND,
    TICK_END,
    TICK_END_COB_ID,
    OutOfStepError,
    Sim,
    Spec,
    tick_digest,
)
from host.plan import scenario

Q0 = list(scenario.load(SCENARIO).q0)  # the paper's initial configuration
FRAME = struct.Struct("=IB3x8s")  # struct can_frame
SYNC, HB = 0x080, 0x77F


def tick_frames(k: int) -> list[tuple[int, bytes]]:
    """What the firmware sends in tick k (1..): its boot-up's SDO and NMT start first, then the enable
    sequence and torque on joint 1; RPDOs, SYNC with its counter, every 10th tick its heartbeat."""
    out: list[tuple[int, bytes]] = []
    if k == 1:
        out += [(0x600 + n, bytes([0x2F, 0x60, 0x60, 0, 10, 0, 0, 0])) for n in (1, 2, 3)]
        out.append((0x000, bytes([1, 0])))
    cw = 0x0006 if k == 1 else 0x0007 if k == 2 else 0x000F
    for n in (1, 2, 3):
        out.append((0x200 + n, struct.pack("<Hh", cw, 300 if (n == 1 and k >= 4) else 0)))
    out.append((SYNC, bytes([(k - 1) % 240 + 1])))
    if k % 10 == 1:
        out.append((HB, bytes([5])))
    return out


class Firmware:
    """The firmware's side of the socket pair: sends a tick's frames and its tick end, reads the releases."""

    def __init__(self, sock: socket.socket, plant: threading.Thread) -> None:
        self.sock, self.plant = sock, plant
        sock.settimeout(0.2)
        self.releases: list[tuple[int, int, int, int]] = []
        self.received: list[int] = []  # ids the plant sent (not the releases)

    def send(self, cob: int, data: bytes) -> None:
        self.sock.send(FRAME.pack(cob, len(data), data))

    def tick_end(self, k: int, frames: list[tuple[int, bytes]]) -> None:
        self.send(TICK_END_COB_ID, TICK_END.pack(k, len(frames), tick_digest([c for c, _ in frames])))

    def wait_release(self) -> tuple[int, int, int, int] | None:
        """The plant's next release; None once the plant has stopped."""
        while True:
            try:
                cob, dlc, data = FRAME.unpack(self.sock.recv(16))
            except TimeoutError:
                if not self.plant.is_alive():
                    return None
                continue
            if cob == LOCKSTEP_COB_ID:
                assert dlc == RELEASE.size
                rel = RELEASE.unpack(data[:dlc])
                self.releases.append(rel)
                return rel
            self.received.append(cob)


def lockstep_spec(tmp: Path, holds: list[float] | None = None) -> Spec:
    cfg = {"rate_hz": "100", "time_dilation": "1", "vision_udp_port": "59998", "sync_counter_overflow": "240"}
    (tmp / "fw.conf").write_text(fwconf.render(cfg, "test"))
    dist = {"frame_loss": 1e-2, "vision_noise_m": 0.0, "vision_noise_rad": 0.0}
    return Spec(
        fw_config=str(tmp / "fw.conf"), out_dir=str(tmp), q0=Q0, dist=dist, lockstep=True, holds=holds or []
    )


def pair_port(sock: socket.socket) -> RawPort:
    """A RawPort on one end of a datagram socket pair (one struct can_frame per datagram, as SocketCAN)."""
    port = RawPort.__new__(RawPort)
    port.sock, port._timeout, port.tx_errors = sock, None, 0
    return port


def fly(tmp: Path, ticks: int, deliver: Any) -> tuple[Firmware, dict[str, Any], Any]:
    """The plant in lockstep against `ticks` scripted ticks; deliver(fw, k, frames) puts tick k on the
    wire. Returns the firmware side, the plant's result (or its exception) and the truth log."""
    plant_end, fw_end = socket.socketpair(socket.AF_UNIX, socket.SOCK_DGRAM)
    sim = Sim(lockstep_spec(tmp), pair_port(plant_end))
    out: dict[str, Any] = {}

    def run() -> None:
        try:
            out["summary"] = sim.run()
        except OutOfStepError as e:
            out["error"] = e

    th = threading.Thread(target=run, daemon=True)
    th.start()
    fw = Firmware(fw_end, th)
    try:
        for k in range(1, ticks + 1):
            deliver(fw, k, tick_frames(k))
            rel = fw.wait_release()
            if rel is None:
                break  # the plant stopped (out of step)
            assert rel[0] == k  # release k: the plant completed tick k
    finally:
        sim.stopping = True
        th.join(30.0)
        fw_end.close()
    assert not th.is_alive()
    if "error" in out:
        return fw, out, None
    return fw, out, load_truth(tmp)


def in_order(fw: Firmware, k: int, frames: list[tuple[int, bytes]]) -> None:
    for c, d in frames:
        fw.send(c, d)
    fw.tick_end(k, frames)


def tick_end_first(fw: Firmware, k: int, frames: list[tuple[int, bytes]]) -> None:
    """Every third tick the tick end overtakes its frames; the others send half before and half after."""
    if k % 3 == 0:
        fw.tick_end(k, frames)
        for c, d in frames:
            fw.send(c, d)
        return
    half = len(frames) // 2
    for c, d in frames[:half]:
        fw.send(c, d)
    fw.tick_end(k, frames)
    for c, d in frames[half:]:
        fw.send(c, d)


def test_a_tick_is_taken_with_all_its_frames_whatever_their_order_with_the_tick_end(tmp_path: Path) -> None:
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    fa, oa, (ix, ta) = fly(tmp_path / "a", 60, in_order)
    fb, ob, _ = fly(tmp_path / "b", 60, tick_end_first)
    assert oa["summary"]["lockstep_ticks"] == 60 == ob["summary"]["syncs"]
    # the same flight: every RPDO reached the drives with its own tick's SYNC
    assert (tmp_path / "a" / "truth.bin").read_bytes() == (tmp_path / "b" / "truth.bin").read_bytes()
    assert ta[-1, ix["tau_cmd0"]] == pytest.approx(3.0) and ta[-1, ix["qd3"]] > 0.05
    assert np.array_equal(np.diff(ta[:, ix["tdev"]]).round(12), np.full(59, 0.01))
    # each release counts the frames the plant sent since the previous one (TPDOs, boot-ups, heartbeats)
    assert fa.releases == fb.releases and sum(r[1] for r in fa.releases) == len(fa.received)
    assert all(r[3] == 0 for r in fa.releases)  # no link command announced


def test_an_rpdo_behind_its_sync_stops_the_plant_instead_of_changing_the_flight(tmp_path: Path) -> None:
    def late_rpdo(fw: Firmware, k: int, frames: list[tuple[int, bytes]]) -> None:
        if k == 20:  # joint 1's RPDO reaches the bus after the SYNC (and after the tick end)
            first, rest = frames[0], frames[1:]
            for c, d in rest:
                fw.send(c, d)
            fw.tick_end(k, frames)
            fw.send(*first)
        else:
            in_order(fw, k, frames)

    fw, out, truth = fly(tmp_path, 40, late_rpdo)
    assert truth is None and isinstance(out["error"], OutOfStepError)
    assert "tick 20" in str(out["error"]) and "send order" in str(out["error"])
    assert len(fw.releases) == 19  # tick 20 was never taken: no SYNC processed without its RPDO


def test_a_hold_answered_with_a_command_releases_the_tick_for_it(tmp_path: Path, monkeypatch: Any) -> None:
    answers = iter(["command\n", "go\n"])
    monkeypatch.setattr("sys.stdin", type("In", (), {"readline": lambda self: next(answers)})())
    plant_end, fw_end = socket.socketpair(socket.AF_UNIX, socket.SOCK_DGRAM)
    sim = Sim(lockstep_spec(tmp_path, holds=[0.05, 0.1]), pair_port(plant_end))
    th = threading.Thread(target=sim.run, daemon=True)
    th.start()
    fw = Firmware(fw_end, th)
    for k in range(1, 13):
        in_order(fw, k, tick_frames(k))
        fw.wait_release()
    sim.stopping = True
    th.join(30.0)
    flags = {r[0]: r[3] for r in fw.releases}
    assert flags[5] == RELEASE_TAKES_COMMAND  # the hold at 0.05 s: tick 6 takes the command
    assert all(f == 0 for k, f in flags.items() if k != 5)


def test_the_device_clock_follows_the_sync_counter_in_real_time(tmp_path: Path) -> None:
    """Real time: a SYNC whose counter says 3 periods passed (two ticks skipped) moves the plant and its
    device clock 3 periods; without skips one period per SYNC."""
    sp = lockstep_spec(tmp_path)
    sp.lockstep = False
    frames: list[tuple[int, bytes]] = []
    counter = 0
    for k in range(1, 41):
        counter += 3 if k in (15, 30) else 1
        for c, d in tick_frames(k):
            frames.append((c, bytes([(counter - 1) % 240 + 1]) if c == SYNC else d))

    class Script:
        def __init__(self) -> None:
            self.frames = list(reversed(frames))

        def recv(self, timeout: float) -> tuple[int, bytes] | None:
            if not self.frames:
                sim.stopping = True
                return None
            return self.frames.pop()

        def send(self, can_id: int, data: bytes) -> bool:
            return True

        def close(self) -> None:
            pass

    sp.dist = {"frame_loss": 0.0, "vision_noise_m": 0.0, "vision_noise_rad": 0.0}
    sim = Sim(sp, Script())
    summary = sim.run()
    ix, tr = load_truth(tmp_path)
    assert summary["sync_periods"] == 44 and summary["sync_jumps"] == 2
    steps = np.diff(tr[:, ix["tdev"]]).round(12)
    plant_steps = np.diff(tr[:, ix["t"]]).round(12)
    assert np.array_equal(steps, plant_steps)  # the device clock moves with the plant
    assert sorted(set(steps.tolist())) == [0.01, 0.03]


def test_the_frame_loss_spares_sdo_responses_and_emcy(tmp_path: Path) -> None:
    """Loss 1: every RPDO, TPDO and heartbeat is lost; the drives' SDO responses still come."""
    plant_end, fw_end = socket.socketpair(socket.AF_UNIX, socket.SOCK_DGRAM)
    sp = lockstep_spec(tmp_path)
    sp.dist["frame_loss"] = 1.0
    sim = Sim(sp, pair_port(plant_end))
    th = threading.Thread(target=sim.run, daemon=True)
    th.start()
    fw = Firmware(fw_end, th)
    for k in range(1, 6):
        in_order(fw, k, tick_frames(k))
        fw.wait_release()
    sim.stopping = True
    th.join(30.0)
    assert sorted(set(fw.received)) == [0x581, 0x582, 0x583]  # the answers to the 0x6060 writes
