"""The HIL plant process: three CiA 402 drives on vcan, the vision system on UDP, physics on every SYNC."""

from __future__ import annotations

import argparse
import json
import math
import random
import signal
import struct
import sys
import time
from array import array
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import Any

from hil import fwconf
from hil.canbus import Port, RawPort, open_port
from hil.cia402 import EMCY_OVERCURRENT, ERROR_REGISTER_CURRENT, NMT_OPERATIONAL, Drive, State
from hil.disturb import Disturbances
from hil.physics import Plant
from hil.vision import VisionSystem

# One record per SYNC in truth.bin (float64 each), read back by hil/report.py.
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
STATE_CODE = {s: i for i, s in enumerate(State)}
FAULT_KINDS = ("heartbeat-stop", "emcy", "bus-quiet", "vision-freeze", "encoder-stick")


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
    backend: str = "c"  # c: hil/plant (drives + plant in C); python: hil/cia402.py + hil/physics.py

    @staticmethod
    def load(path: Path) -> Spec:
        return Spec(**json.loads(path.read_text()))


class _StopError(Exception):
    pass


class Sim:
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
        self.drives = [Drive(fwconf.drive_params(cfg, j, self.dist.torque_limit_nm)) for j in (1, 2, 3)]
        self.by_rpdo = {d.p.rpdo_cob_id: d for d in self.drives}
        self.plant = Plant(list(spec.q0), self.dist)
        self.rng = random.Random(spec.seed * 7919 + 17)
        self.vision = VisionSystem(
            self.dist.vision_rate_hz,
            self.dist.vision_latency_s,
            self.dist.vision_noise_m,
            self.dist.vision_noise_rad,
            spec.seed,
            fwconf.integer(cfg, "vision_udp_port"),
        )
        self.faults = [Fault(**f) for f in spec.faults]
        for f in self.faults:
            if f.kind not in FAULT_KINDS:
                raise ValueError(f"unknown fault {f.kind!r}; known: {', '.join(FAULT_KINDS)}")
        ids = [0x000, self.sync_id, self.master_hb_id, *self.by_rpdo]
        self.port: Port = port if port is not None else open_port(spec.port_kind, spec.iface, ids)
        self.k = 0
        self.tdev = 0.0
        self.tau_cmd = [0.0, 0.0, 0.0]
        self.log = array("d")
        self.t_enabled: float | None = None  # tdev when all drives first reached Operation enabled
        self.quiet = False
        self.stuck: dict[int, tuple[float, float]] = {}
        self.dropped = 0
        self.frames_in = 0
        self.frames_out = 0
        self.wall_first_sync: float | None = None
        self.k_first = 0
        self.max_lag = 0.0
        self.max_gap = 0.0
        self.last_sync_wall = 0.0
        self.proc_time = 0.0
        self.stopping = False

    backend = "python"

    def plant_t(self) -> float:
        return self.plant.t

    def drive_states(self) -> list[str]:
        return [d.state.value for d in self.drives]

    # ------------------------------------------------------------------------------------------

    def lose(self) -> bool:
        p = self.dist.frame_loss
        return p > 0 and self.rng.random() < p

    def send(self, frames: list[tuple[int, bytes]]) -> None:
        for cob, data in frames:
            if self.quiet or self.lose():
                self.dropped += 1
                continue
            self.port.send(cob, data)
            self.frames_out += 1

    def run(self) -> dict[str, Any]:
        for d in self.drives:
            d.power_on(self.tdev)
            self.send(d.take_output())
        grace = 4 * self.period * self.dilation
        wall_mark = time.monotonic()
        print("HIL-SIM READY", flush=True)
        try:
            while not self.stopping:
                fr = self.port.recv(min(grace, 0.05))
                wall = time.monotonic()
                if fr is None:
                    if wall - wall_mark > grace:
                        self.tdev += (wall - wall_mark) / self.dilation
                        wall_mark = wall
                        self.idle_tick()
                    continue
                self.frames_in += 1
                cob, data = fr
                if cob == self.sync_id:
                    self.tdev += self.period
                    wall_mark = wall
                    t0 = time.perf_counter()
                    self.on_sync(wall)
                    self.proc_time += time.perf_counter() - t0
                elif cob in self.by_rpdo:
                    if not self.lose():
                        self.by_rpdo[cob].on_rpdo(data)
                elif cob == 0x000:
                    for d in self.drives:
                        d.on_nmt(data, self.tdev)
                        self.send(d.take_output())
                elif cob == self.master_hb_id and not self.lose():
                    for d in self.drives:
                        d.on_master_heartbeat(data, self.tdev)
                if self.plant_t() > self.spec.max_nominal_s:
                    break
        except _StopError:
            pass
        return self.finish()

    def idle_tick(self) -> None:
        """No SYNC for a while: the drives' own clocks still run (heartbeats, consumer timeout)."""
        for d in self.drives:
            d.tick(self.tdev)
            self.send(d.take_output())
        if self.plant.steps == 0:
            g, c = self.plant.gripper_pose(), self.plant.chaser_pose()
            self.vision.expose(self.tdev, g, c)
            self.vision.poll(self.tdev)

    def inject(self) -> None:
        if self.t_enabled is None:
            if all(d.state is State.OPERATION_ENABLED for d in self.drives):
                self.t_enabled = self.tdev
            else:
                return
        for f in self.faults:
            if f.k_injected is not None or self.tdev - self.t_enabled < f.at_s - 1e-9:
                continue
            f.k_injected = self.k
            d = self.drives[f.joint]
            if f.kind == "heartbeat-stop":
                d.heartbeat_enabled = False
            elif f.kind == "emcy":
                d.raise_fault(EMCY_OVERCURRENT, ERROR_REGISTER_CURRENT)
            elif f.kind == "bus-quiet":
                self.quiet = True
            elif f.kind == "vision-freeze":
                self.vision.freeze_at = self.tdev
            elif f.kind == "encoder-stick":
                self.stuck[f.joint] = (self.plant.theta(f.joint), 0.0)

    def on_sync(self, wall: float) -> None:
        self.k += 1
        if self.wall_first_sync is None:
            self.wall_first_sync, self.k_first = wall, self.k
        else:
            self.max_gap = max(self.max_gap, wall - self.last_sync_wall)
        self.last_sync_wall = wall
        lag = wall - self.wall_first_sync - (self.k - self.k_first) * self.period * self.dilation
        self.max_lag = max(self.max_lag, lag)
        plant = self.plant
        self.inject()
        fresh = 0
        for j, d in enumerate(self.drives):
            fresh += d.rpdo_fresh
            d.sync(self.tdev, self.period)
            d.tick(self.tdev)
            self.tau_cmd[j] = d.torque_cmd
        out: list[tuple[int, bytes]] = []
        for j, d in enumerate(self.drives):
            if d.nmt == NMT_OPERATIONAL:
                th, w = (plant.theta(j), plant.dtheta(j)) if j not in self.stuck else self.stuck[j]
                step = self.dist.encoder_step_counts
                cob, data = d.tpdo(th, w)
                if step > 1:
                    sw, pos, v = struct.unpack("<HiH", data)
                    pos -= pos % step
                    data = struct.pack("<HiH", sw, pos, v)
                out.append((cob, data))
            out.extend(d.take_output())
        # the drives sampled at the SYNC instant; now the plant moves on under the new torques
        plant.step(self.tau_cmd, self.period)
        self.send(out)
        g, c = plant.gripper_pose(), plant.chaser_pose()
        self.vision.expose(self.tdev, g, c)
        sent = self.vision.poll(self.tdev)
        q, qd = plant.q, plant.qd
        drv = self.drives
        self.log.extend(
            (
                self.k,
                plant.t,
                self.tdev,
                lag,
                q[0],
                q[1],
                q[2],
                q[3],
                q[4],
                q[5],
                qd[0],
                qd[1],
                qd[2],
                qd[3],
                qd[4],
                qd[5],
                *self.tau_cmd,
                *plant.tau,
                drv[0].cw,
                drv[1].cw,
                drv[2].cw,
                STATE_CODE[drv[0].state],
                STATE_CODE[drv[1].state],
                STATE_CODE[drv[2].state],
                drv[0].target_permille,
                drv[1].target_permille,
                drv[2].target_permille,
                fresh,
                sent,
                self.dropped,
            )
        )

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
            "backend": self.backend,
        }
        (out / "sim.json").write_text(json.dumps(summary, indent=1))
        return summary


class CSim(Sim):
    """The same rig side with the drives and the plant in C (hil/plant): one hilp_bus_rx call per SYNC.

    Frames from the firmware are collected in bus order and handed over together with the SYNC that
    ends the cycle; frame loss, the quiet bus and the vision system stay in Python.
    """

    backend = "c"

    def __init__(self, spec: Spec, port: Port | None = None) -> None:
        from host._shared import ffi, lib  # binds hil/plant/plant.h (host/_ffi_build.py)

        super().__init__(spec, port)
        self.ffi, self.lib = ffi, lib
        d = self.dist
        c = ffi.new("hilp_config *")
        lib.hilp_config_default(c)
        eff = lib.HILP_ALL_EFFECTS
        for j in range(3):
            p = self.drives[j].p
            dr = c.drive[j]
            dr.gear_ratio, dr.rated_torque_mNm, dr.direction = p.gear_ratio, p.rated_torque_mnm, p.direction
            dr.counts_per_rev, dr.offset_counts, dr.velocity_lsb_rpm = (
                p.counts_per_rev,
                p.offset_counts,
                p.velocity_lsb_rpm,
            )
        c.current_lag_s, c.torque_limit_Nm = d.current_lag_s, d.torque_limit_nm
        c.coulomb_Nm, c.viscous_Nm_s, c.friction_vel_rad_s = d.coulomb_nm, d.viscous_nms, d.friction_vel_rad_s
        c.encoder_step_counts = max(1, d.encoder_step_counts)
        c.tilt_force_N, c.tilt_direction_rad = d.tilt_force_n, math.radians(d.tilt_direction_deg)
        for bit, on in (
            (lib.HILP_CURRENT_LAG, d.current_lag_s > 0),
            (lib.HILP_TORQUE_LIMIT, d.torque_limit_nm < 1e8),
            (lib.HILP_FRICTION, d.coulomb_nm > 0 or d.viscous_nms > 0),
            (lib.HILP_ENCODER_STEP, d.encoder_step_counts > 1),
            (lib.HILP_TILT, d.tilt_force_n > 0),
        ):
            if not on:
                eff &= ~bit
        c.effects = eff
        if lib.hilp_config_check(c) != lib.FFD_OK:
            raise ValueError("hil/plant rejected the plant configuration")
        s = ffi.new("hilp_state *")
        st = lib.hilp_init(s, c, list(spec.q0))
        if st != lib.FFD_OK:
            raise ValueError(f"hilp_init failed: {st}")
        b = ffi.new("hilp_bus *")
        lib.hilp_bus_default(b)
        b.sync_cob_id = self.sync_id
        for j in range(3):
            p = self.drives[j].p
            b.drive[j].node_id, b.drive[j].rpdo_cob_id, b.drive[j].tpdo_cob_id = (
                p.node_id,
                p.rpdo_cob_id,
                p.tpdo_cob_id,
            )
            b.drive[j].consumer_node = self.master_hb_id - 0x700
        self.c, self.s, self.b = c, s, b
        self.body = ffi.addressof(c, "body")
        self.inb = ffi.new("hilp_frame[64]")
        self.outb = ffi.new("hilp_frame[32]")
        self.status = ffi.new("ffd_status *")
        self.pose = ffi.new("double[3]")
        self.n_in = 0
        self.rpdo_ids = set(self.by_rpdo)
        self.raw = self.port.sock if isinstance(self.port, RawPort) else None
        self.inbufs = [ffi.buffer(self.inb + i, 16) for i in range(64)]
        self.outbufs = [ffi.buffer(self.outb + i, 16) for i in range(32)]
        self._timeout: float | None = None
        self.tx_errors = 0

    def plant_t(self) -> float:
        return float(self.s.t)

    def drive_states(self) -> list[str]:
        return [list(State)[int(self.b.drive[j].state)].value for j in range(3)]

    def send_out(self, n: int) -> None:
        ffi, outb, raw = self.ffi, self.outb, self.raw
        for i in range(n):
            if self.quiet or self.lose():
                self.dropped += 1
                continue
            if raw is not None:  # hilp_frame is a struct can_frame: straight from the C buffer
                try:
                    raw.send(self.outbufs[i])
                except OSError:
                    self.tx_errors += 1
            else:
                f = outb[i]
                self.port.send(f.id, ffi.buffer(f.data)[0 : f.dlc])
            self.frames_out += 1

    def recv(self, timeout: float) -> int | None:
        """Receives one frame into inb[n_in]; its COB-id, or None on timeout."""
        if self.raw is None:
            fr = self.port.recv(timeout)
            if fr is None:
                return None
            cob, data = fr
            f = self.inb[self.n_in]
            f.id, f.dlc = cob, len(data)
            self.ffi.memmove(f.data, data, len(data))
            return cob
        if timeout != self._timeout:
            self.raw.settimeout(timeout)
            self._timeout = timeout
        try:
            self.raw.recv_into(self.inbufs[self.n_in], 16)
        except TimeoutError:
            return None
        return int(self.inb[self.n_in].id) & 0x7FF

    def rx(self) -> None:
        """The collected frames (possibly none) at the current nominal time."""
        n = self.lib.hilp_bus_rx(
            self.b, self.s, self.c, self.inb, self.n_in, self.tdev, self.period, self.outb, 32, self.status
        )
        self.n_in = 0
        if self.status[0] != self.lib.FFD_OK:
            raise FloatingPointError(f"hil/plant: status {self.status[0]} at t={self.s.t:.4f}")
        self.send_out(n)

    def run(self) -> dict[str, Any]:
        self.send_out(self.lib.hilp_bus_power_on(self.b, self.tdev, self.outb, 32))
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
                        lib = self.lib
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
        op = self.lib.HILP_OPERATION_ENABLED
        return all(self.b.drive[j].state == op for j in range(3))

    def inject_c(self) -> None:
        if self.t_enabled is None:
            if self.all_enabled():
                self.t_enabled = self.tdev
            else:
                return
        lib = self.lib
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
        if self.wall_first_sync is None:
            self.wall_first_sync, self.k_first = wall, self.k + 1
        else:
            self.max_gap = max(self.max_gap, wall - self.last_sync_wall)
        self.last_sync_wall = wall
        self.inject_c()
        self.k += 1
        lag = wall - self.wall_first_sync - (self.k - self.k_first) * self.period * self.dilation
        self.max_lag = max(self.max_lag, lag)
        self.rx()
        ffi, lib, s, b = self.ffi, self.lib, self.s, self.b
        q = ffi.unpack(s.q, 6)
        lib.ffd_gripper_pose(self.body, s.q, self.pose)
        self.vision.expose(self.tdev, (self.pose[0], self.pose[1], self.pose[2]), (q[0], q[1], q[2]))
        sent = self.vision.poll(self.tdev)
        tau_cmd = ffi.unpack(s.tau_cmd, 3)
        self.tau_cmd = tau_cmd
        d0, d1, d2 = b.drive[0], b.drive[1], b.drive[2]
        self.log.extend(
            (self.k, s.t, self.tdev, lag, *q, *ffi.unpack(s.qd, 6), *tau_cmd, *ffi.unpack(s.tau, 3),
             d0.cw, d1.cw, d2.cw, d0.state, d1.state, d2.state, d0.target, d1.target, d2.target,
             0, sent, self.dropped)
        )  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("spec", type=Path, help="run spec (JSON, written by hil/rig.py)")
    a = ap.parse_args(argv)
    spec = Spec.load(a.spec)
    sim = CSim(spec) if spec.backend == "c" else Sim(spec)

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
