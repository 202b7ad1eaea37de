"""`python -m campaign run|replay|check|bench`: the Monte Carlo campaign of docs/campaign.md."""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from campaign import figures, report
from campaign.prepare import REPO, prepare
from campaign.runner import Bar, jobs_default, replay, run_seeds
from host.errors import HostError, UsageError

DEFAULT_SCENARIO = REPO / "scenarios" / "paper.toml"
N_WORST_PATHS = 5


def extra_args(args: argparse.Namespace) -> list[str]:
    out: list[str] = []
    for name in args.without:
        out += ["--without", name]
    for kv in args.set:
        out += ["--set", kv]
    return out


def firmware_keys(args: argparse.Namespace) -> dict[str, str]:
    """Firmware configuration keys over the board's: the HIL rig's rate and gains (--rig), then --fw."""
    keys: dict[str, str] = {}
    if args.rig:
        from hil.rig.config import HIL_GAINS
        from hil.rig.runs import HIL_RATE_HZ

        keys["rate_hz"] = str(HIL_RATE_HZ)
        keys.update(HIL_GAINS)
    for kv in args.fw:
        key, sep, value = kv.partition("=")
        key, value = key.strip(), value.strip()
        if not sep or not key or not value:
            raise UsageError(
                f"campaign: --fw {kv!r}: KEY=VALUE (a firmware configuration key, docs/firmware.md)"
            )
        if key.startswith("robot_"):
            raise UsageError(f"campaign: --fw {key}: the nominal model is the scenario's robot")
        keys[key] = value
    return keys


def summary(rep: dict[str, Any]) -> str:
    fe = rep["final_error"]
    lines = [
        f"{rep['scenario']}: {rep['within_target']}/{rep['runs']} runs within "
        f"{1e3 * rep['target']['x_m']:g} mm / {1e3 * rep['target']['y_m']:g} mm / "
        f"{rep['target']['psi_deg']:g} deg "
        f"on the truth; collisions {rep['collisions']}; faults {rep['faults'] or 'none'}",
        "final error      p50      p95      p99      max",
    ]
    for axis in report.AXES:
        p = fe[axis]
        lines.append(f"{axis:<10} " + " ".join(f"{p[k]:8.3f}" for k in ("p50", "p95", "p99", "max")))
    p = rep["rms_tracking_mm"]
    lines.append("rms track mm " + " ".join(f"{p[k]:8.3f}" for k in ("p50", "p95", "p99", "max")))
    c = rep["min_clearance_mm"]
    if c["min"] is not None:
        lines.append(f"min clearance mm: min {c['min']:.2f}, p1 {c['p1']:.2f}, p50 {c['p50']:.2f}")
    if rep["sensitivity"]:
        top = sorted(rep["sensitivity"].items(), key=lambda kv: -max(v * v for v in kv[1].values()))[:5]
        lines.append(
            "largest r^2: "
            + "; ".join(f"{n} " + "/".join(f"{v * v:.2f}" for v in row.values()) for n, row in top)
            + " (x/y/psi)"
        )
    return "\n".join(lines)


def cmd_run(args: argparse.Namespace) -> int:
    out: Path = args.out
    prep = prepare(args.scenario, out, firmware_keys(args))
    extra = extra_args(args)
    seeds = range(args.first, args.first + args.runs)
    t0 = time.monotonic()
    runs = run_seeds(prep, seeds, extra, args.jobs, Bar(args.runs, quiet=args.quiet), judge=report.within)
    wall = time.monotonic() - t0
    with (out / "runs.jsonl").open("w") as f:
        for r in runs:
            f.write(json.dumps(r) + "\n")
    rep = report.build(
        str(args.scenario.relative_to(REPO) if args.scenario.is_relative_to(REPO) else args.scenario), runs
    )
    (out / "report.json").write_text(json.dumps(rep, indent=1) + "\n")
    (out / "settings.json").write_text(
        json.dumps(
            {
                "first_seed": args.first,
                "firmware": firmware_keys(args),
                "driver_args": [*prep.driver_args(), *extra],
            },
            indent=1,
        )
        + "\n"
    )
    if not args.no_figures:
        figures.cdf(runs, out / "cdf.png", f"{rep['scenario']}: {len(runs)} mismatch runs")
        figures.sensitivity_chart(rep["sensitivity"], out / "sensitivity.png")
        by_seed = {int(r["seed"]): r for r in runs}
        paths = []
        for k, seed in enumerate(rep["worst_seeds"][:N_WORST_PATHS]):
            csv = out / f"worst-{k}.csv"
            replay(prep, seed, csv, extra)
            paths.append((by_seed[seed], figures.read_path(csv)))
        if paths:
            figures.worst_paths(paths, prep.target, prep.obstacles, out / "worst.png")
    print(summary(rep))
    print(
        f"{len(runs)} runs in {wall:.1f} s on {min(args.jobs or jobs_default(), len(runs))} processes: "
        f"{len(runs) / wall:.1f} runs/s; {out / 'report.json'}"
    )
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    out: Path = args.out
    prep = prepare(args.scenario, out, firmware_keys(args))
    d = out / f"seed-{args.seed}"
    d.mkdir(parents=True, exist_ok=True)
    run = replay(prep, args.seed, d / "path.csv", extra_args(args))
    (d / "run.json").write_text(json.dumps(run, indent=1) + "\n")
    figures.replay(run, figures.read_path(d / "path.csv"), prep.target, prep.obstacles, d / "run.png")
    ex, ey, ep = report.final_error(run)
    verdict = "within target" if report.within(run) else "NOT within target"
    print(
        f"seed {args.seed}: final error {ex:+.3f} mm, {ey:+.3f} mm, {ep:+.4f} deg ({verdict}); "
        f"faults {run['faults'] or 'none'}; {d / 'run.png'}"
    )
    return 0


def cmd_check(args: argparse.Namespace) -> int:
    try:
        rep = json.loads(args.report.read_text())
    except (OSError, ValueError) as e:
        raise UsageError(f"campaign check: cannot read {args.report}: {e}") from None
    bad = report.check(rep, args.runs)
    if args.min_within is not None and rep.get("within_target", 0) < args.min_within:
        bad.append(f"within_target {rep.get('within_target')} < {args.min_within}")
    if args.max_collisions is not None and rep.get("collisions", 0) > args.max_collisions:
        bad.append(f"collisions {rep.get('collisions')} > {args.max_collisions}")
    for b in bad:
        print(f"campaign check: {args.report}: {b}", file=sys.stderr)
    if not bad:
        print(f"campaign check: {args.report}: {rep['within_target']}/{rep['runs']} within target, schema ok")
    return 1 if bad else 0


def cmd_bench(args: argparse.Namespace) -> int:
    prep = prepare(args.scenario, args.out, firmware_keys(args))
    jobs = args.jobs or jobs_default()
    t0 = time.monotonic()
    runs = run_seeds(prep, range(args.runs), (), jobs)
    wall = time.monotonic() - t0
    cycles = sum(int(r["cycles"]) for r in runs)
    print(f"bench-campaign: {len(runs)} runs of {prep.scenario.name} on {jobs} processes in {wall:.2f} s")
    print(f"runs_per_s {len(runs) / wall:.2f}")
    print(f"cycles_per_s {cycles / wall:.0f} (control cycles of firmware + plant, all processes)")
    print(f"projected_1000_runs_s {1000 * wall / len(runs):.1f}")
    return 0


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m campaign", description=__doc__)
    sub = ap.add_subparsers(dest="cmd", required=True)

    def common(p: argparse.ArgumentParser) -> None:
        p.add_argument(
            "--scenario", type=Path, default=DEFAULT_SCENARIO, help="scenario TOML (default paper.toml)"
        )
        p.add_argument("--out", type=Path, default=REPO / "build" / "campaign", help="output directory")
        p.add_argument("--jobs", type=int, default=None, help="processes (default: every core)")
        p.add_argument(
            "--without", action="append", default=[], metavar="EFFECT", help="switch an effect off"
        )
        p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="size of an effect")
        p.add_argument(
            "--fw",
            action="append",
            default=[],
            metavar="KEY=VALUE",
            help="a firmware configuration key over firmware/ovf-fw.conf's (e.g. hold_integral=1)",
        )
        p.add_argument(
            "--rig",
            action="store_true",
            help="fly the HIL rig's firmware configuration: its control rate and joint gains",
        )

    p = sub.add_parser("run", help="N seeded runs -> report.json and figures")
    common(p)
    p.add_argument("--runs", type=int, default=1000)
    p.add_argument("--first", type=int, default=0, help="first seed")
    p.add_argument("--quiet", action="store_true")
    p.add_argument("--no-figures", action="store_true")
    p.set_defaults(func=cmd_run)
    p = sub.add_parser("replay", help="one seed with its plots")
    common(p)
    p.add_argument("--seed", type=int, required=True)
    p.set_defaults(func=cmd_replay)
    p = sub.add_parser("check", help="check a report.json (schema, counts, optional criteria)")
    p.add_argument("report", type=Path)
    p.add_argument("--runs", type=int, required=True)
    p.add_argument("--min-within", type=int, default=None)
    p.add_argument("--max-collisions", type=int, default=None)
    p.set_defaults(func=cmd_check)
    p = sub.add_parser("bench", help="runs per second")
    common(p)
    p.add_argument("--runs", type=int, default=40)
    p.set_defaults(func=cmd_bench)
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    args = parser().parse_args(argv)
    for name in ("runs", "first", "seed", "jobs"):
        v = getattr(args, name, None)
        if v is not None and (v < 0 or (name in ("runs", "jobs") and v < 1)):
            print(
                f"campaign: --{name} must be {'>= 1' if name in ('runs', 'jobs') else '>= 0'}",
                file=sys.stderr,
            )
            return 2
    scen = getattr(args, "scenario", None)
    if scen is not None and not scen.is_file():
        print(f"campaign: scenario {scen} not found", file=sys.stderr)
        return 2
    try:
        rc: int = args.func(args)
        return rc
    except HostError as e:
        print(str(e), file=sys.stderr)
        return e.exit_status
