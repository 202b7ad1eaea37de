"""`python -m hil.rig prepare | fly | report | all`: the rig's steps (hil/hil.mk runs `all`)."""

from __future__ import annotations

import argparse
import contextlib
import functools
import json
import os
import shutil
import subprocess
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from hil.disturb import SWITCHES, Disturbances
from hil.paths import OUT, REPO
from hil.rig.config import run_dir
from hil.rig.orchestrate import fly_all, fly_budget_s
from hil.rig.prepare import log, prepare
from hil.rig.runs import DILATION, RunDef, default_runs

STEPS = ("prepare", "fly", "report", "all")
# The real-time runs fly in a guest of their own (one vCPU), at this nice level on the host if it may,
# beside the lockstep runs' guest at LOCKSTEP_HOST_NICE: on an otherwise idle machine the real-time
# flight then has a CPU whenever its clock ticks, and the lockstep flights (whose physics do not depend
# on the machine) take the rest. A loaded machine still delays it: the report says degraded then.
REALTIME_HOST_NICE = -5
LOCKSTEP_HOST_NICE = 10
BOOT_BUDGET_S = 600.0  # run-on-vcan's timeout beyond the flights' budget: initramfs, guest boot, shut-down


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
    ap.add_argument("--slot-base", type=int, default=0, help=argparse.SUPPRESS)
    ap.add_argument("--fly-json", default="fly.json", help=argparse.SUPPRESS)
    ap.add_argument("--rig-wall", type=float, default=None, help=argparse.SUPPRESS)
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


@dataclass
class Group:
    """The runs one run-on-vcan invocation (at most one guest boot) flies."""

    name: str  # realtime | lockstep
    runs: list[RunDef]
    parallel: int
    slot_base: int
    nice: int | None  # on the host (None: unchanged)

    @property
    def fly_json(self) -> str:
        return f"fly-{self.name}.json"


def groups(a: argparse.Namespace, runs: list[RunDef]) -> list[Group]:
    """The real-time runs alone (one at a time, slots after the lockstep ones), the lockstep runs."""
    rt = [r for r in runs if r.clock == "realtime"]
    ls = [r for r in runs if r.clock != "realtime"]
    both = bool(rt and ls)
    out = [Group("realtime", rt, 1, a.parallel, REALTIME_HOST_NICE if both else None)] if rt else []
    return out + ([Group("lockstep", ls, a.parallel, 0, LOCKSTEP_HOST_NICE if both else None)] if ls else [])


def shares(out: Path) -> list[str]:
    """The guest's writable shares: the build dir (the firmware's and the plant's builds, the default)
    and --out when it lies elsewhere (the guest sees the host read-only and /tmp as its own tmpfs)."""
    build = REPO / "build"
    out = out.resolve()
    return [] if out.is_relative_to(build) else ["--rw", str(build), "--rw", str(out)]


def fly_command(a: argparse.Namespace, g: Group) -> list[str]:
    """The fly step of a group on vcan: one run-on-vcan invocation, its timeout the runs' budget."""
    cmd = [str(REPO / "hil" / "vm" / "run-on-vcan")] + ([f"--{a.mode}"] if a.mode else [])
    if g.slot_base:
        cmd += ["--iface", f"vcan{g.slot_base}"]
    if g.name == "realtime":
        cmd += ["--smp", "1"]  # one vCPU: the firmware's and the plant's wake-ups on one guest clock
    cmd += shares(Path(a.out))
    if "RUN_ON_VCAN_TIMEOUT" not in os.environ:
        dil = a.dilation if a.dilation is not None else max(DILATION.values())
        cmd += ["--timeout", f"{BOOT_BUDGET_S + fly_budget_s(g.runs, dil, g.parallel):.0f}"]
    cmd += ["--", sys.executable, "-m", "hil.rig", "fly", "--out", str(a.out), "-n", str(a.runs)]
    cmd += ["--ff-off-runs", str(a.ff_off_runs), "--port-kind", a.port_kind]
    cmd += ["--no-drills"] if a.no_drills else []
    cmd += ["--only", ",".join(r.name for r in g.runs)]
    cmd += ["--without", a.without] if a.without else []
    cmd += ["--dilation", str(a.dilation)] if a.dilation is not None else []
    cmd += ["--slot-base", str(g.slot_base), "--fly-json", g.fly_json]
    return [*cmd, "--parallel", str(g.parallel)]


def niced(nice: int | None) -> None:
    """preexec_fn: the group's nice level on the host, if this user may set it."""
    if nice is not None:
        with contextlib.suppress(OSError):
            os.setpriority(os.PRIO_PROCESS, 0, nice)


def clear(out: Path, runs: list[RunDef]) -> None:
    """The previous results of the runs about to fly (a run that does not fly must not be judged on them)."""
    for p in (out / "fly.json", *out.glob("fly-*.json")):
        p.unlink(missing_ok=True)
    for r in runs:
        d = run_dir(out, r.name)
        for old in (d, *d.parent.glob(f"{d.name}.attempt*")):
            shutil.rmtree(old, ignore_errors=True)


def fly_groups(a: argparse.Namespace, runs: list[RunDef], env: dict[str, str]) -> int:
    """Every group at once (each its own run-on-vcan), then fly.json: the groups' summaries merged."""
    gs = groups(a, runs)
    clear(a.out, runs)
    t0 = time.monotonic()
    procs = [
        subprocess.Popen(fly_command(a, g), cwd=REPO, env=env, preexec_fn=functools.partial(niced, g.nice))
        for g in gs
    ]
    rcs = [p.wait() for p in procs]
    for g, rc in zip(gs, rcs, strict=True):
        if rc != 0:
            log(f"run-on-vcan of the {g.name} runs failed with {rc}")
    merge_fly(a.out, runs, gs, time.monotonic() - t0)
    return next((rc for rc in rcs if rc != 0), 0)


def merge_fly(out: Path, runs: list[RunDef], gs: list[Group], wall: float) -> None:
    """fly.json of the whole rig from the groups' files; a group that wrote none still lists its runs
    (the report then fails them: they have no result)."""
    parts: dict[str, dict[str, Any]] = {}
    for g in gs:
        with contextlib.suppress(OSError, ValueError):
            parts[g.name] = json.loads((out / g.fly_json).read_text())
    first: dict[str, Any] = next(iter(parts.values()), {})
    rt = parts.get("realtime", first)
    fly = {
        "mode": first.get("mode"),
        "dilation": rt.get("dilation"),
        "parallel": sum(int(p.get("parallel", 0)) for p in parts.values()),
        "wall_s": wall,
        "run_wall_s": {k: v for p in parts.values() for k, v in p.get("run_wall_s", {}).items()},
        "runs": [asdict(r) for r in runs],
        "errors": sum(int(p.get("errors", 0)) for p in parts.values()),
        "groups": {
            g.name: {
                "runs": [r.name for r in g.runs],
                "host_nice": g.nice,
                **{
                    k: parts[g.name].get(k)
                    for k in ("mode", "parallel", "wall_s", "errors")
                    if g.name in parts
                },
            }
            for g in gs
        },
    }
    (out / "fly.json").write_text(json.dumps(fly, indent=1))


def step(*args: str, env: dict[str, str] | None = None) -> int:
    """A step of `all` in its own process (`python -m MODULE ...` for a module of hil): this one only
    orchestrates, so nothing that a step loaded (cffi modules, the compiler, matplotlib) is torn down
    here."""
    cmd = [sys.executable, "-X", "faulthandler", "-m", *args] if args[0].startswith("hil.") else list(args)
    return subprocess.run(cmd, cwd=REPO, check=False, env=env).returncode


def report_step(out: Path, rig_wall_s: float | None, compare: Path | None) -> int:
    """`python -m hil.report`: the report is a process of its own, so that the fly step, which runs in
    the TCG guest, never imports it (nor python-can and the report's other modules: seconds there)."""
    args = ["--out", str(out)] + ([] if rig_wall_s is None else ["--rig-wall", f"{rig_wall_s:.1f}"])
    return step("hil.report", *args, *([] if compare is None else ["--compare", str(compare)]))


def run_all(a: argparse.Namespace) -> int:
    """Prepare natively, fly on vcan, report natively."""
    t0 = time.monotonic()
    prc = step("hil.rig", "prepare", "--out", str(a.out))
    if prc != 0:
        log(f"prepare failed with {prc}")
        return prc
    env = dict(os.environ)
    env.setdefault("RUN_ON_VCAN_SMP", "2")  # the lockstep runs fly in parallel: give their guest both vCPUs
    rc = fly_groups(a, select_runs(a), env)
    rrc = report_step(a.out, time.monotonic() - t0, a.compare)
    return rc or rrc


def main(argv: list[str] | None = None) -> int:
    a = parser().parse_args(argv)
    if a.step == "prepare":
        prepare(a.out)
        return 0
    if a.step == "fly":
        return fly_all(a.out, select_runs(a), a.port_kind, a.dilation, a.parallel, a.slot_base, a.fly_json)
    if a.step == "report":
        return report_step(a.out, a.rig_wall, a.compare)
    return run_all(a)
