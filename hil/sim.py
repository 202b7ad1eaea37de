"""The HIL plant process: the C drives and plant (hil/plant) on vcan, the vision system on UDP."""

from __future__ import annotations

import argparse
import json
import os
import random
import select
import signal
import socket
import struct
import sys
import time
from array import array
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import Any

from hil import fwconf, plant
from hil.canbus import Port, RawPort, open_port
from hil.disturb import Disturbances
from hil.vision import VisionSystem
from host._shared import ffi, lib

# One record per SYNC in truth.bin (float64 each), read back by hil/report; state{j} is the
# drive's hilp_cia402 code (plant.state_name gives its name).
RECORD_FIELDS = (
    ["k", "t", "tdev", "wall_lag"]
    + [f"q{i}" for i in range(6)]
    + [f"qd{i}" for i in range(6)]
    + [f"tau_cmd{j}" for j in range(3)]
    + [f"tau_act{j}" for j in range(3)]
    + [f"cw{j}" for j in range(3)]
    + [f"state{j}" for j in range(3)]
    + [f"permille{j}" for j in range(3)]
    + ["rpdo_fresh", "vision_sent", "dropped"]
)
FAULT_KINDS = ("heartbeat-stop", "emcy", "bus-quiet", "vision-freeze", "encoder-stick")
# The lockstep frames (firmware/seam.h): the firmware's tick end (tick u32, frames u16, digest u16)
# and the plant's release (tick u32, frames u8, datagrams u8, flags u8).
LOCKSTEP_COB_ID = 0x7FF  # FW_LOCKSTEP_COB_ID: release, plant -> firmware
TICK_END_COB_ID = 0x7FE  # FW_LOCKSTEP_TICK_END_COB_ID: tick end, firmware -> plant
TICK_END = struct.Struct("<IHH")
RELEASE = struct.Struct("<IBBB")
RELEASE_TAKES_COMMAND = 1  # FW_LOCKSTEP_F_COMMAND
HOLD_COMMAND = "command"  # the rig's answer to a hold when it sent a link command meanwhile
# CiA 301 function codes (COB-id bits 10..7) of the drives' frames the frame loss spares: EMCY and
# SDO responses (the loss model is that of the PDOs and the heartbeats, docs/hil.md)
UNLOST_FUNCTIONS = (0x080, 0x580)
MAX_TICK_FRAMES = 256  # frames of one firmware tick the plant takes at most (the firmware sends <= 24)


def tick_digest(ids: list[int]) -> int:
    """fw_seam_lockstep_digest over the ids, in order (firmware/seam.h)."""
    d = 0
    for i in ids:
        d = (d * 31 + (i & 0x7FF) + 1) & 0xFFFF
    return d


class OutOfStepError(RuntimeError):
    """The firmware's tick end does not match the frames the plant received for that tick."""


def pin_to_cpu() -> int | None:
    """Pins this (the plant's only sending) thread to the CPU it runs on, so that its frames and
    datagrams reach the firmware in send order (firmware/seam.h, "Order"); the CPU, None if not."""
    try:
        cpu = int(Path("/proc/thread-self/stat").read_text().rsplit(")", 1)[1].split()[36])
        os.sched_setaffinity(0, {cpu})
    except (OSError, ValueError, IndexError):
        return None
    return cpu


@dataclass
class Fault:
    """An injected fault: kind, time after all drives reached Operation enabled, joint index 0..2."""

    kind: str
    at_s: float
    joint: int = 1
    k_injected: int | None = None


@dataclass
class Spec:
    """One run of the plant process (written by hil/rig.py as JSON)."""

    fw_config: str
    out_dir: str
    q0: list[float]
    seed: int = 1
    iface: str = "vcan0"
    port_kind: str = "raw"
    dist: dict[str, Any] = field(default_factory=dict)
    faults: list[dict[str, Any]] = field(default_factory=list)
    max_nominal_s: float = 120.0
    # Lockstep (firmware/seam.h): after each SYNC's period, send the release frame that starts the
    # firmware's next tick; before releasing the first SYNC at or after each time in holds (nominal s),
    # print "HIL-SIM HOLD k t" and wait for a line on stdin (the rig's start and end points).
    lockstep: bool = False
    holds: list[float] = field(default_factory=list)
    # Reality gap (hil/plant/mismatch.h, docs/campaign.md): the plant integrates the truth drawn from
    # this seed (the campaign's draw of the same seed), the chaser drifts from the moment all drives
    # are enabled (the release at START) and the camera reports through its bias about camera_centre
    # (the scenario's target, the point it looks at). None: the nominal model.
    mismatch_seed: int | None = None
    camera_centre: list[float] | None = None

    @staticmethod
    def load(path: Path) -> Spec:
        return Spec(**json.loads(path.read_text()))


class Sim:
    """The rig side of the bus: the drives and the plant in C, one hilp_bus_rx call per SYNC.

    Frames from the firmware are collected in bus order and handed over together with the SYNC that
    ends the cycle; frame loss, the quiet bus and the vision system stay in Python.
    """

    def __init__(self, spec: Spec, port: Port | None = None) -> None:
        self.spec = spec
        cfg = fwconf.load(Path(spec.fw_config))
        self.cfg = cfg
        self.dist = Disturbances(**spec.dist)
        self.rate = fwconf.num(cfg, "rate_hz")
        self.period = 1.0 / self.rate
        self.dilation = fwconf.num(cfg, "time_dilation")
        self.sync_id = fwconf.integer(cfg, "sync_cob_id")
        self.master_hb_id = 0x700 + fwconf.integer(cfg, "master_node_id")
        self.c = plant.config(self.dist, cfg)
        self.truth: Any = None
        view = None
        if spec.mismatch_seed is not None:
            if spec.camera_centre is None or len(spec.camera_centre) != 2:
                raise ValueError("a mismatch run needs camera_centre [x, y] (the scenario's target)")
            self.truth = plant.truth(spec.mismatch_seed, ffi.addressof(self.c, "body"))
            plant.apply_truth(self.truth, self.c)
            cc = spec.camera_centre
            view = plant.Camera(self.truth, (float(cc[0]), float(cc[1])))
        self.s = ffi.new("hilp_state *")
        st = lib.hilp_init(self.s, self.c, list(spec.q0))
        if st != lib.FFD_OK:
            raise ValueError(f"hilp_init failed: {st}")
        self.b = plant.bus(cfg)
        rpdo = lib.hilp_od_slot(0x1400, 1)
        self.rpdo_ids = {int(self.b.drive[j].od[rpdo]) & 0x7FF for j in range(3)}
        self.cw_slot, self.target_slot = lib.hilp_od_slot(0x6040, 0), lib.hilp_od_slot(0x6071, 0)
        self.rng = random.Random(spec.seed * 7919 + 17)
        self.vision = VisionSystem(
            self.dist.vision_rate_hz,
            self.dist.vision_latency_s,
            self.dist.vision_noise_m,
            self.dist.vision_noise_rad,
            spec.seed,
            fwconf.integer(cfg, "vision_udp_port"),
            view=view,
        )
        self.faults = [Fault(**f) for f in spec.faults]
        for f in self.faults:
            if f.kind not in FAULT_KINDS:
                raise ValueError(f"unknown fault {f.kind!r}; known: {', '.join(FAULT_KINDS)}")
        # NMT, SYNC, the master's heartbeat, the RPDOs and the SDO requests (0x600 + node, CiA 301)
        sdo_rx = [0x600 + int(self.b.drive[j].node_id) for j in range(3)]
        ids = [0x000, self.sync_id, self.master_hb_id, *self.rpdo_ids, *sdo_rx, TICK_END_COB_ID]
        # lockstep: every standard data frame: the tick end counts every frame the firmware sent, so the
        # plant must see them all, whatever ids the firmware uses (the drives ignore the others)
        rx = None if spec.lockstep else ids
        self.port: Port = port if port is not None else open_port(spec.port_kind, spec.iface, rx)
        self.k = 0
        self.tdev = 0.0
        self.tau_cmd = [0.0, 0.0, 0.0]
        self.log = array("d")
        self.t_enabled: float | None = None  # tdev when all drives first reached Operation enabled
        self.quiet = False
        self.dropped = 0
        self.frames_in = 0
        self.frames_out = 0
        self.wall_first_sync: float | None = None
        self.tdev_first = 0.0  # tdev at the first SYNC (the wall-lag's reference)
        self.tdev_sync = 0.0  # tdev at the last SYNC
        self.max_lag = 0.0
        self.max_gap = 0.0
        self.last_sync_wall = 0.0
        self.proc_time = 0.0
        self.stopping = False
        self.body = ffi.addressof(self.c, "body")
        self.inb = ffi.new(f"hilp_frame[{MAX_TICK_FRAMES + 1}]")
        self.outb = ffi.new("hilp_frame[32]")
        self.status = ffi.new("ffd_status *")
        self.pose = ffi.new("double[3]")
        self.n_in = 0
        self.raw = self.port.sock if isinstance(self.port, RawPort) else None
        self.inbufs = [ffi.buffer(self.inb + i, 16) for i in range(MAX_TICK_FRAMES + 1)]
        self.outbufs = [ffi.buffer(self.outb + i, 16) for i in range(32)]
        # The raw socket stays blocking (no Python timeout: that polls before every call, sends too);
        # recv reads without waiting first and polls only when nothing is queued.
        self.waiter = select.poll()
        if self.raw is not None:
            self.raw.settimeout(None)
            self.waiter.register(self.raw, select.POLLIN)
        self.tx_errors = 0
        self.holds = sorted(spec.holds)
        self.release_frames = 0  # frames and datagrams sent since the last release
        self.release_dgrams = 0
        self.ticks = 0  # lockstep: firmware ticks taken (their tick ends)
        self.pinned_cpu: int | None = None
        if spec.lockstep and self.raw is None:
            raise ValueError("lockstep needs the raw CAN port (port_kind raw)")

    def lose(self) -> bool:
        p = self.dist.frame_loss
        return p > 0 and self.rng.random() < p

    def plant_t(self) -> float:
        return float(self.s.t)

    def drive_states(self) -> list[str]:
        return [plant.state_name(int(self.b.drive[j].state)) for j in range(3)]

    def send_out(self, n: int) -> None:
        outb, raw = self.outb, self.raw
        for i in range(n):
            # the disturbance loses TPDOs and heartbeats (docs/hil.md), never SDO responses or EMCY
            lossy = int(outb[i].id) & 0x780 not in UNLOST_FUNCTIONS
            if self.quiet or (lossy and self.lose()):
                self.dropped += 1
                continue
            if raw is not None:  # hilp_frame is a struct can_frame: straight from the C buffer
                try:
                    raw.send(self.outbufs[i])
                    self.release_frames += 1
                except OSError:
                    self.tx_errors += 1
            else:
                f = outb[i]
                self.port.send(f.id, ffi.buffer(f.data)[0 : f.dlc])
            self.frames_out += 1

    def recv(self, timeout: float) -> int | None:
        """Receives one frame into inb[n_in]; its COB-id, or None when none came within timeout (s). A
        frame already queued (in lockstep the usual case: the firmware sent its whole tick before the
        plant runs) costs one system call; only an empty queue is waited on."""
        if self.raw is None:
            fr = self.port.recv(timeout)
            if fr is None:
                return None
            cob, data = fr
            f = self.inb[self.n_in]
            f.id, f.dlc = cob, len(data)
            ffi.memmove(f.data, data, len(data))
            return cob
        buf = self.inbufs[self.n_in]
        try:
            self.raw.recv_into(buf, 16, socket.MSG_DONTWAIT)
        except BlockingIOError:
            if not self.waiter.poll(timeout * 1000.0):
                return None
            try:
                self.raw.recv_into(buf, 16, socket.MSG_DONTWAIT)
            except BlockingIOError:
                return None
        return int(self.inb[self.n_in].id) & 0x7FF

    def rx(self) -> None:
        """The collected frames (possibly none) at the current nominal time."""
        n = lib.hilp_bus_rx(
            self.b, self.s, self.c, self.inb, self.n_in, self.tdev, self.period, self.outb, 32, self.status
        )
        self.n_in = 0
        if self.status[0] != lib.FFD_OK:
            raise FloatingPointError(f"hil/plant: status {self.status[0]} at t={self.s.t:.4f}")
        self.send_out(n)

    def release(self, tick: int) -> bool:
        """Lockstep: the firmware's tick after `tick` may start (after a hold, once the rig says so);
        False when the rig closed the plant's stdin instead."""
        flags = 0
        if self.holds and self.tdev >= self.holds[0] - 1e-9:
            self.holds.pop(0)
            print(f"HIL-SIM HOLD {tick} {self.tdev:.6f}", flush=True)
            line = sys.stdin.readline()
            if not line:
                return False
            if line.strip() == HOLD_COMMAND:  # the next tick takes the link command sent meanwhile
                flags |= RELEASE_TAKES_COMMAND
        data = RELEASE.pack(tick & 0xFFFFFFFF, self.release_frames, self.release_dgrams, flags)
        assert self.raw is not None
        self.raw.send(struct.pack("<IB3x8s", LOCKSTEP_COB_ID, len(data), data))
        self.release_frames = self.release_dgrams = 0
        return True

    def take_tick(self, tick: int, ids: list[int], digest: int) -> bool:
        """Lockstep: every frame of firmware tick `tick` is here (inb[0..n_in), `ids` in arrival order):
        the drives take them, the plant advances on the tick's SYNC, then the release. False when the
        rig ended the flight at a hold."""
        if tick != self.ticks + 1:
            raise OutOfStepError(f"tick end {tick} after tick {self.ticks}: the firmware is out of step")
        if tick_digest(ids) != digest:
            raise OutOfStepError(
                f"tick {tick}: its {len(ids)} frames arrived out of the firmware's send order "
                f"(ids {', '.join(f'0x{i:03X}' for i in ids)}; digest {tick_digest(ids):#06x}, "
                f"the firmware's {digest:#06x})"
            )
        self.ticks = tick
        synced = self.sync_id in ids
        if synced and self.k == 0:  # the drives power on with the firmware's first SYNC
            self.send_out(lib.hilp_bus_power_on(self.b, self.tdev, self.outb, 32))
        if synced:
            self.tdev += self.period
            t0 = time.perf_counter()
            self.on_sync(time.monotonic())
            self.proc_time += time.perf_counter() - t0
        else:
            self.rx()  # a tick without SYNC (this firmware sends one every tick): the drives take it now
        return self.release(tick)

    def run_lockstep(self) -> dict[str, Any]:
        """Nominal time only: the plant moves on each SYNC, the firmware's clock on each release. A tick
        is taken once its tick end and every frame it counts have arrived, whatever the delivery order."""
        self.pinned_cpu = pin_to_cpu()
        print("HIL-SIM READY", flush=True)
        ids: list[int] = []  # the current tick's frames, in arrival order
        end: tuple[int, int, int] | None = None  # its tick end: tick, frames, digest
        while True:
            # After SIGTERM only what is queued already: the firmware has ended (its last tick end sent).
            cob = self.recv(0.0 if self.stopping else 0.5)
            if cob is None:
                if self.stopping:
                    break
                continue
            if cob == TICK_END_COB_ID:
                if end is not None:
                    raise OutOfStepError(f"a second tick end before tick {end[0]}'s frames were all here")
                end = TICK_END.unpack(bytes(ffi.buffer(self.inb[self.n_in].data)))
            else:
                self.frames_in += 1
                ids.append(cob)
                if len(ids) > MAX_TICK_FRAMES:
                    raise OutOfStepError(f"more than {MAX_TICK_FRAMES} frames in one firmware tick")
                lossy = cob in self.rpdo_ids or cob == self.master_hb_id
                if not (lossy and self.lose()):
                    self.n_in += 1
            if end is not None and len(ids) >= end[1]:
                if len(ids) > end[1]:
                    raise OutOfStepError(f"tick {end[0]}: {len(ids)} frames, the firmware counted {end[1]}")
                go_on = self.take_tick(end[0], ids, end[2])
                ids, end = [], None
                if not go_on or self.plant_t() > self.spec.max_nominal_s:
                    break
        return self.finish()

    def run(self) -> dict[str, Any]:
        if self.spec.lockstep:
            return self.run_lockstep()
        self.send_out(lib.hilp_bus_power_on(self.b, self.tdev, self.outb, 32))
        grace = 4 * self.period * self.dilation
        wall_mark = time.monotonic()
        print("HIL-SIM READY", flush=True)
        while not self.stopping:
            cob = self.recv(min(grace, 0.05))
            wall = time.monotonic()
            if cob is None:
                if wall - wall_mark > grace:
                    self.tdev += (wall - wall_mark) / self.dilation
                    wall_mark = wall
                    self.rx()
                    if self.k == 0:
                        lib.ffd_gripper_pose(self.body, self.s.q, self.pose)
                        self.vision.expose(self.tdev, tuple(self.pose), tuple(self.s.q[0:3]))
                        self.vision.poll(self.tdev)
                continue
            self.frames_in += 1
            if cob != self.sync_id and (cob in self.rpdo_ids or cob == self.master_hb_id) and self.lose():
                continue
            self.n_in += 1
            if cob == self.sync_id:
                self.tdev += self.period
                wall_mark = wall
                t0 = time.perf_counter()
                self.on_sync(wall)
                self.proc_time += time.perf_counter() - t0
            elif self.n_in >= 63:
                self.rx()
            if self.plant_t() > self.spec.max_nominal_s:
                break
        return self.finish()

    def all_enabled(self) -> bool:
        op = lib.HILP_OPERATION_ENABLED
        return all(self.b.drive[j].state == op for j in range(3))

    def inject(self) -> None:
        if self.t_enabled is None:
            if self.all_enabled():
                self.t_enabled = self.tdev
                if self.truth is not None:  # released with its drift
                    for i in range(3):
                        self.s.qd[i] += self.truth.drift[i]
            else:
                return
        for f in self.faults:
            if f.k_injected is not None or self.tdev - self.t_enabled < f.at_s - 1e-9:
                continue
            f.k_injected = self.k + 1  # takes effect at this SYNC
            d = self.b.drive[f.joint]
            if f.kind == "heartbeat-stop":
                d.inject |= lib.HILP_INJ_NO_HEARTBEAT
            elif f.kind == "emcy":
                self.send_out(lib.hilp_bus_fault(self.b, f.joint, self.outb, 32))
            elif f.kind == "bus-quiet":
                self.quiet = True
            elif f.kind == "vision-freeze":
                self.vision.freeze_at = self.tdev
            elif f.kind == "encoder-stick":
                d.inject |= lib.HILP_INJ_ENCODER_STUCK

    def on_sync(self, wall: float) -> None:
        """A SYNC (tdev already one period on): the drives take the cycle's frames and the plant advances
        by the periods its CiA 301 counter says; the device clock tdev follows them (a SYNC after k - 1
        skipped ticks is k periods on), so the vision and the faults run on the plant's time."""
        if self.wall_first_sync is None:
            self.wall_first_sync, self.tdev_first = wall, self.tdev
        else:
            self.max_gap = max(self.max_gap, wall - self.last_sync_wall)
        self.last_sync_wall = wall
        self.inject()
        self.k += 1
        periods0 = int(self.s.sync_periods)
        self.rx()
        periods = int(self.s.sync_periods) - periods0  # 1 without the counter; 0 for a repeat
        # never back: over a quiet bus (real time) tdev ran on with the wall clock meanwhile
        self.tdev = max(self.tdev, self.tdev_sync + periods * self.period)
        self.tdev_sync = self.tdev
        lag = wall - self.wall_first_sync - (self.tdev - self.tdev_first) * self.dilation
        if self.spec.lockstep:
            lag = 0.0  # the firmware waits for the plant: no schedule to lag (and the log stays reproducible)
        self.max_lag = max(self.max_lag, lag)
        s, b = self.s, self.b
        q = ffi.unpack(s.q, 6)
        lib.ffd_gripper_pose(self.body, s.q, self.pose)
        self.vision.expose(self.tdev, (self.pose[0], self.pose[1], self.pose[2]), (q[0], q[1], q[2]))
        sent0 = self.vision.sent
        sent = self.vision.poll(self.tdev)
        self.release_dgrams += self.vision.sent - sent0
        tau_cmd = ffi.unpack(s.tau_cmd, 3)
        self.tau_cmd = tau_cmd
        d0, d1, d2 = b.drive[0], b.drive[1], b.drive[2]
        cw, tg = self.cw_slot, self.target_slot
        self.log.extend(
            (self.k, s.t, self.tdev, lag, *q, *ffi.unpack(s.qd, 6), *tau_cmd, *ffi.unpack(s.tau, 3),
             d0.od[cw], d1.od[cw], d2.od[cw], d0.state, d1.state, d2.state, d0.od[tg], d1.od[tg], d2.od[tg],
             0, sent, self.dropped)
        )  # fmt: skip

    def finish(self) -> dict[str, Any]:
        out = Path(self.spec.out_dir)
        out.mkdir(parents=True, exist_ok=True)
        with (out / "truth.bin").open("wb") as f:
            self.log.tofile(f)
        self.port.close()
        self.vision.close()
        summary = {
            "fields": RECORD_FIELDS,
            "syncs": self.k,
            "nominal_s": self.plant_t(),
            "period_s": self.period,
            "dilation": self.dilation,
            "max_wall_lag_s": self.max_lag,
            "max_sync_gap_wall_s": self.max_gap,
            "sim_cpu_per_sync_us": 1e6 * self.proc_time / max(1, self.k),
            "frames_in": self.frames_in,
            "frames_out": self.frames_out,
            "frames_dropped": self.dropped,
            "vision_sent": self.vision.sent,
            "t_enabled": self.t_enabled,
            "faults": [
                {"kind": f.kind, "at_s": f.at_s, "joint": f.joint, "k_injected": f.k_injected}
                for f in self.faults
            ],
            "final_drive_states": self.drive_states(),
            "final_torque_cmd": list(self.tau_cmd),
            # the CiA 301 SYNC counter as the drives read it (hilp_state; 0x1019 = 0: not read)
            "sync_periods": int(self.s.sync_periods),
            "sync_jumps": int(self.s.sync_jumps),
            "sync_skipped": int(self.s.sync_skipped),
            "sync_repeats": int(self.s.sync_repeats),
            # lockstep: the firmware ticks taken, and the CPU the plant's thread was pinned to
            "lockstep_ticks": self.ticks,
            "pinned_cpu": self.pinned_cpu,
        }
        if self.truth is not None:
            summary["mismatch"] = {
                "seed": self.spec.mismatch_seed,
                "camera_centre": self.spec.camera_centre,
                "true_body": plant.true_params(self.truth),
                "drawn": plant.drawn(self.truth),
            }
        (out / "sim.json").write_text(json.dumps(summary, indent=1))
        return summary


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("spec", type=Path, help="run spec (JSON, written by hil/rig.py)")
    a = ap.parse_args(argv)
    spec = Spec.load(a.spec)
    sim = Sim(spec)

    def stop(_s: int, _f: FrameType | None) -> None:
        sim.stopping = True

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    s = sim.run()
    print(
        "HIL-SIM DONE " + json.dumps({k: s[k] for k in ("syncs", "nominal_s", "max_wall_lag_s")}), flush=True
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
