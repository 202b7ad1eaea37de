"""`host plot run.csv [...]`: runs vs the reference like the paper's Figs. 2-5, final errors as Table 2."""

from __future__ import annotations

import argparse
import csv
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from host.argtypes import whole_number
from host.errors import HostError, UsageError
from host.outputs import check_folder

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from host.plan.scenario import Scenario

Array = npt.NDArray[np.float64]

# The figures of the paper this command draws (section 4.3) and the formats matplotlib writes by extension.
FIGURES = {
    2: "Fig. 2: gripper trajectory on the XY plane",
    3: "Fig. 3: gripper position, X (left) and Y (right)",
    4: "Fig. 4: gripper orientation (left) and chaser orientation (right)",
    5: "Fig. 5: angular positions of the manipulator joints",
}
FORMATS = (".png", ".pdf", ".svg")
# The telemetry columns read, by the firmware's own names (firmware/telemetry.c, docs/firmware.md).
COLUMNS = (
    "t", "state", "x_ref", "y_ref", "psi_ref", "x_g", "y_g", "psi_g",
    "x_ch", "y_ch", "psi_ch", "theta1", "theta2", "theta3",
)  # fmt: skip
REFERENCE_COLUMNS = ("t", "x", "y", "psi", "theta1", "theta2", "theta3", "x_ch", "y_ch", "psi_ch")

DESCRIPTION = """\
Plot one or more runs of the firmware (`host log` CSVs) against the reference, like the paper's
Figs. 2-5, and print their final gripper errors like Table 2: one column per run, then the minimum,
maximum and average over the runs. Only the rows the firmware logged while RUNNING (tracking the
trajectory) are used: the enabling, holding and stopping rows around a run are left out, and the final
error is the one at the end of the trajectory.

Runs are overlaid, one colour each. --scenario draws the scenario's obstacles, target, and the arm with
the chaser body at the start and at the end of the first run, and gives the desired pose of Table 2.
The output format follows the extension of -o: .png (raster, --dpi), .pdf or .svg (vector)."""

EPILOG = """\
examples:
  host plot run.csv --reference traj.csv --scenario scenarios/paper.toml -o run.png
  host plot run1.csv run2.csv run3.csv --scenario scenarios/paper.toml -o runs.pdf
  host plot run.csv --figures 2,3 -o run.svg      # writes run-fig2.svg and run-fig3.svg"""


def register(sub: Any) -> None:
    p = sub.add_parser(
        "plot",
        help="plot runs against the reference (paper Figs. 2-5) and print their final errors (Table 2)",
        description=DESCRIPTION,
        epilog=EPILOG,
    )
    p.add_argument("logs", nargs="+", type=Path, metavar="LOG", help="telemetry CSV(s) of `host log`")
    p.add_argument(
        "--reference",
        type=Path,
        help="the uploaded trajectory CSV of `host plan` (simulated joints and chaser)",
    )
    p.add_argument("--scenario", type=Path, help="the scenario TOML the trajectory was planned for")
    p.add_argument(
        "-o",
        "--output",
        type=Path,
        help="figure file, .png, .pdf or .svg (default: the first log's name with .png)",
    )
    p.add_argument(
        "--figures",
        type=figure_list,
        metavar="N,N,...",
        help="write only these of Figs. 2,3,4,5, each into its own file (OUTPUT's name with -figN)",
    )
    p.add_argument(
        "--dpi", type=whole_number(0, inclusive=False), default=150, help="resolution of a PNG (default 150)"
    )
    p.add_argument(
        "--target",
        type=float,
        nargs=3,
        metavar=("X", "Y", "PSI_DEG"),
        help="desired gripper pose p_T (m), psi_T (deg); default: the scenario's, else the final reference",
    )
    p.set_defaults(func=run)


def figure_list(text: str) -> tuple[int, ...]:
    try:
        nums = tuple(sorted({int(v) for v in text.split(",")}))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected figure numbers like 2,3,4,5, got {text!r}") from None
    bad = [n for n in nums if n not in FIGURES]
    if bad:
        raise argparse.ArgumentTypeError(f"no Fig. {bad[0]}: the figures are {', '.join(map(str, FIGURES))}")
    return nums


def read_table(path: Path, wanted: tuple[str, ...]) -> dict[str, Array]:
    """The wanted columns of a CSV by header name (its "# key: value" lines skipped); a missing
    column, short row or bad number is named."""
    try:
        with path.open(newline="", encoding="utf-8") as f:
            rows = list(csv.reader(f))
    except OSError as exc:
        raise UsageError(f"cannot read {path}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise UsageError(f"{path}: not a text CSV") from None
    except csv.Error as exc:
        raise UsageError(f"{path}: not a CSV ({exc})") from None
    if len(rows) < 2:
        raise UsageError(f"{path}: no samples below the header")
    header = [h.strip() for h in rows[0]]
    missing = [c for c in wanted if c not in header]
    if missing:
        raise UsageError(f"{path}: no column {', '.join(missing)} in its header (expected a `host log` CSV)")
    idx = [header.index(c) for c in wanted]
    data = np.empty((len(rows) - 1, len(wanted)))
    n = 0
    for line, r in enumerate(rows[1:], 2):
        if not r or r[0].startswith("#"):  # provenance lines ("# key: value") below the column line
            continue
        if len(r) != len(header):
            raise UsageError(f"{path}:{line}: {len(r)} fields, the header has {len(header)}")
        try:
            data[n] = [float(r[i]) for i in idx]
        except ValueError:
            raise UsageError(f"{path}:{line}: not a number in a column of {', '.join(wanted)}") from None
        n += 1
    return {c: data[:n, k] for k, c in enumerate(wanted)}


@dataclass(frozen=True)
class Run:
    """The RUNNING rows of one log (time from the trajectory's first sample)."""

    path: Path
    cols: dict[str, Array]

    @property
    def t(self) -> Array:
        t: Array = self.cols["t"] - self.cols["t"][0]
        return t


def load_run(path: Path) -> Run:
    from host._shared import lib

    table = read_table(path, COLUMNS)
    running = table["state"] == lib.FW_STATE_RUNNING
    if not running.any():
        from host.link.framing import state_name

        seen = ", ".join(dict.fromkeys(state_name(int(v)) for v in table["state"]))
        raise UsageError(
            f"{path}: no row logged while running (states in the log: {seen}): nothing was tracked"
        )
    return Run(path, {k: v[running] for k, v in table.items()})


@dataclass(frozen=True)
class Table2:
    """Final gripper errors (absolute values): X, Y in mm, orientation in deg, reference and per run."""

    desired: tuple[float, float, float]
    reference: tuple[float, float, float]
    runs: list[tuple[float, float, float]]

    def lines(self, labels: list[str], what: str) -> list[str]:
        cols = ["Reference", *labels, "Min", "Max", "Average"]
        w = max(10, *(len(c) + 2 for c in cols))
        out = [
            f"Table 2: gripper final positioning errors (absolute values) vs {what}",
            f"{'Parameter':<13}{'Unit':<6}" + "".join(f"{c:>{w}}" for c in cols),
        ]
        for k, (name, unit, fmt) in enumerate(
            (("Position X", "mm", ".3f"), ("Position Y", "mm", ".3f"), ("Orientation", "deg", ".4f"))
        ):
            per_run = [r[k] for r in self.runs]
            vals = [self.reference[k], *per_run, min(per_run), max(per_run), sum(per_run) / len(per_run)]
            out.append(f"{name:<13}{unit:<6}" + "".join(f"{v:>{w}{fmt}}" for v in vals))
        return out


def final_errors(
    pose: tuple[float, float, float], desired: tuple[float, float, float]
) -> tuple[float, float, float]:
    from host.dynamics import wrap_angle

    return (
        abs(pose[0] - desired[0]) * 1e3,
        abs(pose[1] - desired[1]) * 1e3,
        abs(math.degrees(float(wrap_angle(pose[2] - desired[2])))),
    )


def table2(runs: list[Run], ref: dict[str, Array] | None, desired: tuple[float, float, float]) -> Table2:
    """Errors at the end of the trajectory: the last RUNNING row of each run; the reference's last sample."""
    if ref is not None:
        r_end = (float(ref["x"][-1]), float(ref["y"][-1]), float(ref["psi"][-1]))
    else:
        c = runs[0].cols
        r_end = (float(c["x_ref"][-1]), float(c["y_ref"][-1]), float(c["psi_ref"][-1]))
    per_run = [
        final_errors(
            (float(r.cols["x_g"][-1]), float(r.cols["y_g"][-1]), float(r.cols["psi_g"][-1])), desired
        )
        for r in runs
    ]
    return Table2(desired, final_errors(r_end, desired), per_run)


def _rect(ax: Any, center: tuple[float, float], w: float, h: float, angle: float, **kw: Any) -> None:
    c, s = math.cos(angle), math.sin(angle)
    local = np.array([[-w, -h], [w, -h], [w, h], [-w, h]]) / 2.0
    pts = np.asarray(center) + local @ np.array([[c, s], [-s, c]])
    ax.fill(pts[:, 0], pts[:, 1], **kw)


def draw_robot(ax: Any, s: Scenario, q: Array, color: Any, label: str | None) -> None:
    """The chaser body (its rectangle if the scenario gives one, else its CoM) and the arm at q (eq. 7)."""
    from host import dynamics

    size = getattr(s, "chaser_size", (0.0, 0.0))
    if size[0] > 0.0 and size[1] > 0.0:
        _rect(ax, (float(q[0]), float(q[1])), size[0], size[1], float(q[2]), fill=False, ec=color, lw=1.0)
    pts = np.vstack((q[:2], dynamics.joint_positions(s.params(), q)))
    ax.plot(pts[:, 0], pts[:, 1], "-o", color=color, ms=3, lw=1.4, label=label)
    ax.plot([q[0]], [q[1]], "s", color=color, ms=5)


def q_of(run: Run, i: int) -> Array:
    c = run.cols
    return np.array([c[k][i] for k in ("x_ch", "y_ch", "psi_ch", "theta1", "theta2", "theta3")])


@dataclass(frozen=True)
class Plot:
    """What every figure draws from: the runs, the simulated reference, the scenario, the desired pose."""

    runs: list[Run]
    ref: dict[str, Array] | None
    scenario: Scenario | None
    desired: tuple[float, float, float]

    @property
    def styles(self) -> list[tuple[str, str]]:
        return [(f"C{i % 10}", f"run {i + 1}") for i in range(len(self.runs))]


def draw(into: Any, n: int, p: Plot) -> None:
    """Draws the paper's Fig. n into a matplotlib Figure or SubFigure."""
    first, desired = p.runs[0], p.desired
    if n == 2:
        ax = into.add_subplot()
        if p.scenario is not None:
            for i, o in enumerate(p.scenario.obstacles):
                _rect(ax, o.center, o.width, o.height, o.angle, color="0.6", alpha=0.6,
                      label="obstacle" if i == 0 else None)  # fmt: skip
            draw_robot(ax, p.scenario, q_of(first, 0), "0.55", "arm and chaser, start")
            draw_robot(ax, p.scenario, q_of(first, -1), "0.15", "arm and chaser, end (run 1)")
        ax.plot(first.cols["x_ref"], first.cols["y_ref"], "k--", lw=1.2, label="reference")
        for r, (c, lab) in zip(p.runs, p.styles, strict=True):
            ax.plot(r.cols["x_g"], r.cols["y_g"], color=c, lw=1.0, label=lab)
        ax.plot([desired[0]], [desired[1]], "r+", ms=14, mew=2, label="desired")
        tip = (desired[0] + 0.08 * math.cos(desired[2]), desired[1] + 0.08 * math.sin(desired[2]))
        ax.annotate("", xy=tip, xytext=desired[:2], arrowprops={"arrowstyle": "->", "color": "r"})
        ax.set(xlabel="X [m]", ylabel="Y [m]", aspect="equal")
        ax.legend(fontsize=7)
    elif n == 3:
        for k, name in enumerate(("X", "Y")):
            ax = into.add_subplot(1, 2, k + 1)
            key = name.lower()
            ax.plot(first.t, first.cols[f"{key}_ref"], "k--", lw=1.2, label="reference")
            for r, (c, lab) in zip(p.runs, p.styles, strict=True):
                ax.plot(r.t, r.cols[f"{key}_g"], color=c, lw=1.0, label=lab)
            ax.axhline(desired[k], color="r", lw=0.8, label="desired")
            ax.set(xlabel="t [s]", ylabel=f"{name} [m]")
            ax.legend(fontsize=7)
    elif n == 4:
        ax = into.add_subplot(1, 2, 1)
        ax.plot(first.t, np.degrees(first.cols["psi_ref"]), "k--", lw=1.2, label="reference")
        for r, (c, lab) in zip(p.runs, p.styles, strict=True):
            ax.plot(r.t, np.degrees(r.cols["psi_g"]), color=c, lw=1.0, label=lab)
        ax.axhline(math.degrees(desired[2]), color="r", lw=0.8, label="desired")
        ax.set(xlabel="t [s]", ylabel="psi_g [deg]")
        ax.legend(fontsize=7)
        ax = into.add_subplot(1, 2, 2)
        if p.ref is not None:
            ax.plot(p.ref["t"], np.degrees(p.ref["psi_ch"]), "k--", lw=1.2, label="reference (simulation)")
        for r, (c, lab) in zip(p.runs, p.styles, strict=True):
            ax.plot(r.t, np.degrees(r.cols["psi_ch"]), color=c, lw=1.0, label=lab)
        ax.set(xlabel="t [s]", ylabel="psi_ch [deg]")
        ax.legend(fontsize=7)
    else:
        for j in (1, 2, 3):
            ax = into.add_subplot(1, 3, j)
            if p.ref is not None:
                ax.plot(p.ref["t"], np.degrees(p.ref[f"theta{j}"]), "k--", lw=1.2, label="simulation")
            for r, (c, lab) in zip(p.runs, p.styles, strict=True):
                ax.plot(r.t, np.degrees(r.cols[f"theta{j}"]), color=c, lw=1.0, label=lab)
            ax.set(xlabel="t [s]", ylabel=f"theta{j} [deg]")
            ax.legend(fontsize=7)
    into.suptitle(FIGURES[n])


# Size of each figure alone (inches); on the one-page sheet they keep these proportions.
SIZES = {2: (6.5, 5.5), 3: (11.0, 4.2), 4: (11.0, 4.2), 5: (12.0, 4.0)}


def figure(n: int, p: Plot) -> Figure:
    """Fig. n alone."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=SIZES[n], layout="constrained")
    draw(fig, n, p)
    return fig


def sheet(p: Plot) -> Figure:
    """Figs. 2-5 on one page."""
    from matplotlib.figure import Figure

    heights = [SIZES[n][1] for n in FIGURES]
    page = Figure(figsize=(12.0, sum(heights)), layout="constrained")
    subs: Any = page.subfigures(len(FIGURES), 1, height_ratios=heights)
    for sub, n in zip(np.atleast_1d(subs), FIGURES, strict=True):
        draw(sub, n, p)
    return page


def output_paths(out: Path, which: tuple[int, ...] | None) -> list[Path]:
    """One sheet with every figure, or (with --figures) one file per figure beside it."""
    if which is None:
        return [out]
    return [out.with_name(f"{out.stem}-fig{n}{out.suffix}") for n in which]


def run(args: argparse.Namespace) -> int:
    out: Path = args.output or args.logs[0].with_suffix(".png")
    if out.suffix.lower() not in FORMATS:
        raise UsageError(f"cannot write {out}: the format follows the extension, one of {', '.join(FORMATS)}")
    check_folder(out, "the figure")
    scenario = None
    if args.scenario is not None:
        from host.plan import scenario as scenario_mod

        scenario = scenario_mod.load(args.scenario)
    runs = [load_run(p) for p in args.logs]
    ref = read_table(args.reference, REFERENCE_COLUMNS) if args.reference else None
    if args.target is not None:
        desired = (args.target[0], args.target[1], math.radians(args.target[2]))
        what = "the given target"
    elif scenario is not None:
        desired = (*scenario.target_position, scenario.target_orientation)
        what = f"the target of {args.scenario}"
    else:
        c = runs[0].cols
        desired = (float(c["x_ref"][-1]), float(c["y_ref"][-1]), float(c["psi_ref"][-1]))
        what = "the final reference (no --scenario or --target)"
    p = Plot(runs, ref, scenario, desired)
    paths = output_paths(out, args.figures)
    figs = [figure(n, p) for n in args.figures] if args.figures else [sheet(p)]
    for fig, path in zip(figs, paths, strict=True):
        try:
            fig.savefig(path, dpi=args.dpi)
        except OSError as exc:
            raise HostError(f"cannot write {path}: {exc.strerror or exc}") from None
    t2 = table2(runs, ref, desired)
    for line in t2.lines([f"Run {i + 1}" for i in range(len(runs))], what):
        print(line)
    for i, r in enumerate(runs):
        print(f"  Run {i + 1}: {r.path}{provenance_note(r.path)}")
    for warning in provenance_warnings(runs, args.reference, args.scenario):
        print(f"host plot: warning: {warning}", file=sys.stderr)
    print(f"figures written to {', '.join(map(str, paths))}")
    return 0


def provenance_note(log: Path) -> str:
    """ " (scenario ..., trajectory ...)" from a run log's provenance lines, "" without them."""
    from host.link import provenance

    head = provenance.of_file(log)
    parts = [f"scenario {head['scenario']}"] if head.get("scenario") else []
    if head.get("traj_sha"):
        parts.append(f"trajectory {head['traj_sha'][:16]}")
    return f" ({', '.join(parts)})" if parts else ""


def provenance_warnings(runs: list[Run], reference: Path | None, scenario: Path | None) -> list[str]:
    """Where a run log's provenance lines say it flew another trajectory than --reference, or was
    planned from another scenario file than --scenario (by SHA-256)."""
    import hashlib

    from host.link import provenance, trajcsv

    ref_sha = sc_sha = ""
    if reference is not None:
        try:
            table = trajcsv.read_csv(reference)
            ref_sha = trajcsv.encode_image(table, trajcsv.sample_rate(table, reference))[32:64].hex()
        except UsageError:
            ref_sha = ""  # not an uploadable trajectory: nothing to compare
    if scenario is not None:
        sc_sha = hashlib.sha256(scenario.read_bytes()).hexdigest()
    out = []
    for i, r in enumerate(runs):
        head = provenance.of_file(r.path)
        if ref_sha and head.get("traj_sha") and head["traj_sha"] != ref_sha:
            out.append(
                f"run {i + 1} flew trajectory {head['traj_sha'][:16]}..., not {reference} ({ref_sha[:16]}...)"
            )
        if sc_sha and head.get("scenario_sha") and head["scenario_sha"] != sc_sha:
            out.append(
                f"run {i + 1} was planned from another scenario file than {scenario} ({head['scenario']})"
            )
    return out
