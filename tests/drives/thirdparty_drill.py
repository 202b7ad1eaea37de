"""The firmware against python-canopen LocalNode drives on vcan: bring-up, a short flight, a drive left
in CSP, restart after SIGTERM. Real time with the firmware slowed by time_dilation (the LocalNode drives
cannot follow the lockstep clock): only states, faults and the joints' motion are judged."""

from __future__ import annotations

import contextlib
import importlib
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from hil.rig.flight import realtime_child

REPO = Path(__file__).resolve().parents[2]
EDS = REPO / "drives" / "ovf-drive.eds"
RATE_HZ = 100  # the HIL rig's rate (hil.rig.HIL_RATE_HZ), with its joint gains
# wall-clock period 160 ms: three Python drives in the TCG guest answered a SYNC in 36 ms (median) and
# 76 ms (99th percentile) on a machine at load 16; at 80 ms a fifth of the cycles saw a late TPDO, at
# 120 ms a flight still faulted now and then with a second test run beside it
DILATION = 16.0
FLIGHT_S = 2.0  # nominal length of the trajectory


# The helper process: one `host` command per JSON line on stdin, its exit status on stdout.
RUNNER = """
import contextlib, json, sys
from host.cli import main
for line in sys.stdin:
    with contextlib.redirect_stdout(sys.stderr):
        rc = main(json.loads(line))
    print(rc, flush=True)
"""


def wall(nominal_s: float) -> float:
    return nominal_s * DILATION


class Drill:
    """The plant with three LocalNode drives, the firmware (native build) and its serial link."""

    def __init__(self, out: Path, iface: str, fw_bin: Path) -> None:
        sys.path.insert(0, str(REPO / "tests"))
        trajgen = importlib.import_module("link.trajgen")  # the link tests' synthetic trajectories

        from hil import fwconf
        from hil.ptylink import PtyLink
        from hil.rig.config import HIL_GAINS
        from hil.thirdparty.plant import ThirdPartyPlant
        from host._shared import lib

        self.lib = lib
        self.out, self.iface, self.fw_bin = out, iface, fw_bin
        out.mkdir(parents=True, exist_ok=True)
        rows = trajgen.table(FLIGHT_S, RATE_HZ, 0.15)
        self.traj = trajgen.write(out / "traj.csv", rows)
        back = rows[::-1].copy()  # the same path flown back: the arm ends where the first flight began
        back[:, 0] = rows[:, 0]
        self.traj_back = trajgen.write(out / "traj-back.csv", back)
        row = [float(x) for x in self.traj.read_text().splitlines()[1].split(",")]
        q0 = [row[lib.TRAJ_COL_X_CH + k] for k in range(3)] + [row[lib.TRAJ_COL_THETA1 + k] for k in range(3)]
        cfg = fwconf.load(REPO / "firmware" / "ovf-fw.conf")
        cfg.update({
            "rate_hz": str(RATE_HZ), "time_dilation": str(DILATION), "can_interface": iface,
            "vision_bind_address": "127.0.0.1", "vision_udp_port": "15105", "serial_device": "",
            "traj_path": str(out / "store" / "trajectory.bin"), "log_dir": str(out / "runs"),
            # a TCG guest on a shared machine wakes the Python drives late now and then
            "tpdo_max_missed_cycles": "10", "overrun_max_consecutive": "50", "hold_after_end_s": "0.5",
        })  # fmt: skip
        cfg.update(HIL_GAINS)
        (out / "store").mkdir(exist_ok=True)
        self.conf = out / "ovf-fw.conf"
        self.conf.write_text(fwconf.render(cfg, "third-party drive drill (tests/drives/thirdparty_drill.py)"))
        self.dump = subprocess.Popen(
            ["candump", "-L", iface], stdout=(out / "can.log").open("w"), stderr=subprocess.DEVNULL
        )
        self.plant = ThirdPartyPlant(iface, self.conf, q0, EDS)
        self.plant.start()
        self.link = PtyLink()
        self.fw: subprocess.Popen[bytes] | None = None
        self.runner: subprocess.Popen[str] | None = None
        self.events: list[tuple[float, str]] = []
        self.t0 = time.monotonic()

    def event(self, what: str) -> None:
        self.events.append((round(time.monotonic() - self.t0, 2), what))
        print(f"drill +{time.monotonic() - self.t0:6.1f} s: {what}", file=sys.stderr, flush=True)

    def start_fw(self, tag: str) -> None:
        log = (self.out / f"fw-{tag}.out").open("wb")
        self.fw = subprocess.Popen(
            [str(self.fw_bin), "--config", str(self.conf), "--serial", self.link.fw_path],
            stdout=log, stderr=subprocess.STDOUT, preexec_fn=realtime_child,
        )  # fmt: skip
        self.event(f"firmware started ({tag})")

    def host(self, *args: str) -> int:
        """A `host` command, run by the helper process (it shares no interpreter lock with the drives,
        and the guest pays Python's start-up once)."""
        if self.runner is None or self.runner.poll() is not None:
            env = dict(os.environ, PYTHONPATH=str(REPO))
            self.runner = subprocess.Popen(
                [sys.executable, "-c", RUNNER], cwd=REPO, env=env, stdin=subprocess.PIPE,
                stdout=subprocess.PIPE, text=True, preexec_fn=_behind,
            )  # fmt: skip
        assert self.runner.stdin is not None and self.runner.stdout is not None
        self.runner.stdin.write(json.dumps([*args, "--port", self.link.host_path]) + "\n")
        self.runner.stdin.flush()
        line = self.runner.stdout.readline()
        rc = int(line) if line.strip() else 125
        self.event(f"host {' '.join(args)} -> {rc}")
        return rc

    def reset_if_faulted(self, what: str) -> list[str]:
        """Faults latched before a phase (reported), cleared so that the phase starts from IDLE."""
        st = self.status() or {}
        faults = list(st.get("fault_names", []))
        if faults:
            self.event(f"{what}: faults {faults} latched before: reset")
            self.host("stop", "--reset-faults")
            self.watch(lambda s: s["state_name"] == "idle" and not s["faults"], 60)
        return faults

    def status(self) -> dict[str, Any] | None:
        from host.link import framing, ops
        from host.link.errors import LinkError

        try:
            with ops.session(self.link.host_path, ops.DEFAULT_BAUD, retries=3) as c:
                st = ops.status(c)
        except LinkError:
            return None
        st = {k: (v.hex() if isinstance(v, bytes) else v) for k, v in st.items()}
        st["state_name"] = framing.state_name(st["state"])
        st["fault_names"] = framing.fault_names(st["faults"])
        return st

    def watch(
        self, until: Callable[[dict[str, Any]], bool], timeout: float
    ) -> tuple[dict[str, Any] | None, set[str]]:
        """Status polled until until(status) or timeout (wall s); the last status and every state seen."""
        seen: set[str] = set()
        t_end = time.monotonic() + timeout
        st = None
        while time.monotonic() < t_end:
            assert self.fw is not None
            if self.fw.poll() is not None:
                raise RuntimeError(f"firmware exited with {self.fw.returncode}")
            st = self.status()
            if st is not None:
                seen.add(st["state_name"])
                if until(st):
                    return st, seen
            time.sleep(1.0)
        return st, seen

    def drive_view(self) -> list[dict[str, Any]]:
        return [{"node": d.id, "state": d.state, "nmt": d.nmt_state, "mode": d.get(0x6061),
                 "emcy": [f"0x{c:04X}" for c in d.emcy_log]} for d in self.plant.drives]  # fmt: skip

    # -- the phases ------------------------------------------------------------------------------

    def bring_up(self) -> dict[str, Any]:
        self.start_fw("first")
        st, seen = self.watch(lambda s: s["state_name"] in ("idle", "fault"), 60 + wall(10))
        self.event(f"bring-up ended in {st and st['state_name']}")
        return {"status": st, "seen": sorted(seen), "drives": self.drive_view()}

    def flight(self, traj: Path) -> dict[str, Any]:
        r: dict[str, Any] = {"faults_before": self.reset_if_faulted("flight"), "trajectory": traj.name}
        r["upload_rc"] = self.host("upload", str(traj), "--quiet")
        before = self.plant.joints()
        run0 = (self.status() or {}).get("run_id")
        r["start_rc"] = self.host("start")
        st, seen = self.watch(
            lambda s: r["start_rc"] != 0 or (s["run_id"] != run0 and s["state_name"] in ("idle", "fault")),
            60 + wall(FLIGHT_S + 10),
        )
        after = self.plant.joints()
        r.update(status=st, seen=sorted(seen), drives=self.drive_view(),
                 joint_move_rad=[round(a - b, 4) for a, b in zip(after, before, strict=True)],
                 max_torque_Nm=[round(t, 4) for t in self.plant.torque_seen])  # fmt: skip
        self.event(f"flight ended in {st and st['state_name']}, faults {st and st['fault_names']}")
        return r

    def csp(self) -> dict[str, Any]:
        faults = self.reset_if_faulted("csp")
        d = self.plant.drives[1]
        d.lock_mode(8)  # left in CSP: 0x6061 = 8, whatever the master writes to 0x6060
        before = self.plant.joints()
        # from where the first flight ended: the start pose check passes, the mode check must refuse
        r: dict[str, Any] = {
            "faults_before": faults,
            "upload_rc": self.host("upload", str(self.traj_back), "--quiet"),
        }
        r["start_rc"] = self.host("start")
        st, seen = self.watch(
            lambda s: s["state_name"] in ("fault", "idle") and bool(s["faults"]), wall(10) + 30
        )
        time.sleep(wall(1.0))
        st2, seen2 = self.watch(lambda s: True, 30)
        after = self.plant.joints()
        r.update(status=st, later=st2, seen=sorted(seen | seen2), drives=self.drive_view(),
                 joint_move_rad=[round(a - b, 5) for a, b in zip(after, before, strict=True)])  # fmt: skip
        d.lock_mode(None)
        r["reset_rc"] = self.host("stop", "--reset-faults")
        st3, _ = self.watch(lambda s: s["state_name"] == "idle" and not s["faults"], 60)
        r["after_reset"] = st3
        self.event(f"csp drill: {st and st['fault_names']}; after reset {st3 and st3['state_name']}")
        return r

    def restart(self) -> dict[str, Any]:
        faults = self.reset_if_faulted("restart")
        assert self.fw is not None
        t = time.monotonic()
        self.fw.send_signal(signal.SIGTERM)
        try:
            rc = self.fw.wait(60 + wall(5))
        except subprocess.TimeoutExpired:
            self.fw.kill()
            rc = self.fw.wait()
        r: dict[str, Any] = {
            "faults_before": faults,
            "sigterm_rc": rc,
            "exit_wall_s": round(time.monotonic() - t, 2),
        }
        self.event(f"firmware exited with {rc}")
        time.sleep(wall(1.0))  # well past the drives' heartbeat consumer time (300 ms)
        r["drives_while_down"] = self.drive_view()
        self.start_fw("second")
        st, seen = self.watch(lambda s: s["state_name"] in ("idle", "fault"), 60 + wall(10))
        r.update(status=st, seen=sorted(seen), drives=self.drive_view())
        self.event(f"restart: {st and st['state_name']}, faults {st and st['fault_names']}")
        r["flight"] = self.flight(self.traj_back)
        return r

    def close(self) -> None:
        if self.fw is not None and self.fw.poll() is None:
            self.fw.send_signal(signal.SIGTERM)
            try:
                self.fw.wait(60)
            except subprocess.TimeoutExpired:
                self.fw.kill()
        if self.runner is not None and self.runner.stdin is not None:
            self.runner.stdin.close()
            self.runner.wait(30)
        self.plant.close()
        self.link.close()
        time.sleep(0.3)
        self.dump.terminate()
        self.dump.wait(10)


def _behind() -> None:
    with contextlib.suppress(OSError):
        os.setpriority(os.PRIO_PROCESS, 0, 5)


def run(out: Path, iface: str, fw_bin: Path) -> dict[str, Any]:
    realtime_child()  # this process is the plant and the three drives: ahead of the link commands
    dr = Drill(out, iface, fw_bin)
    res: dict[str, Any] = {"rate_hz": RATE_HZ, "dilation": DILATION}
    try:
        res["bring_up"] = dr.bring_up()
        if (res["bring_up"]["status"] or {}).get("state_name") == "idle":
            res["flight"] = dr.flight(dr.traj)
            res["csp"] = dr.csp()
            res["restart"] = dr.restart()
    except Exception as exc:  # reported, then asserted on by the test
        res["error"] = f"{type(exc).__name__}: {exc}"
    finally:
        dr.close()
        res["events"] = dr.events
        res["wall_s"] = round(time.monotonic() - dr.t0, 1)
    return res


if __name__ == "__main__":
    print(json.dumps(run(Path(sys.argv[1]), os.environ.get("RUN_ON_VCAN_IFACE", "vcan0"), Path(sys.argv[2]))))
