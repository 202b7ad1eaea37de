"""One flight: the plant process, the firmware under qemu-arm and the pty link, for one run."""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import select
import shutil
import signal
import subprocess
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any

from hil import canlog, procs
from hil import sim as plant_process
from hil.disturb import Disturbances
from hil.paths import FW_BIN, REPO, SCENARIO
from hil.ptylink import PtyLink
from hil.rig import config
from hil.rig.monitor import Monitor
from hil.rig.prepare import FW_COPY, log
from hil.rig.runs import HIL_RATE_HZ, RunDef
from hil.sim import HOLD_COMMAND
from host import cli
from host._shared import lib
from host.link import framing, ops, trajcsv
from host.link.client import Client
from host.link.errors import LinkError
from host.link.transport import SerialTransport
from host.plan import scenario

LOCKSTEP_NICE = 15  # lockstep plant, firmware and CPU hogs; the real-time flight's at -5
REALTIME_NICE = -5
LOG_SIZE_UNKNOWN = 0xFFFFFFFF  # LOG_INFO's size of a log the link cannot describe


def realtime_child() -> None:
    """preexec_fn of a real-time flight's plant and firmware: ahead of the orchestrator and the uploads.

    nice -5 (root only, as in the guest); HIL_FIFO=1 also makes them SCHED_FIFO priority 10. Not by
    default: with three runs on two vCPUs, FIFO tasks of equal priority do not share a CPU, and one
    firmware's non-real-time threads (logger, link) then held the others' plant off for ~1 s.
    """
    with contextlib.suppress(OSError, AttributeError):
        os.setpriority(os.PRIO_PROCESS, 0, REALTIME_NICE)
    if os.environ.get("HIL_FIFO", "0") == "1":
        with contextlib.suppress(OSError, AttributeError):
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))


def lockstep_child(cpu: int | None) -> None:
    """preexec_fn of a lockstep flight's plant and firmware: behind everything (their clock waits for
    them; they share the CPUs with the hogs as equals), on CPU cpu if given (both pin their sending
    thread to the CPU they run on: the orchestrator spreads the runs over the CPUs), as batch tasks
    (procs.batch: the side that sends a tick's frames runs on until it waits, the other then takes
    them all at once)."""
    with contextlib.suppress(OSError):
        os.setpriority(os.PRIO_PROCESS, 0, LOCKSTEP_NICE)
    procs.batch()
    if cpu is not None:
        os.sched_setaffinity(0, {cpu})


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
        cpu: int | None = None,
    ) -> None:
        self.lockstep = rd.clock == "lockstep"
        self.cpu = cpu if self.lockstep else None  # the CPU of the plant and the firmware (lockstep)
        self.rd, self.out, self.mode, self.iface, self.slot = rd, out, mode, iface, slot
        self.dilation = 1.0 if self.lockstep else dilation
        self.port_kind = port_kind
        self.dir = config.run_dir(out, rd.name)
        shutil.rmtree(self.dir, ignore_errors=True)
        self.dir.mkdir(parents=True)
        self.link = PtyLink()
        # The firmware's log_dir in the local temporary directory (tmpfs in the guest: its logger's writes
        # stay off the 9p share), moved to the run's directory (config.FW_RUNS) when the flight ends.
        self.fw_logs = Path(tempfile.mkdtemp(prefix=f"fw-runs-{rd.name}-"))
        self.procs: list[procs.Proc] = []
        self.files: list[IO[bytes]] = []
        self.sim: procs.Forked | None = None
        self.fw: subprocess.Popen[bytes] | None = None
        self.bus_log: canlog.Recording | None = None
        self.result: dict[str, Any] = {
            "name": rd.name,
            "kind": rd.kind,
            "seed": rd.seed,
            "feedforward": rd.feedforward,
            "fault": rd.fault,
            "mode": mode,
            "lockstep": self.lockstep,
            "dilation": self.dilation,
            "rate_hz": HIL_RATE_HZ,
            "cpu": self.cpu,
            "events": [],
        }
        self.t0 = time.monotonic()
        self.monitor = Monitor(self.dir / "monitor.txt", self.t0, self._pids)

    def _pids(self) -> dict[str, int | None]:
        return {
            "sim": None if self.sim is None else self.sim.pid,
            "fw": None if self.fw is None else self.fw.pid,
            "rig": os.getpid(),
        }

    # -- config and processes ---------------------------------------------------------------------

    def write_config(self) -> Path:
        cfg = config.run_config(
            self.rd, self.dir, self.iface, self.slot, self.dilation, self.lockstep, self.fw_logs
        )
        return config.write_config(self.dir, self.rd.name, cfg)

    def child(self) -> None:
        """preexec_fn of the plant and the firmware."""
        if self.lockstep:
            lockstep_child(self.cpu)
        else:
            realtime_child()

    def start_bus_log(self) -> None:
        """can.log: every frame on the run's vcan, from before the plant starts to after the firmware ends.
        candump keeps the default priority, ahead of a lockstep flight's processes (it must keep up with a
        flight that runs as fast as the machine allows); the report fails a recording that lost frames."""
        self.bus_log = canlog.record(self.iface, self.dir / "can.log")
        self.event("candump started")

    def start_sim(self, conf: Path, q0: list[float], holds: list[float] | None = None) -> None:
        self.start_bus_log()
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
        if self.rd.mismatch:  # the camera looks at the scenario's target
            spec["mismatch_seed"] = self.rd.seed
            spec["camera_centre"] = list(scenario.load(SCENARIO).target_position)
        self.result["disturbances"] = dist
        sp = self.dir / "sim-spec.json"
        sp.write_text(json.dumps(spec, indent=1))
        err = (self.dir / "sim.err").open("wb")
        self.files.append(err)
        # `python -m hil.sim SPEC` forked from this process: the plant's modules are imported already
        p = procs.Forked(lambda: plant_process.main([str(sp)]), err, REPO, self.child)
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
        fw = self.out / FW_COPY if (self.out / FW_COPY).is_file() else FW_BIN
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

    def event(self, what: str) -> None:
        self.result["events"].append([round(time.monotonic() - self.t0, 2), what])
        log(f"{self.rd.name}: {what} (+{time.monotonic() - self.t0:.1f} s)")

    def check_fw(self) -> None:
        if self.fw is not None and self.fw.poll() is not None:
            raise RuntimeError(f"firmware exited with {self.fw.returncode}; see {self.dir / 'fw.out'}")

    # -- link ------------------------------------------------------------------------------------

    def host(self, *args: str) -> int:
        """A `host` command over the run's link."""
        t = time.monotonic()
        with self.upload_lock() if args[0] == "upload" else contextlib.nullcontext():
            rc = cli.main([*args, "--port", self.link.host_path])
        self.event(f"host {args[0]} -> {rc} ({time.monotonic() - t:.1f} s)")
        return rc

    @contextlib.contextmanager
    def upload_lock(self) -> Iterator[None]:
        """One upload at a time across the parallel runs: it is the most CPU-hungry step (Python link
        client) and would starve the other runs' firmware and plant in the guest."""
        with (self.out / "runs" / ".upload.lock").open("w") as f:
            fcntl.flock(f, fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(f, fcntl.LOCK_UN)

    def status(self) -> dict[str, Any] | None:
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

    def wait_state(
        self, states: set[int], timeout: float, cond: Callable[[dict[str, Any]], bool] | None = None
    ) -> dict[str, Any] | None:
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            self.check_fw()
            st = self.status()
            if st is not None and st["state"] in states and (cond is None or cond(st)):
                return st
            time.sleep(1.0)
        return None

    # -- lockstep clock --------------------------------------------------------------------------

    def wait_hold(self, timeout: float) -> int:
        """The plant's next "HIL-SIM HOLD k t": the firmware's clock stands after tick k; returns k."""
        assert self.sim is not None and self.sim.stdout is not None
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            self.check_fw()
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

    def resume(self, command: bool = False) -> None:
        """Lets the plant's clock go on after a hold; command: the next tick takes the link command the
        rig sent meanwhile (hil/sim.py HOLD_COMMAND)."""
        assert self.sim is not None and self.sim.stdin is not None
        self.sim.stdin.write(f"{HOLD_COMMAND if command else 'go'}\n".encode())
        self.sim.stdin.flush()

    def command_at_hold(self, t: int, what: str) -> int:
        """A link command while the clock stands: the firmware's control loop takes it at the next tick.

        The session is opened first, so that the command's request is the only traffic. The clock goes
        on with a release for a command (firmware/seam.h FW_LOCKSTEP_F_COMMAND): the firmware's next
        tick starts only once its link thread has posted the command, however long that takes, so the
        command takes effect at the tick after the hold by construction; the report still checks it
        (`start_cycle`)."""
        res: dict[str, str] = {}
        t0 = time.monotonic()
        # A long first timeout: a retransmission would queue behind the request the link thread is
        # still holding.
        tr = SerialTransport(self.link.host_path, ops.DEFAULT_BAUD)
        try:
            c = Client(tr, retries=3, base_timeout=5.0)
            c.connect()

            def send() -> None:
                try:
                    ops.command(c, t, what)
                    res["ok"] = ""
                except LinkError as e:
                    res["error"] = str(e)

            th = threading.Thread(target=send, daemon=True)
            th.start()
            self.resume(command=True)
            th.join(120.0)
        finally:
            tr.close()
        rc = 0 if "ok" in res else 1
        self.event(f"{what} at the hold -> {rc} {res.get('error', '')}({time.monotonic() - t0:.1f} s)")
        return rc

    # -- trajectory and logs ---------------------------------------------------------------------

    def store_trajectory(self, traj: Path) -> None:
        """The trajectory already in the firmware's storage when it starts (as after a reboot on the
        board): the image `host upload` would send (host/link/trajcsv.py), at the firmware's traj_path."""
        table = trajcsv.read_csv(traj)
        image = trajcsv.encode_image(table, trajcsv.sample_rate(table, traj))
        (self.dir / "fw-store" / "trajectory.bin").write_bytes(image)

    def own_log(self, note: str = "") -> bool:
        """The firmware's own run log from its log_dir (the file `host log` downloads)."""
        own = sorted(self.fw_logs.glob("run-*.csv"))
        if not own:
            return False
        shutil.copyfile(own[-1], self.dir / "telemetry.csv")
        self.result["log_source"] = f"firmware log_dir ({own[-1].name}){note}"
        return True

    def log_size(self) -> int | None:
        """The run log's size by LOG_INFO, or None if the link cannot tell."""
        try:
            with ops.session(self.link.host_path, ops.DEFAULT_BAUD, retries=3) as c:
                r = c.request(lambda s: framing.simple(lib.LINK_T_LOG_INFO, s), "LOG_INFO")
                return int(r.fields["size"])
        except LinkError as e:
            self.result["log_error"] = str(e)
            return None

    def fetch_log(self) -> None:
        """`host log` of the run; the firmware's own file from its log_dir if the link cannot deliver it."""
        dst = self.dir / "telemetry.csv"
        size = self.log_size()
        if size is not None and size < LOG_SIZE_UNKNOWN:
            self.result["log_rc"] = self.host("log", "-o", str(dst), "--quiet")
        else:
            # No size, or a log the link cannot describe: `host log` would ask for 4 GiB; the firmware's
            # own file below instead.
            self.result["log_rc"] = None
            self.result["log_error"] = f"LOG_INFO size {size}: host log not attempted"
            self.event(f"host log skipped: LOG_INFO reports size {size}")
        if self.result["log_rc"] == 0 and dst.is_file():
            self.result["log_source"] = "host log"
            return
        self.own_log(", host log failed")

    # -- the end ---------------------------------------------------------------------------------

    def stop_processes(self) -> None:
        if self.lockstep and self.fw is not None and self.sim is not None and self.fw.poll() is None:
            # The firmware's shutdown sequence runs on the plant's clock: signal it, then let the clock go.
            self.fw.send_signal(signal.SIGTERM)
            with contextlib.suppress(OSError, ValueError):
                self.resume()
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.fw.wait(60)
        for p in reversed(self.procs):
            procs.terminate(p, 30)
        if self.bus_log is not None:  # the bus is quiet now: the recording ends once it caught up
            self.result["can_log_drained"] = canlog.stop(self.bus_log)

    def close(self) -> None:
        self.monitor.stop()
        self.stop_processes()
        with contextlib.suppress(OSError):
            shutil.move(self.fw_logs, self.dir / config.FW_RUNS)
        self.result["fw_rc"] = None if self.fw is None else self.fw.returncode
        self.result["sim_rc"] = None if self.sim is None else self.sim.returncode
        self.link.close()
        for f in self.files:
            f.close()
        self.result["wall_s"] = round(time.monotonic() - self.t0, 2)
        self.save()

    def save(self) -> None:
        (self.dir / "result.json").write_text(json.dumps(self.result, indent=1))


def first_cycle(telemetry: Path) -> int | None:
    """The firmware cycle of a run log's first record (the cycle that took the start command)."""
    try:
        with telemetry.open() as f:
            f.readline()  # the column line; then the provenance lines ("# key: value")
            return int(next(ln for ln in f if not ln.startswith("#")).split(",", 1)[0])
    except (OSError, ValueError, StopIteration):
        return None


def initial_state(traj: Path) -> list[float]:
    """q0 of the plant: the trajectory's first sample (chaser pose, joints)."""
    with traj.open() as f:
        f.readline()  # the column line; then the provenance lines ("# key: value")
        v = [float(x) for x in next(ln for ln in f if not ln.startswith("#")).split(",")]
    return [v[lib.TRAJ_COL_X_CH + k] for k in range(3)] + [v[lib.TRAJ_COL_THETA1 + k] for k in range(3)]
