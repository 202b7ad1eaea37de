"""`host plan SCENARIO.toml -o traj.csv [--rate HZ] [--plot out.png]`: the OVF planner."""

from __future__ import annotations

import argparse
import math
import os
import time
from typing import Any

from host._shared import lib
from host.argtypes import whole_number
from host.commands.plot import figure_list
from host.errors import UsageError
from host.plan import config


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "plan",
        help="plan a collision-free grasping trajectory with the OVF method",
        description=(
            "Plan a collision-free trajectory of the gripper to the target pose with the modified OVF "
            "method (Rybus et al.), smooth and re-time it to the scenario's duration, simulate the "
            "free-floating system following it and write the CSV."
        ),
    )
    p.add_argument("scenario", help="scenario TOML file (see scenarios/paper.toml)")
    p.add_argument("-o", "--output", required=True, help="CSV file to write")
    p.add_argument(
        "--rate",
        type=float,
        default=config.DEFAULT_RATE_HZ,
        help=f"output rate in Hz (default: the firmware control rate, {config.DEFAULT_RATE_HZ:g})",
    )
    p.add_argument(
        "--plot",
        metavar="FILE",
        help="also draw the paper's figures (Figs. 2-5) into this file; the format follows the extension "
        "(.png, .pdf, .svg, ...)",
    )
    p.add_argument(
        "--figures",
        type=figure_list,
        metavar="N,N,...",
        help="with --plot: only these of Figs. 2,3,4,5, each into its own file at a single column's width "
        "(3.5 in; FILE's name with -figN)",
    )
    p.add_argument(
        "--dpi", type=whole_number(1), default=300, help="resolution of a raster --plot (default 300)"
    )
    p.add_argument(
        "--mode",
        choices=("auto", "kinematic", "dynamic"),
        help=(
            "planning loop: auto (default: the kinematic limit, then the dynamic loop of eqs. (21)-(22)-(4) "
            "as a last resort), kinematic or dynamic only"
        ),
    )
    p.add_argument(
        "--planner",
        choices=("auto", "ovf", "fallback"),
        default="auto",
        help=(
            "planner: auto (default: OVF first, the fallback RRT under zero momentum when OVF finds no "
            "collision-free path), ovf or fallback only"
        ),
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    # Imported here so `host --help` and other subcommands stay fast.
    from host import __version__
    from host.link import provenance
    from host.outputs import check_folder
    from host.plan import csvout, planner, report, scenario

    t0 = time.perf_counter()
    check_rate(args.rate)
    if args.figures and not args.plot:
        raise UsageError("--figures needs --plot FILE (the files are FILE's name with -figN)")
    if args.plot:
        check_plot_path(args.plot)
    s = scenario.load(args.scenario)
    check_samples(s.duration, args.rate, args.scenario)
    check_folder(args.output, "the trajectory")
    if args.plot:
        check_folder(args.plot, "the figure")
    try:
        result = planner.plan(s, rate=args.rate, mode=args.mode, planner=args.planner)
    except planner.PlanningError as exc:
        if args.plot and exc.best is not None:
            from host.plan import plot

            plot.draw_failure(s, exc.best, str(exc), args.plot)
        raise
    table = csvout.rows(result.flight.t, result.flight.reference, result.flight.q)
    csvout.write(args.output, table, provenance.of_scenario(args.scenario, __version__))
    plots: list[str] = []
    if args.plot:
        from host.plan import plot

        plots = [str(p) for p in plot.draw(result, args.plot, args.figures, args.dpi)]
    total = time.perf_counter() - t0
    print(report.summary(result, args.output, total, ", ".join(plots) or None))
    return 0


def check_rate(rate: float) -> None:
    """--rate: a finite rate the trajectory format can carry (1..TRAJ_MAX_RATE_HZ)."""
    if not (math.isfinite(rate) and 1.0 <= rate <= lib.TRAJ_MAX_RATE_HZ):
        raise UsageError(f"--rate {rate:g}: must be 1..{lib.TRAJ_MAX_RATE_HZ} Hz")


def check_samples(duration: float, rate: float, where: str) -> None:
    """duration x rate: at most TRAJ_MAX_SAMPLES, the most the firmware stores (and a bounded plan)."""
    n = duration * rate + 1.0
    if not n <= lib.TRAJ_MAX_SAMPLES:
        raise UsageError(
            f"{where}: trajectory.duration = {duration:g} s at {rate:g} Hz gives {n:.3g} samples; at most "
            f"{lib.TRAJ_MAX_SAMPLES} (the firmware's store): shorten the duration or lower --rate"
        )


def check_plot_path(path: str) -> None:
    """--plot: an extension matplotlib writes, checked before anything is planned or written."""
    from matplotlib.figure import Figure

    ext = os.path.splitext(path)[1].lower().lstrip(".")
    formats = Figure().canvas.get_supported_filetypes()
    if ext not in formats:
        raise UsageError(
            f"--plot {path}: unsupported format '.{ext}' (one of: .{', .'.join(sorted(formats))})"
        )
