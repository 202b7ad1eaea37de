"""The HIL rig: plan, then (on vcan) upload/start/fly/log every run against the plant, then the report."""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import IO, Any

from hil import fwconf
from hil.paths import FW_BIN, OUT, REPO, SCENARIO

# HIL control rate and time dilation (docs/hil.md, "Timing"): 100 Hz keeps a 16 s manoeuvre at
# 1600 cycles; the firmware's wall-clock period is dilation / rate, long enough for qemu-arm in a
# TCG guest plus the Python plant to finish every cycle.
HIL_RATE_HZ = 100
DILATION = {"direct": 4.0, "guest": 8.0}
# Joint PID gains for the HIL rate (the firmware's defaults are starting values for 500 Hz; at 100 Hz,
# with one period of measurement and one of command delay, joints 1-2 oscillate at ~8 rad/s and the
# gripper ends 10-25 mm off). Per joint kp = I w^2, kd = 2 zeta I w, ki = 0.3 kp with the effective
# joint inertias I ~ (0.6, 0.3, 0.06) kg m^2 of the paper's arm, w = 10 rad/s, zeta ~ 1.4 (docs/hil.md).
HIL_GAINS = {
    "joint1_kp_Nm_per_rad": "60", "joint1_kd_Nm_s_per_rad": "16", "joint1_ki_Nm_per_rad_s": "18",
    "joint2_kp_Nm_per_rad": "30", "joint2_kd_Nm_s_per_rad": "8", "joint2_ki_Nm_per_rad_s": "9",
    "joint3_kp_Nm_per_rad": "6", "joint3_kd_Nm_s_per_rad": "1.6", "joint3_ki_Nm_per_rad_s": "1.8",
}  # fmt: skip
START_AT_S = 3.0  # drills: fault injected this long after all drives reached Operation enabled
AFTER_FAULT_S = 1.0  # drills: nominal time recorded after the fault latched
# Lockstep (firmware/seam.h, docs/hil.md "Lockstep"): the plant holds the firmware's clock at these
# nominal times so that the rig's link commands take effect at a fixed tick: the upload at the first
# tick (the firmware is booting), the start command once it is idle (boot + first vision frames take
# well under 1 s), the end after the manoeuvre, the hold and the stop (track) or the drill.
HOLD_START_S = 2.0
HOLD_END_AFTER_S = 1.0  # track: after the trajectory's last sample + hold_after_end_s
DRILL_RECORD_S = START_AT_S + 1.0 + 5.0 + AFTER_FAULT_S  # drills: enabling, fault, its bound, after
LINK_RUNS = ("nominal-1", "drill-upload-cut")  # lockstep runs that upload and fetch the log over the link
LOCKSTEP_NICE = 15  # lockstep plant, firmware and CPU hogs; the real-time flight's at -5


@dataclass
class RunDef:
    """One firmware run against the plant."""

    name: str
    kind: str  # track | drill | upload-cut
    seed: int
    feedforward: int = 1
    fault: dict[str, Any] | None = None
    dist: dict[str, Any] = field(default_factory=dict)
    clock: str = "lockstep"  # lockstep (simulator-released ticks) | realtime (the board's periodic clock)
    hogs: int = 0  # CPU-hog processes beside the flight (-1: one per CPU): the reproducibility twin


def default_runs(n: int, n_ff_off: int, drills: bool) -> list[RunDef]:
    # The real-time flight first (the machine is quietest then); the twin of nominal-2 flies beside
    # one CPU hog per core and must log byte for byte what nominal-2 logged (report.py).
    runs = [RunDef("realtime-1", "track", 1, clock="realtime")]
    runs += [RunDef(f"nominal-{i}", "track", i) for i in range(1, n + 1)]
    if n >= 2:
        runs.append(RunDef("repro-2", "track", 2, hogs=-1))
    runs += [RunDef(f"ff-off-{i}", "track", i, feedforward=0) for i in range(1, n_ff_off + 1)]
    if drills:
        runs += [
            RunDef(
                "drill-heartbeat-stop",
                "drill",
                101,
                fault={"kind": "heartbeat-stop", "at_s": START_AT_S, "joint": 1},
            ),
            RunDef("drill-emcy", "drill", 102, fault={"kind": "emcy", "at_s": START_AT_S, "joint": 0}),
            RunDef(
                "drill-bus-quiet", "drill", 103, fault={"kind": "bus-quiet", "at_s": START_AT_S, "joint": 0}
            ),
            RunDef(
                "drill-vision-freeze",
                "drill",
                104,
                fault={"kind": "vision-freeze", "at_s": START_AT_S, "joint": 0},
            ),
            RunDef(
                "drill-encoder-stick",
                "drill",
                105,
                fault={"kind": "encoder-stick", "at_s": START_AT_S, "joint": 1},
            ),
            RunDef("drill-upload-cut", "upload-cut", 106),
        ]
    return runs


def _realtime_child() -> None:
    """preexec_fn of the plant and the firmware: ahead of the orchestrator and the uploads.

    nice -5 (root only, as in the guest); HIL_FIFO=1 also makes them SCHED_FIFO priority 10. Not by
    default: with three runs on two vCPUs, FIFO tasks of equal priority do not share a CPU, and one
    firmware's non-real-time threads (logger, link) then held the others' plant off for ~1 s.
    """
    with contextlib.suppress(OSError, AttributeError):
        os.setpriority(os.PRIO_PROCESS, 0, -5)
    if os.environ.get("HIL_FIFO", "0") == "1":
        with contextlib.suppress(OSError, AttributeError):
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))


def log(msg: str) -> None:
    print(f"hil: {msg}", file=sys.stderr, flush=True)


# ------------------------------------------------------------------------------------------------
# prepare (natively, before the guest): plan, the second trajectory for the upload-cut drill, config
# ------------------------------------------------------------------------------------------------


def base_config() -> dict[str, str]:
    path = REPO / "firmware" / "ovf-fw.conf"
    return fwconf.load(path) if path.is_file() else {}


def prepare(out: Path) -> None:
    from host import cli

    out.mkdir(parents=True, exist_ok=True)
    traj = out / "traj.csv"
    t0 = time.monotonic()
    rc = cli.main(["plan", str(SCENARIO), "-o", str(traj), "--rate", str(HIL_RATE_HZ)])
    if rc != 0:
        raise SystemExit(f"hil: host plan failed ({rc})")
    log(f"planned {traj} in {time.monotonic() - t0:.1f} s")
    write_slow_variant(traj, out / "traj-alt.csv", 1.25)
    # The binary under test, frozen for this rig run (the build tree may be rebuilt meanwhile).
    import hashlib

    if not FW_BIN.is_file():
        raise SystemExit(f"hil: {FW_BIN} not built (make firmware)")
    shutil.copy2(FW_BIN, out / "ovf-fw")
    digest = hashlib.sha256((out / "ovf-fw").read_bytes()).hexdigest()
    (out / "ovf-fw.sha256").write_text(
        f"{digest}  {FW_BIN.relative_to(REPO) if FW_BIN.is_relative_to(REPO) else FW_BIN}\n"
    )
    log(f"firmware under test: {FW_BIN} sha256 {digest[:16]}...")
    # The guest's root is read-only: byte-compile what it imports now, so it need not compile each time.
    import compileall

    for d in ("hil", "host"):
        compileall.compile_dir(str(REPO / d), quiet=1)


def write_slow_variant(src: Path, dst: Path, stretch: float) -> None:
    """The same path flown `stretch` times slower (linear re-sampling): a different valid trajectory."""
    import numpy as np

    a = np.loadtxt(src, delimiter=",", skiprows=1)
    t = a[:, 0]
    rate = round(1.0 / (t[1] - t[0]))
    n = round(float(t[-1]) * stretch * rate) + 1
    tn = np.arange(n) / rate
    cols = [tn] + [np.interp(tn / stretch, t, a[:, c]) for c in range(1, a.shape[1])]
    header = src.read_text().splitlines()[0]
    lines = [header] + [f"{r[0]:.9f}," + ",".join(f"{v:.12g}" for v in r[1:]) for r in np.column_stack(cols)]
    dst.write_text("\n".join(lines) + "\n")


# ------------------------------------------------------------------------------------------------
# fly (on a vcan bus: directly or inside the run-on-vcan guest)
# ------------------------------------------------------------------------------------------------


class Flight:
    """Everything for one run: the config, the plant process, the firmware under qemu-arm, the link."""

    def __init__(
        self,
        rd: RunDef,
        out: Path,
        mode: str,
        iface: str,
        dilation: float,
        port_kind: str,
        slot: int = 0,
        lockstep: bool = True,
    ) -> None:
        from hil.ptylink import PtyLink

        self.lockstep = lockstep
        if self.lockstep:
            dilation = 1.0
        self.rd = rd
        self.dir = out / "runs" / rd.name
        shutil.rmtree(self.dir, ignore_errors=True)
        self.dir.mkdir(parents=True)
        self.out = out
        self.iface = iface
        self.dilation = dilation
        self.port_kind = port_kind
        self.slot = slot
        self.mode = mode
        self.link = PtyLink()
        self.procs: list[subprocess.Popen[bytes]] = []
        self.files: list[IO[bytes]] = []
        self.result: dict[str, Any] = {
            "name": rd.name,
            "kind": rd.kind,
            "seed": rd.seed,
            "feedforward": rd.feedforward,
            "fault": rd.fault,
            "mode": mode,
            "lockstep": self.lockstep,
            "dilation": dilation,
            "rate_hz": HIL_RATE_HZ,
            "events": [],
        }
        self.t0 = time.monotonic()
        self._mon_stop = False
        self._mon = threading.Thread(target=self._monitor, daemon=True)
        self._mon.start()

    def _monitor(self) -> None:
        """Every 5 s: free memory and the CPU seconds / RSS of the plant and the firmware (monitor.txt)."""
        with (self.dir / "monitor.txt").open("w") as f:
            while not self._mon_stop:
                parts = [f"{time.monotonic() - self.t0:7.1f}s"]
                with contextlib.suppress(OSError):
                    for ln in Path("/proc/meminfo").read_text().splitlines():
                        if ln.startswith("MemAvailable"):
                            parts.append("avail " + ln.split()[1] + "kB")
                for name, p in (
                    ("sim", getattr(self, "sim", None)),
                    ("fw", getattr(self, "fw", None)),
                    ("rig", None),
                ):
                    pid = os.getpid() if name == "rig" else (p.pid if p is not None else None)
                    if pid is None:
                        continue
                    with contextlib.suppress(OSError, IndexError, ValueError):
                        st = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
                        cpu = (int(st[11]) + int(st[12])) / os.sysconf("SC_CLK_TCK")
                        rss = int(st[21]) * os.sysconf("SC_PAGE_SIZE") // 1024
                        parts.append(f"{name} cpu {cpu:.1f}s rss {rss}kB")
                f.write(" ".join(parts) + "\n")
                f.flush()
                time.sleep(5.0)

    # -- config and processes ---------------------------------------------------------------------

    def write_config(self) -> Path:
        cfg = base_config()
        cfg.update(
            {
                "rate_hz": str(HIL_RATE_HZ),
                "time_dilation": str(self.dilation),
                "can_interface": self.iface,
                "vision_bind_address": "127.0.0.1",
                "feedforward": str(self.rd.feedforward),
                "traj_path": str(self.dir / "fw-store" / "trajectory.bin"),
                "vision_udp_port": str(5005 + self.slot),
                "log_dir": str(self.dir / "fw-runs"),
                "serial_device": "",
                "lockstep": "1" if self.lockstep else "0",
            }
        )
        if os.environ.get("HIL_FW_GAINS", "hil") == "hil":  # HIL_FW_GAINS=firmware: keep ovf-fw.conf's
            cfg.update(HIL_GAINS)
        for k in list(fwconf.RIG_KEYS) + [f"joint{j}_{k}" for j in (1, 2, 3) for k in fwconf.RIG_JOINT_KEYS]:
            cfg.setdefault(k, fwconf.get(cfg, k))
        (self.dir / "fw-store").mkdir(parents=True, exist_ok=True)
        path = self.dir / "ovf-fw.conf"
        path.write_text(fwconf.render(cfg, f"HIL run {self.rd.name} (written by hil/rig.py)"))
        return path

    def start_sim(self, conf: Path, q0: list[float], holds: list[float] | None = None) -> None:
        from hil.disturb import Disturbances

        dist = Disturbances(**self.rd.dist).as_dict()
        spec = {
            "fw_config": str(conf),
            "out_dir": str(self.dir),
            "q0": q0,
            "seed": self.rd.seed,
            "iface": self.iface,
            "port_kind": self.port_kind,
            "dist": dist,
            "faults": [self.rd.fault] if self.rd.fault else [],
            "lockstep": self.lockstep,
            "holds": holds or [],
        }
        self.result["disturbances"] = dist
        sp = self.dir / "sim-spec.json"
        sp.write_text(json.dumps(spec, indent=1))
        err = (self.dir / "sim.err").open("wb")
        self.files.append(err)
        p = subprocess.Popen(
            [sys.executable, "-m", "hil.sim", str(sp)],
            cwd=REPO,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=err,
            preexec_fn=self.child,
        )
        self.procs.append(p)
        self.sim = p
        assert p.stdout is not None
        line = p.stdout.readline().decode(errors="replace")
        if "HIL-SIM READY" not in line:
            raise RuntimeError(f"plant process did not start: {line!r}; see {self.dir / 'sim.err'}")
        self.event("sim ready")

    def start_fw(self, conf: Path) -> None:
        qemu = shutil.which("qemu-arm-static") or "qemu-arm-static"
        outf = (self.dir / "fw.out").open("wb")
        self.files.append(outf)
        fw = self.out / "ovf-fw" if (self.out / "ovf-fw").is_file() else FW_BIN
        cmd = [qemu, str(fw), "--config", str(conf), "--serial", self.link.fw_path]
        if self.lockstep and shutil.which("setpriv"):
            # Lockstep needs no locked memory; without CAP_IPC_LOCK the firmware's mlockall fails (a
            # warning) instead of faulting in all of qemu-arm's ~190 MB (~12 s of CPU in the guest).
            cmd = ["setpriv", "--bounding-set=-ipc_lock", "--", *cmd]
        self.fw = subprocess.Popen(
            cmd, cwd=REPO, stdout=outf, stderr=subprocess.STDOUT, preexec_fn=self.child
        )
        self.procs.append(self.fw)
        self.event("firmware started")

    def child(self) -> None:
        """preexec_fn of the plant and the firmware: real-time runs ahead of everything, lockstep runs
        behind it (their clock waits for them; they share the CPUs with the hogs as equals)."""
        if self.lockstep:
            with contextlib.suppress(OSError):
                os.setpriority(os.PRIO_PROCESS, 0, LOCKSTEP_NICE)
        else:
            _realtime_child()

    def event(self, what: str) -> None:
        self.result["events"].append([round(time.monotonic() - self.t0, 2), what])
        log(f"{self.rd.name}: {what} (+{time.monotonic() - self.t0:.1f} s)")

    # -- link ------------------------------------------------------------------------------------

    def host(self, *args: str) -> int:
        from host import cli

        t = time.monotonic()
        with self.upload_lock() if args[0] == "upload" else contextlib.nullcontext():
            rc = cli.main([*args, "--port", self.link.host_path])
        self.event(f"host {args[0]} -> {rc} ({time.monotonic() - t:.1f} s)")
        return rc

    @contextlib.contextmanager
    def upload_lock(self) -> Iterator[None]:
        """One upload at a time across the parallel runs: it is the most CPU-hungry step (Python link
        client) and would starve the other runs' firmware and plant in the guest."""
        import fcntl

        with (self.out / "runs" / ".upload.lock").open("w") as f:
            fcntl.flock(f, fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(f, fcntl.LOCK_UN)

    def status(self) -> dict[str, Any] | None:
        from host.link import ops
        from host.link.errors import LinkError

        try:
            with ops.session(self.link.host_path, ops.DEFAULT_BAUD, retries=3) as c:
                st = ops.status(c)
        except LinkError:
            return None
        return {k: (v.hex() if isinstance(v, bytes) else v) for k, v in st.items()}

    def held_status(self, timeout: float = 300.0) -> dict[str, Any] | None:
        """The status while the clock stands: it cannot change, so ask until the link answers (a busy
        machine delays the firmware's link thread beyond the client's retries)."""
        t_end = time.monotonic() + timeout
        while True:
            st = self.status()
            if st is not None or time.monotonic() > t_end:
                return st
            time.sleep(1.0)

    def wait_state(self, states: set[int], timeout: float, cond: Any = None) -> dict[str, Any] | None:
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            if self.fw.poll() is not None:
                raise RuntimeError(f"firmware exited with {self.fw.returncode}; see {self.dir / 'fw.out'}")
            st = self.status()
            if st is not None and st["state"] in states and (cond is None or cond(st)):
                return st
            time.sleep(1.0)
        return None

    # -- the run ---------------------------------------------------------------------------------

    def fly(self, traj: Path, traj_alt: Path, q0: list[float]) -> dict[str, Any]:
        from host._shared import lib

        if self.lockstep:
            return self.fly_lockstep(traj, traj_alt, q0)
        conf = self.write_config()
        self.start_sim(conf, q0)
        self.start_fw(conf)
        nominal = 1.0 / self.dilation  # nominal seconds per wall second at best
        st = self.wait_state({lib.FW_STATE_IDLE}, 60.0 + 10.0 / nominal)
        if st is None:
            raise RuntimeError("firmware never reached IDLE (drives not seen?)")
        self.event("firmware idle")
        r = self.result
        if self.rd.kind == "upload-cut":
            return self.upload_cut(traj, traj_alt)
        r["upload_rc"] = self.host("upload", str(traj), "--quiet")
        if r["upload_rc"] != 0:
            raise RuntimeError("host upload failed")
        r["start_rc"] = self.host("start")
        if r["start_rc"] != 0:
            st = self.status()
            r["status_end"] = st
            raise RuntimeError(f"host start failed; firmware status {st}")
        run_id = self.status_field("run_id")
        if self.rd.kind == "track":
            # RUNNING -> HOLDING -> STOPPING -> IDLE (or FAULT)
            budget = (20.0 + 10.0) * self.dilation * 3 + 60
            st = self.wait_state(
                {lib.FW_STATE_IDLE, lib.FW_STATE_FAULT}, budget, lambda s: s["run_id"] == run_id
            )
        else:
            budget = (START_AT_S + 5.0) * self.dilation * 3 + 60
            st = self.wait_state(
                {lib.FW_STATE_FAULT, lib.FW_STATE_IDLE}, budget, lambda s: s["run_id"] == run_id
            )
            time.sleep(AFTER_FAULT_S * self.dilation)  # drives must stay safe afterwards
        if st is None:
            raise RuntimeError("the run did not end in time")
        self.event(f"run ended in state {st['state']}, faults 0x{st['faults']:x}")
        r["status_end"] = st
        self.fetch_log()
        return r

    # -- lockstep ------------------------------------------------------------------------------

    def wait_hold(self, timeout: float) -> int:
        """The plant's next "HIL-SIM HOLD k t": the firmware's clock stands after tick k; returns k."""
        import select

        assert self.sim.stdout is not None
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            if self.fw.poll() is not None:
                raise RuntimeError(f"firmware exited with {self.fw.returncode}; see {self.dir / 'fw.out'}")
            ready, _, _ = select.select([self.sim.stdout], [], [], 1.0)
            if not ready:
                continue
            line = self.sim.stdout.readline().decode(errors="replace")
            if not line:
                raise RuntimeError(f"plant process ended; see {self.dir / 'sim.err'}")
            if line.startswith("HIL-SIM HOLD"):
                k, t = line.split()[2:4]
                self.event(f"plant holds the clock at SYNC {k} (t = {float(t):.2f} s)")
                return int(k)
        raise RuntimeError(f"the plant did not reach its next hold within {timeout:.0f} s wall")

    def resume(self) -> None:
        assert self.sim.stdin is not None
        self.sim.stdin.write(b"go\n")
        self.sim.stdin.flush()

    def command_at_hold(self, t: int, what: str) -> int:
        """A link command while the clock stands: the firmware's control loop takes it at the next tick.

        The session is opened first, so that the command's request is the only traffic; the firmware's
        link thread posts the command as soon as it has read the request and then waits (up to 1 s,
        firmware/link_server.c) for the control loop. The clock is released once the firmware has read
        every byte of it, plus a moment; the report checks that the command took effect at the tick
        after the hold (`start_cycle`)."""
        from host.link import ops
        from host.link.client import Client
        from host.link.errors import LinkError
        from host.link.transport import SerialTransport

        res: dict[str, str] = {}

        def send() -> None:
            try:
                ops.command(c, t, what)
                res["ok"] = ""
            except LinkError as e:
                res["error"] = str(e)

        t0 = time.monotonic()
        # A long first timeout: a retransmission would queue behind the request the link thread is
        # still holding, and the clock is only released once the firmware has read what was sent.
        tr = SerialTransport(self.link.host_path, ops.DEFAULT_BAUD)
        try:
            c = Client(tr, retries=3, base_timeout=5.0)
            c.connect()
            sent = self.link.bytes_to_fw
            th = threading.Thread(target=send, daemon=True)
            th.start()
            if not self.link.wait_read(sent, 60.0):
                raise RuntimeError(f"{what}: the firmware did not read the request")
            time.sleep(0.25)  # the link thread decodes and posts it (microseconds of work)
            self.resume()
            th.join(120.0)
        finally:
            tr.close()
        rc = 0 if "ok" in res else 1
        self.event(f"{what} at the hold -> {rc} {res.get('error', '')}({time.monotonic() - t0:.1f} s)")
        return rc

    def store_trajectory(self, traj: Path) -> None:
        """The trajectory already in the firmware's storage when it starts (as after a reboot on the
        board): the image `host upload` would send (host/link/trajcsv.py), at the firmware's traj_path."""
        from host.link import trajcsv

        table = trajcsv.read_csv(traj)
        image = trajcsv.encode_image(table, trajcsv.sample_rate(table, traj))
        (self.dir / "fw-store" / "trajectory.bin").write_bytes(image)

    def fly_lockstep(self, traj: Path, traj_alt: Path, q0: list[float]) -> dict[str, Any]:
        """The trajectory uploaded at the first tick (or stored before the start), the start command at
        HOLD_START_S, the end at a fixed nominal time: every flight of a seed the same, however fast or
        busy the machine. `host upload` and `host log` in the runs that exercise the link
        (LINK_RUNS), the firmware's own run log elsewhere (the link costs more wall time than the flight)."""
        from host._shared import lib

        r = self.result
        conf = self.write_config()
        cfg = fwconf.load(conf)
        via_link = self.rd.name in LINK_RUNS
        if self.rd.kind == "track":
            duration = float(traj.read_text().rstrip().rsplit("\n", 1)[1].split(",")[0])
            t_end = HOLD_START_S + duration + fwconf.num(cfg, "hold_after_end_s") + HOLD_END_AFTER_S
        elif self.rd.kind == "drill":
            t_end = HOLD_START_S + DRILL_RECORD_S
        else:
            t_end = HOLD_START_S + START_AT_S
        holds = [HOLD_START_S, t_end] if self.rd.kind != "upload-cut" else [HOLD_START_S, t_end, t_end + 2.0]
        if via_link:
            holds.insert(0, 0.0)
        else:
            self.store_trajectory(traj)
        self.start_sim(conf, q0, holds=holds)
        self.start_fw(conf)
        if via_link:
            self.wait_hold(120.0)
            r["upload_rc"] = self.host("upload", str(traj), "--quiet")
            if r["upload_rc"] != 0:
                raise RuntimeError("host upload failed")
            self.resume()
        r["start_hold_cycle"] = self.wait_hold(600.0)
        st = self.held_status()
        if st is None or st["state"] != lib.FW_STATE_IDLE:
            r["status_end"] = st
            raise RuntimeError(f"firmware not idle at t = {HOLD_START_S} s: status {st}")
        self.event("firmware idle")
        if self.rd.kind == "upload-cut":
            self.cut_upload(traj_alt, st)
        r["start_rc"] = self.command_at_hold(lib.LINK_T_START, "START")
        if r["start_rc"] != 0:
            r["status_end"] = self.held_status()
            raise RuntimeError(f"host start failed; firmware status {r['status_end']}")
        run_id = st["run_id"] + 1  # the run this start began
        self.wait_hold(3600.0)
        if self.rd.kind == "upload-cut":  # the previous trajectory flies: stop it after a while
            r["stop_rc"] = self.command_at_hold(lib.LINK_T_STOP, "STOP")
            self.wait_hold(600.0)
        st = self.held_status()
        if st is None or st["run_id"] != run_id:
            raise RuntimeError(f"status at the end hold: {st}")
        self.event(f"run ended in state {st['state']}, faults 0x{st['faults']:x}")
        r["status_end"] = st
        if via_link:
            self.fetch_log()
        else:
            self.own_log()
        r["start_cycle"] = first_cycle(self.dir / "telemetry.csv")
        r["start_on_time"] = r["start_cycle"] == r["start_hold_cycle"] + 1
        return r

    def cut_upload(self, traj_alt: Path, before: dict[str, Any]) -> None:
        """While the clock stands: an upload of B cut after 40 kB; A must still be stored afterwards."""
        r = self.result
        sent0 = self.link.bytes_to_fw
        self.link.cut_after(40_000)
        r["cut_upload_rc"] = self.host("upload", str(traj_alt), "--quiet", "--retries", "2")
        r["cut_after_bytes"] = self.link.bytes_to_fw - sent0
        self.event(f"cable cut after {r['cut_after_bytes']} bytes of the second upload")
        self.link.reconnect()
        after = self.held_status()
        r["traj_before"] = before["traj_sha"]
        r["traj_after"] = None if after is None else after["traj_sha"]
        r["previous_intact"] = after is not None and after["traj_sha"] == before["traj_sha"]

    def own_log(self) -> None:
        """The firmware's own run log from its log_dir (the file `host log` downloads)."""
        own = sorted((self.dir / "fw-runs").glob("run-*.csv"))
        if own:
            shutil.copyfile(own[-1], self.dir / "telemetry.csv")
            self.result["log_source"] = f"firmware log_dir ({own[-1].name})"

    def fetch_log(self) -> None:
        """`host log` of the run; the firmware's own file from its log_dir if the link cannot deliver it."""
        from host._shared import lib
        from host.link import framing, ops
        from host.link.errors import LinkError

        dst = self.dir / "telemetry.csv"
        size: int | None = None
        try:
            with ops.session(self.link.host_path, ops.DEFAULT_BAUD, retries=3) as c:
                r = c.request(lambda s: framing.simple(lib.LINK_T_LOG_INFO, s), "LOG_INFO")
                size = int(r.fields["size"])
        except LinkError as e:
            self.result["log_error"] = str(e)
        if size is not None and size < 0xFFFFFFFF:
            self.result["log_rc"] = self.host("log", "-o", str(dst), "--quiet")
        else:
            # No size, or 0xFFFFFFFF (a log the link cannot describe): `host log` would ask for 4 GiB;
            # the firmware's own file below instead.
            self.result["log_rc"] = None
            self.result["log_error"] = f"LOG_INFO size {size}: host log not attempted"
            self.event(f"host log skipped: LOG_INFO reports size {size}")
        if self.result["log_rc"] == 0 and dst.is_file():
            self.result["log_source"] = "host log"
            return
        own = sorted((self.dir / "fw-runs").glob("run-*.csv"))
        if own:
            shutil.copyfile(own[-1], dst)
            self.result["log_source"] = f"firmware log_dir ({own[-1].name}), host log failed"

    def status_field(self, key: str) -> Any:
        st = self.status()
        return None if st is None else st[key]

    def upload_cut(self, traj: Path, traj_alt: Path) -> dict[str, Any]:
        """Upload A, then B with the cable pulled half-way: A must still be stored and fly."""
        from host._shared import lib

        r = self.result
        r["upload_rc"] = self.host("upload", str(traj), "--quiet")
        before = self.status()
        assert before is not None
        size = traj_alt.stat().st_size if traj_alt.exists() else 0
        sent0 = self.link.bytes_to_fw
        self.link.cut_after(40_000)
        r["cut_upload_rc"] = self.host("upload", str(traj_alt), "--quiet", "--retries", "2")
        r["cut_after_bytes"] = self.link.bytes_to_fw - sent0
        self.event(f"cable cut after {r['cut_after_bytes']} bytes of the second upload (csv {size} bytes)")
        time.sleep(2.0)
        self.link.reconnect()
        after = self.wait_state({lib.FW_STATE_IDLE}, 60.0)
        r["traj_before"] = before["traj_sha"]
        r["traj_after"] = None if after is None else after["traj_sha"]
        r["previous_intact"] = after is not None and after["traj_sha"] == before["traj_sha"]
        # The previous trajectory still flies: start it, stop it after a while.
        r["start_rc"] = self.host("start")
        time.sleep(START_AT_S * self.dilation)
        r["stop_rc"] = self.host("stop")
        st = self.wait_state({lib.FW_STATE_IDLE, lib.FW_STATE_FAULT}, 60.0)
        r["status_end"] = st
        self.fetch_log()
        return r

    def close(self) -> None:
        self._mon_stop = True
        if self.lockstep and hasattr(self, "fw") and hasattr(self, "sim") and self.fw.poll() is None:
            # The firmware's shutdown sequence runs on the plant's clock: signal it, then let the clock go.
            self.fw.send_signal(signal.SIGTERM)
            with contextlib.suppress(OSError, ValueError):
                self.resume()
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.fw.wait(60)
        for p in reversed(self.procs):
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
                try:
                    p.wait(30)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
        self.result["fw_rc"] = self.fw.returncode if hasattr(self, "fw") else None
        self.result["sim_rc"] = self.sim.returncode if hasattr(self, "sim") else None
        self.link.close()
        for f in self.files:
            f.close()
        self.result["wall_s"] = round(time.monotonic() - self.t0, 2)
        (self.dir / "result.json").write_text(json.dumps(self.result, indent=1))


def first_cycle(telemetry: Path) -> int | None:
    """The firmware cycle of a run log's first record (the cycle that took the start command)."""
    try:
        with telemetry.open() as f:
            f.readline()
            return int(f.readline().split(",", 1)[0])
    except (OSError, ValueError):
        return None


def initial_state(traj: Path) -> list[float]:
    """q0 of the plant: the trajectory's first sample (chaser pose, joints)."""
    from host._shared import lib

    with traj.open() as f:
        f.readline()
        v = [float(x) for x in f.readline().split(",")]
    return [v[lib.TRAJ_COL_X_CH + k] for k in range(3)] + [v[lib.TRAJ_COL_THETA1 + k] for k in range(3)]


@contextlib.contextmanager
def timed(what: str) -> Iterator[None]:
    t = time.monotonic()
    yield
    log(f"{what}: {time.monotonic() - t:.1f} s")


def make_iface(name: str) -> bool:
    """A further vcan interface for a parallel slot (root only, as in the guest)."""
    if Path(f"/sys/class/net/{name}").exists():
        return True
    if os.geteuid() != 0 or shutil.which("ip") is None:
        return False
    ok = subprocess.run(["ip", "link", "add", "dev", name, "type", "vcan"], check=False).returncode == 0
    return ok and subprocess.run(["ip", "link", "set", "up", name], check=False).returncode == 0


def overload(fl: Flight, rd: RunDef, rc: int, st: dict[str, Any]) -> str | None:
    """Why a run failed for the machine rather than for the system under test, or None.

    Faults latched before the start command (run_id 0: firmware idle, no physics) or, in a tracking
    run, a communication fault (heartbeat, TPDO, overrun) while the plant process lagged the nominal
    schedule by more than two wall-clock periods: the machine did not keep up with the dilation.
    """
    if rc != 0 and fl.result.get("start_rc") not in (None, 0) and st.get("run_id", 1) == 0:
        return f"overload before the start (faults 0x{int(st.get('faults', 0)):x})"
    if rd.kind != "track" or not st:
        return None
    comm = int(st.get("faults", 0)) & ((1 << 0) | (1 << 3) | (1 << 15))
    try:
        lag = float(json.loads((fl.dir / "sim.json").read_text())["max_wall_lag_s"])
    except (OSError, ValueError, KeyError):
        return None
    if comm and lag > 2.0 / HIL_RATE_HZ * fl.dilation:
        return f"communication fault 0x{comm:x} while the plant lagged {lag:.2f} s behind the wall clock"
    return None


def fly_one(out: Path, rd: RunDef, port_kind: str, dil: float, iface: str, slot: int) -> int:
    """One run in this process (a slot of fly_all): its own vcan interface, UDP port and ptys."""
    mode = os.environ.get("RUN_ON_VCAN", "direct")
    if os.geteuid() == 0:
        # `host upload` and the status polls must not starve a real-time flight: this process runs at
        # nice 10, its plant and firmware at -5 (lockstep ones at LOCKSTEP_NICE).
        os.nice(10)
    from hil import hogs

    busy = hogs.start(rd.hogs, LOCKSTEP_NICE)
    if busy:
        log(f"{rd.name}: {len(busy)} CPU hog(s) beside this flight")
    try:
        return fly_attempts(out, rd, port_kind, dil, iface, slot, mode)
    finally:
        hogs.stop(busy)


def fly_attempts(out: Path, rd: RunDef, port_kind: str, dil: float, iface: str, slot: int, mode: str) -> int:
    """The run; a real-time run that failed because the machine did not keep up once more, slower."""
    traj, alt = out / "traj.csv", out / "traj-alt.csv"
    rc = 1
    for attempt in range(2):
        fl = Flight(rd, out, mode, iface, dil, port_kind, slot, rd.clock == "lockstep")
        fl.result["attempt"] = attempt + 1
        try:
            fl.fly(traj, alt, initial_state(traj))
            rc = 0
        except Exception as e:  # recorded in the run's result; the report fails the rig
            fl.result["error"] = repr(e)
            log(f"{rd.name}: ERROR {e!r}")
        finally:
            fl.close()
        st = fl.result.get("status_end") or {}
        why = None if fl.lockstep else overload(fl, rd, rc, st)
        if why is None:
            break
        fl.result["retried_because"] = why
        (fl.dir / "result.json").write_text(json.dumps(fl.result, indent=1))
        shutil.move(str(fl.dir), str(fl.dir.with_name(f"{fl.dir.name}.attempt{attempt + 1}")))
        dil *= 1.5
        log(f"{rd.name}: {why}; once more with dilation {dil:g}")
    return rc


def fly_all(out: Path, runs: list[RunDef], port_kind: str, dilation: float | None, parallel: int) -> int:
    """Every run, up to `parallel` at a time (each on its own vcan interface), one process per run."""
    mode = os.environ.get("RUN_ON_VCAN", "direct")
    iface0 = os.environ.get("RUN_ON_VCAN_IFACE", "vcan0")
    dil = dilation if dilation is not None else DILATION.get(mode, DILATION["guest"])
    t0 = time.monotonic()
    ifaces = [iface0]
    for i in range(1, parallel):
        if not make_iface(f"vcan{i}" if iface0 != f"vcan{i}" else f"vcanx{i}"):
            break
        ifaces.append(f"vcan{i}" if iface0 != f"vcan{i}" else f"vcanx{i}")
    log(f"{len(runs)} runs, {len(ifaces)} at a time on {', '.join(ifaces)} ({mode}, dilation {dil:g})")
    (out / "runs").mkdir(parents=True, exist_ok=True)
    pending = list(runs)
    running: dict[int, tuple[subprocess.Popen[bytes], RunDef, float]] = {}
    walls: dict[str, float] = {}
    errors = 0
    while pending or running:
        for slot, iface in enumerate(ifaces):
            if slot in running or not pending:
                continue
            rd = pending.pop(0)
            spec = out / "runs" / f".{rd.name}.json"
            spec.write_text(json.dumps(asdict(rd)))
            cmd = [
                sys.executable,
                "-m",
                "hil.rig",
                "fly-one",
                "--out",
                str(out),
                "--run-spec",
                str(spec),
                "--port-kind",
                port_kind,
                "--dilation",
                str(dil),
                "--iface",
                iface,
                "--slot",
                str(slot),
            ]
            running[slot] = (subprocess.Popen(cmd, cwd=REPO), rd, time.monotonic())
            time.sleep(5.0)  # stagger the start-ups (imports, firmware boot, upload)
        for slot, (p, rd, ts) in list(running.items()):
            if p.poll() is not None:
                errors += p.returncode != 0
                walls[rd.name] = round(time.monotonic() - ts, 1)
                del running[slot]
        time.sleep(0.5)
    wall = time.monotonic() - t0
    (out / "fly.json").write_text(
        json.dumps(
            {
                "mode": mode,
                "dilation": dil,
                "parallel": len(ifaces),
                "wall_s": wall,
                "run_wall_s": walls,
                "runs": [asdict(r) for r in runs],
                "errors": errors,
            },
            indent=1,
        )
    )
    log(f"flew {len(runs)} runs in {wall:.1f} s ({mode}, dilation {dil:g}, {len(ifaces)} in parallel)")
    return 0


# ------------------------------------------------------------------------------------------------


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m hil.rig", description=__doc__)
    ap.add_argument("step", choices=("prepare", "fly", "fly-one", "report", "all"))
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument(
        "-n",
        "--runs",
        type=int,
        default=int(os.environ.get("HIL_RUNS", "6")),
        help="repetitions with different disturbance seeds (default 6)",
    )
    ap.add_argument("--ff-off-runs", type=int, default=int(os.environ.get("HIL_FF_OFF_RUNS", "2")))
    ap.add_argument("--no-drills", action="store_true", default=os.environ.get("HIL_DRILLS", "1") == "0")
    ap.add_argument("--only", default=os.environ.get("HIL_ONLY", ""), help="comma-separated run names")
    ap.add_argument("--port-kind", default=os.environ.get("HIL_CAN", "raw"), choices=("raw", "python-can"))
    ap.add_argument("--dilation", type=float, default=None)
    ap.add_argument("--mode", default=os.environ.get("HIL_MODE", ""), help="run-on-vcan --direct/--guest")
    ap.add_argument(
        "--without",
        default=os.environ.get("HIL_WITHOUT", ""),
        help="comma-separated disturbances to switch off (hil/disturb.py SWITCHES, or 'all')",
    )
    ap.add_argument(
        "--parallel",
        type=int,
        default=int(os.environ.get("HIL_PARALLEL", "3")),
        help="runs flown at the same time, each on its own vcan (default 3; 1 without root)",
    )
    ap.add_argument("--run-spec", type=Path, help=argparse.SUPPRESS)
    ap.add_argument("--rig-wall", type=float, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--iface", default="vcan0", help=argparse.SUPPRESS)
    ap.add_argument("--slot", type=int, default=0, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.step == "fly-one":
        rd = RunDef(**json.loads(a.run_spec.read_text()))
        return fly_one(a.out, rd, a.port_kind, a.dilation, a.iface, a.slot)
    runs = default_runs(a.runs, a.ff_off_runs, not a.no_drills)
    if a.without:
        from hil.disturb import SWITCHES, Disturbances

        names = list(SWITCHES) if a.without == "all" else a.without.split(",")
        off = Disturbances().without(*names).as_dict()
        for r in runs:
            r.dist = off
    if a.only:
        wanted = set(a.only.split(","))
        runs = [r for r in runs if r.name in wanted]
    if a.step == "prepare":
        prepare(a.out)
        return 0
    if a.step == "fly":
        return fly_all(a.out, runs, a.port_kind, a.dilation, a.parallel)
    if a.step == "report":
        from hil import report  # numpy, matplotlib: only for this step

        return report.main(a.out, rig_wall_s=a.rig_wall)
    # all: prepare natively, fly on vcan (one guest boot at most), report natively
    # Each step in its own process: this one only orchestrates (stdlib), so nothing that a step loaded
    # (cffi modules, the compiler, numpy, matplotlib) is torn down here.
    t0 = time.monotonic()
    prc = subprocess.run(
        [sys.executable, "-X", "faulthandler", "-m", "hil.rig", "prepare", "--out", str(a.out)],
        cwd=REPO,
        check=False,
    ).returncode
    if prc != 0:
        log(f"prepare failed with {prc}")
        return prc
    cmd = [str(REPO / "hil" / "vm" / "run-on-vcan")]
    if a.mode:
        cmd.append(f"--{a.mode}")
    cmd += [
        "--",
        sys.executable,
        "-m",
        "hil.rig",
        "fly",
        "--out",
        str(a.out),
        "-n",
        str(a.runs),
        "--ff-off-runs",
        str(a.ff_off_runs),
        "--port-kind",
        a.port_kind,
    ]
    if a.no_drills:
        cmd.append("--no-drills")
    if a.only:
        cmd += ["--only", a.only]
    if a.without:
        cmd += ["--without", a.without]
    if a.dilation is not None:
        cmd += ["--dilation", str(a.dilation)]
    cmd += ["--parallel", str(a.parallel)]
    env = dict(os.environ)
    env.setdefault("RUN_ON_VCAN_SMP", "2")  # the runs fly in parallel: give the guest both vCPUs
    rc = subprocess.run(cmd, cwd=REPO, check=False, env=env).returncode
    if rc != 0:
        log(f"run-on-vcan failed with {rc}")
    wall = time.monotonic() - t0
    # The report in its own process (numpy, matplotlib, the shared C geometry), natively.
    rrc = subprocess.run(
        [
            sys.executable,
            "-X",
            "faulthandler",
            "-m",
            "hil.rig",
            "report",
            "--out",
            str(a.out),
            "--rig-wall",
            f"{wall:.1f}",
        ],
        cwd=REPO,
        check=False,
    ).returncode
    return rc or rrc


if __name__ == "__main__":
    sys.exit(main())
