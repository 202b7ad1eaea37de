"""`host monitor`: a live view of a run (state, faults, cycle, tracking error, joints, torques), read-only."""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass, field
from typing import Any

from host.argtypes import whole_number
from host.errors import UsageError
from host.link import framing, ops
from host.link.client import Client
from host.link.errors import RejectedError

DESCRIPTION = """\
Show, while a run flies, the firmware's state, latched faults, control cycle, the gripper tracking
error, the joint positions and the joint torques, refreshed every --interval seconds (a text table;
with --plot also a live matplotlib window). It only reads: the status snapshot (GET_STATUS) and the
newest telemetry line of the run's log (LOG_INFO, LOG_READ), so the run is not disturbed. The state,
faults, cycle and tracking error come from the status; joints and torques from the telemetry log,
as far as the firmware logs them. Ctrl-C ends it."""

EPILOG = """\
examples:
  host monitor --port /dev/ttyUSB0                  # until Ctrl-C
  host monitor --port /dev/ttyUSB0 --count 1        # one snapshot, e.g. in a script
  host monitor --port /dev/ttyUSB0 --plot           # also plot tracking error and joints live"""

# The telemetry columns shown (firmware/telemetry.c names); a log without one shows "-".
JOINTS = ("theta1", "theta2", "theta3")
TORQUES = ("tau1", "tau2", "tau3")


def register(sub: Any) -> None:
    p = sub.add_parser(
        "monitor",
        help="live view of a run: state, faults, cycle, tracking error, joints, torques (read-only)",
        description=DESCRIPTION,
        epilog=EPILOG,
    )
    ops.add_link_args(p)
    p.add_argument("--interval", type=interval, default=0.5, help="seconds between refreshes (default 0.5)")
    p.add_argument(
        "--count", type=whole_number(1), help="stop after this many refreshes (default: until Ctrl-C)"
    )
    p.add_argument("--plot", action="store_true", help="also plot tracking error and joints in a live window")
    p.set_defaults(func=run)


def interval(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected seconds, got {text!r}") from None
    if not (math.isfinite(v) and 0.05 <= v <= 3600.0):
        raise argparse.ArgumentTypeError(f"expected 0.05 to 3600 s, got {text}")
    return v


@dataclass
class Tail:
    """The newest telemetry line of the current run's log, by its header's column names."""

    run_id: int = -1
    header: list[str] = field(default_factory=list)
    values: dict[str, str] = field(default_factory=dict)


def read_tail(c: Client, tail: Tail) -> None:
    """LOG_INFO, then (once per run) the header line and the last complete line: read-only requests."""
    from host._shared import lib

    try:
        info = c.request(lambda s: framing.simple(lib.LINK_T_LOG_INFO, s), "LOG_INFO").fields
    except RejectedError as exc:
        if exc.code == lib.LINK_E_NO_LOG:
            return  # no run logged since start-up
        raise
    size, run_id = int(info["size"]), int(info["id"])
    if size == 0:
        return
    chunk = framing.CHUNK_MAX
    if run_id != tail.run_id:
        first = c.request(lambda s: framing.log_read(s, 0, min(chunk, size)), "LOG_READ").fields["data"]
        if b"\n" not in first:
            return  # the header is still being written
        tail.run_id, tail.values = run_id, {}
        tail.header = first.split(b"\n", 1)[0].decode(errors="replace").strip().split(",")
    off = max(0, size - chunk)
    data: bytes = c.request(lambda s: framing.log_read(s, off, size - off), "LOG_READ").fields["data"]
    # The last element is the line being written (or empty); the first is a fragment of a line, or
    # with off == 0 the header: the complete lines lie between.
    complete = [ln for ln in data.split(b"\n")[1:-1] if not ln.startswith(b"#")]  # not provenance lines
    if complete:
        fields = complete[-1].decode(errors="replace").strip().split(",")
        if len(fields) == len(tail.header):
            tail.values = dict(zip(tail.header, fields, strict=True))


def _num(values: dict[str, str], key: str, scale: float, fmt: str) -> str:
    try:
        return format(float(values[key]) * scale, fmt)
    except (KeyError, ValueError):
        return "-"


def table(port: str, info: dict[str, Any], st: dict[str, Any], tail: Tail) -> list[str]:
    """The text table of one refresh."""
    state = framing.state_name(st["state"])
    rows = [f"host monitor: {port}, firmware {info['fw_version']}, {time.strftime('%H:%M:%S')}"]
    run = f" (run #{st['run_id']})" if st["run_id"] else ""
    rows.append(f"  state      {state}{run}")
    if st["faults"]:
        rows.append(f"  faults     {', '.join(framing.fault_names(st['faults']))} latched")
    else:
        rows.append("  faults     none")
    rows.append(
        f"  cycle      {st['cycles']} at {st['rate_hz']} Hz, {st['overruns']} overruns "
        f"(worst {st['max_late_us']} us late)"
    )
    if st["has_traj"] and st["run_id"]:
        n, rate = st["traj_samples"], max(st["traj_rate_hz"], 1)
        k = st["sample_index"]
        rows.append(
            f"  sample     {k} of {n} ({100.0 * k / max(n - 1, 1):.1f} %), "
            f"t = {k / rate:.3f} s of {n / rate:.3f} s"
        )
    e = st["tracking_error"]
    rows.append(
        f"  tracking   x {e[0] * 1e3:+.2f} mm, y {e[1] * 1e3:+.2f} mm, psi {math.degrees(e[2]):+.3f} deg"
    )
    v = tail.values
    rows.append(
        "  joints     " + ", ".join(f"{k} {_num(v, k, 180.0 / math.pi, '+.2f')}" for k in JOINTS) + " deg"
    )
    rows.append("  torques    " + ", ".join(f"{k} {_num(v, k, 1.0, '+.3f')}" for k in TORQUES) + " N m")
    rows.append(f"  vision     {st['vision_age_ms']} ms old")
    return rows


class LivePlot:
    """Tracking error and joints against the trajectory time, in an interactive matplotlib window."""

    def __init__(self) -> None:
        import matplotlib
        import matplotlib.pyplot as plt

        if matplotlib.get_backend().lower() in ("agg", "pdf", "svg", "ps", "cairo", "template"):
            raise UsageError(
                f"--plot needs an interactive matplotlib backend (now {matplotlib.get_backend()}): "
                "run it on a desktop session or set MPLBACKEND (e.g. TkAgg)"
            )
        plt.ion()
        self.plt = plt
        self.fig, (self.ax_e, self.ax_q) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
        self.t: list[float] = []
        self.e: list[tuple[float, float, float]] = []
        self.q: list[tuple[float, ...]] = []

    def add(self, st: dict[str, Any], tail: Tail) -> None:
        rate = max(st["traj_rate_hz"], 1)
        e = st["tracking_error"]
        self.t.append(st["sample_index"] / rate)
        self.e.append((e[0] * 1e3, e[1] * 1e3, math.degrees(e[2])))
        self.q.append(tuple(float(tail.values.get(k, "nan")) * 180.0 / math.pi for k in JOINTS))
        self.ax_e.clear()
        self.ax_q.clear()
        for i, lab in enumerate(("x [mm]", "y [mm]", "psi [deg]")):
            self.ax_e.plot(self.t, [v[i] for v in self.e], label=lab)
        for i, k in enumerate(JOINTS):
            self.ax_q.plot(self.t, [v[i] for v in self.q], label=f"{k} [deg]")
        self.ax_e.set(ylabel="tracking error", title="host monitor")
        self.ax_q.set(xlabel="trajectory time [s]", ylabel="joint angle")
        self.ax_e.legend(fontsize=7)
        self.ax_q.legend(fontsize=7)
        self.plt.pause(0.001)


def run(args: argparse.Namespace) -> int:
    live = LivePlot() if args.plot else None
    tty = sys.stdout.isatty()
    tail = Tail()
    shown = 0
    try:
        with ops.session_from(args) as c:
            while True:
                st = ops.status(c)
                read_tail(c, tail)
                rows = table(args.port, c.info, st, tail)
                # A terminal's table refreshes in place; into a file or a pipe each refresh follows the last.
                print(("\x1b[H\x1b[J" if tty else "") + "\n".join(rows), flush=True)
                if live is not None:
                    live.add(st, tail)
                shown += 1
                if args.count is not None and shown >= args.count:
                    return 0
                time.sleep(args.interval)
    except KeyboardInterrupt:
        return 0  # Ctrl-C is how a live view ends
