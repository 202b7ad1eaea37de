"""`python -m hil.rig prepare | fly | fly-one | report | all`: the rig's steps (hil/hil.mk runs `all`)."""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from hil import report
from hil.disturb import SWITCHES, Disturbances
from hil.paths import OUT, REPO
from hil.rig.orchestrate import fly_all, fly_one
from hil.rig.prepare import log, prepare
from hil.rig.runs import RunDef, default_runs

STEPS = ("prepare", "fly", "fly-one", "report", "all")


def parser() -> argparse.ArgumentParser:
    env = os.environ.get
    ap = argparse.ArgumentParser(prog="python -m hil.rig", description=__doc__)
    ap.add_argument("step", choices=STEPS)
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument(
        "-n",
        "--runs",
        type=int,
        default=int(env("HIL_RUNS", "6")),
        help="repetitions with different disturbance seeds (default 6)",
    )
    ap.add_argument("--ff-off-runs", type=int, default=int(env("HIL_FF_OFF_RUNS", "2")))
    ap.add_argument("--no-drills", action="store_true", default=env("HIL_DRILLS", "1") == "0")
    ap.add_argument("--only", default=env("HIL_ONLY", ""), help="comma-separated run names")
    ap.add_argument("--port-kind", default=env("HIL_CAN", "raw"), choices=("raw", "python-can"))
    ap.add_argument("--dilation", type=float, default=None)
    ap.add_argument("--mode", default=env("HIL_MODE", ""), help="run-on-vcan --direct/--guest")
    ap.add_argument(
        "--without",
        default=env("HIL_WITHOUT", ""),
        help="comma-separated disturbances to switch off (hil/disturb.py SWITCHES, or 'all')",
    )
    ap.add_argument(
        "--parallel",
        type=int,
        default=int(env("HIL_PARALLEL", "3")),
        help="runs flown at the same time, each on its own vcan (default 3; 1 without root)",
    )
    ap.add_argument(
        "--compare",
        type=Path,
        default=None,
        help="report: every lockstep run must match the run of the same name in this rig output too",
    )
    ap.add_argument("--run-spec", type=Path, help=argparse.SUPPRESS)
    ap.add_argument("--rig-wall", type=float, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--iface", default="vcan0", help=argparse.SUPPRESS)
    ap.add_argument("--slot", type=int, default=0, help=argparse.SUPPRESS)
    return ap


def select_runs(a: argparse.Namespace) -> list[RunDef]:
    """The default runs, with the disturbances switched off that --without names, and --only."""
    runs = default_runs(a.runs, a.ff_off_runs, not a.no_drills)
    if a.without:
        names = list(SWITCHES) if a.without == "all" else a.without.split(",")
        off = Disturbances().without(*names).as_dict()
        for r in runs:
            r.dist = off
    if a.only:
        wanted = set(a.only.split(","))
        runs = [r for r in runs if r.name in wanted]
    return runs


def fly_command(a: argparse.Namespace) -> list[str]:
    """The fly step on vcan: one run-on-vcan invocation (at most one guest boot) for every run."""
    cmd = [str(REPO / "hil" / "vm" / "run-on-vcan")] + ([f"--{a.mode}"] if a.mode else [])
    cmd += ["--", sys.executable, "-m", "hil.rig", "fly", "--out", str(a.out), "-n", str(a.runs)]
    cmd += ["--ff-off-runs", str(a.ff_off_runs), "--port-kind", a.port_kind]
    cmd += ["--no-drills"] if a.no_drills else []
    cmd += ["--only", a.only] if a.only else []
    cmd += ["--without", a.without] if a.without else []
    cmd += ["--dilation", str(a.dilation)] if a.dilation is not None else []
    return [*cmd, "--parallel", str(a.parallel)]


def step(*args: str, env: dict[str, str] | None = None) -> int:
    """A step of `all` in its own process: this one only orchestrates, so nothing that a step loaded
    (cffi modules, the compiler, matplotlib) is torn down here."""
    cmd = list(args) if args[0] != "hil.rig" else [sys.executable, "-X", "faulthandler", "-m", *args]
    return subprocess.run(cmd, cwd=REPO, check=False, env=env).returncode


def run_all(a: argparse.Namespace) -> int:
    """Prepare natively, fly on vcan, report natively."""
    t0 = time.monotonic()
    prc = step("hil.rig", "prepare", "--out", str(a.out))
    if prc != 0:
        log(f"prepare failed with {prc}")
        return prc
    env = dict(os.environ)
    env.setdefault("RUN_ON_VCAN_SMP", "2")  # the runs fly in parallel: give the guest both vCPUs
    rc = step(*fly_command(a), env=env)
    if rc != 0:
        log(f"run-on-vcan failed with {rc}")
    wall = time.monotonic() - t0
    compare = ["--compare", str(a.compare)] if a.compare is not None else []
    rrc = step("hil.rig", "report", "--out", str(a.out), "--rig-wall", f"{wall:.1f}", *compare)
    return rc or rrc


def main(argv: list[str] | None = None) -> int:
    a = parser().parse_args(argv)
    if a.step == "fly-one":
        rd = RunDef(**json.loads(a.run_spec.read_text()))
        return fly_one(a.out, rd, a.port_kind, a.dilation, a.iface, a.slot)
    if a.step == "prepare":
        prepare(a.out)
        return 0
    if a.step == "fly":
        return fly_all(a.out, select_runs(a), a.port_kind, a.dilation, a.parallel)
    if a.step == "report":
        return report.main(a.out, rig_wall_s=a.rig_wall, compare=a.compare)
    return run_all(a)
