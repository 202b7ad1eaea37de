"""The paper's figures of a plan (matplotlib Agg): XY plane (Fig. 2), x/y/psi (Figs. 3-4), joints (Fig. 5)."""

from __future__ import annotations

import math
import textwrap
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from host.dynamics import Rect
from host.errors import HostError
from host.plan import collision, ovf
from host.plan.planner import Plan
from host.plan.scenario import Obstacle, Scenario

if TYPE_CHECKING:
    from matplotlib.figure import Figure

Array = npt.NDArray[np.float64]


def _rect_corners(o: Obstacle) -> Array:
    c, s = math.cos(o.angle), math.sin(o.angle)
    hw, hh = o.width / 2.0, o.height / 2.0
    local = np.array([[-hw, -hh], [hw, -hh], [hw, hh], [-hw, hh], [-hw, -hh]])
    corners: Array = np.asarray(o.center) + local @ np.array([[c, s], [-s, c]])
    return corners


def joint_points(s: Scenario, q: Array) -> Array:
    """Chaser CoM, mounting point, joints 2-3 and gripper (5 x 2) at q."""
    from host._shared import ffi, lib

    qa = np.ascontiguousarray(q, dtype=np.float64)
    pts = np.empty(8, dtype=np.float64)
    lib.ffd_joint_positions(
        ovf.c_params(s), ffi.from_buffer("double[]", qa), ffi.from_buffer("double[]", pts)
    )
    return np.vstack((qa[:2], pts.reshape(4, 2)))


def _scene(ax: Any, s: Scenario) -> None:
    """Obstacles, their safe zones (half width of link 3 + margin) and the target pose."""
    zone = 0.5 * s.widths[2] + s.margin
    for i, o in enumerate(s.obstacles):
        c = _rect_corners(o)
        ax.fill(c[:, 0], c[:, 1], color="0.6", alpha=0.6, label="obstacle" if i == 0 else None)
        ax.annotate(f"[{i}]", o.center, ha="center", va="center", fontsize=7)
        if zone > 0.0:
            grown = Rect(o.center, o.width + 2 * zone, o.height + 2 * zone, o.angle)
            g = _rect_corners(grown)
            ax.plot(
                g[:, 0], g[:, 1], ":", color="0.4", lw=0.8, label="safe zone (approx.)" if i == 0 else None
            )
    tx, ty = s.target_position
    ax.plot([tx], [ty], "r*", ms=8, label="target $p_T$", zorder=6)
    ax.arrow(
        tx,
        ty,
        0.06 * math.cos(s.target_orientation),
        0.06 * math.sin(s.target_orientation),
        color="r",
        width=0.003,
    )


def _capsule(a: Array, b: Array, r: float) -> Array:
    """Outline of the capsule segment a-b +- r (closed polygon)."""
    ang = math.atan2(b[1] - a[1], b[0] - a[0])
    half = np.linspace(-math.pi / 2, math.pi / 2, 9)
    end_b = b + r * np.column_stack((np.cos(ang + half), np.sin(ang + half)))
    end_a = a + r * np.column_stack((np.cos(ang + math.pi + half), np.sin(ang + math.pi + half)))
    outline: Array = np.vstack((end_b, end_a, end_b[:1]))
    return outline


def _chaser(ax: Any, s: Scenario, q: Array, color: Any, label: str | None = None) -> None:
    """The chaser body at q: its rectangle (chaser.size) solid, else a dashed schematic square centred
    on its CoM with the mounting point on its edge (the scenario gives no size); its CoM marked."""
    if s.model().has_body:
        w, h = s.chaser_size
        style = "-"
    else:
        w = h = 2.0 * max(abs(s.mount[0]), abs(s.mount[1]), 1e-3)
        style = "--"
    c = _rect_corners(Rect((float(q[0]), float(q[1])), w, h, float(q[2])))
    ax.fill(c[:, 0], c[:, 1], color=color, alpha=0.05, lw=0, zorder=1)
    ax.plot(c[:, 0], c[:, 1], style, lw=0.7, color=color, label=label, zorder=1)
    ax.plot([q[0]], [q[1]], "+", ms=4, mew=0.8, color=color, zorder=1)


def _arm(ax: Any, s: Scenario, q: Array, color: Any, label: str | None = None) -> None:
    """The arm (links with their capsule width) and the chaser body at q."""
    pts = joint_points(s, q)
    ax.plot(pts[1:, 0], pts[1:, 1], "-o", ms=2.0, lw=1.0, color=color, label=label, zorder=3)
    ax.plot(pts[:2, 0], pts[:2, 1], ":", lw=0.6, color=color, zorder=3)
    for j, w in enumerate(s.widths):
        if w > 0.0:
            c = _capsule(pts[1 + j], pts[2 + j], 0.5 * w)
            ax.fill(c[:, 0], c[:, 1], color=color, alpha=0.18, lw=0, zorder=2)
    _chaser(ax, s, q, color)


def draw_failure(s: Scenario, best: ovf.Attempt, message: str, out: str | Path) -> None:
    """Writes the best attempt of a failed search: its gripper path and the arm where it stopped."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 6.5), dpi=100)
    _scene(ax, s)
    path = best.path
    ax.plot(path[:, 6], path[:, 7], color="C0", lw=1.2, label=f"best attempt ({best.setting.planner})")
    _arm(ax, s, path[0, :6], "0.5", "start")
    _arm(ax, s, path[-1, :6], "C3", "where it stopped")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("X [m]")
    ax.set_ylabel("Y [m]")
    ax.set_title("Planning failed: " + best.reason, fontsize=9)
    fig.text(0.01, 0.01, textwrap.fill(message, 150), fontsize=6)
    ax.legend(loc="best", fontsize=7)
    ax.grid(True, lw=0.3)
    _save(fig, plt, out)


def _save(fig: Any, plt: Any, out: str | Path) -> None:
    dest = Path(out)
    try:
        dest.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(dest)
    except OSError as exc:
        raise HostError(f"cannot write the plot {dest}: {exc.strerror or exc}") from None
    finally:
        plt.close(fig)


# The figures of a plan, after the paper's section 4.2, and their size alone: a single journal column
# (3.5 in wide), with the fonts and lines of STYLE legible at that size (7 pt text, 6 pt keys).
FIGURES = {
    2: "Fig. 2: gripper trajectory on the XY plane",
    3: "Fig. 3: gripper position X, Y",
    4: "Fig. 4: gripper and chaser orientation",
    5: "Fig. 5: angular positions of the joints",
}
COLUMN_IN = 3.5
SIZES = {2: (COLUMN_IN, 3.6), 3: (COLUMN_IN, 2.8), 4: (COLUMN_IN, 2.8), 5: (COLUMN_IN, 2.4)}
MIN_FONT_PT = 6.0
STYLE: dict[str, Any] = {
    "font.size": 7.0,
    "axes.titlesize": 7.0,
    "axes.labelsize": 7.0,
    "figure.titlesize": 7.5,
    "legend.fontsize": MIN_FONT_PT,
    "xtick.labelsize": MIN_FONT_PT,
    "ytick.labelsize": MIN_FONT_PT,
    "lines.linewidth": 1.0,
    "axes.linewidth": 0.6,
    "grid.linewidth": 0.3,
    "xtick.major.width": 0.6,
    "ytick.major.width": 0.6,
    "legend.handlelength": 1.6,
}
SNAPSHOTS = 7  # arm and chaser drawn at this many instants, coloured by time


def _xy(into: Any, p: Plan) -> None:
    """Fig. 2: scene, gripper reference, the raw planned path on top of it, arm and chaser snapshots
    coloured by time with their key."""
    import matplotlib

    s, f = p.scenario, p.flight
    ax = into.add_subplot()
    _scene(ax, s)
    ax.plot(f.reference[:, 0], f.reference[:, 1], color="C0", lw=2.2, alpha=0.45, zorder=4,
            label="reference")  # fmt: skip
    planned = p.attempt.path
    # the raw path above the reference, thin and dark, so both stay visible where they coincide
    ax.plot(planned[:, 6], planned[:, 7], "--", color="k", lw=0.7, zorder=5,
            label="raw OVF path" if p.attempt.setting.planner == "ovf" else "raw fallback path")  # fmt: skip
    cmap = matplotlib.colormaps["viridis"]
    t_f = float(f.t[-1]) if f.t[-1] > 0 else 1.0
    for idx in np.linspace(0, len(f.q) - 1, SNAPSHOTS).astype(int):
        _arm(ax, s, f.q[idx], cmap(float(f.t[idx]) / t_f))
    body = "chaser body" if s.model().has_body else "chaser (schematic)"
    ax.plot([], [], "-o", ms=2.0, color="0.3", label="arm at t (colour)")
    ax.plot([], [], "-" if s.model().has_body else "--", lw=0.7, color="0.3", label=body)
    key = matplotlib.cm.ScalarMappable(norm=matplotlib.colors.Normalize(0.0, t_f), cmap=cmap)
    bar = into.colorbar(key, ax=ax, location="bottom", shrink=0.9, aspect=40, pad=0.01)
    bar.set_label("t [s]: arm and chaser drawn at (colour key)")
    ax.set_aspect("equal", adjustable="box")
    ax.set(xlabel="X [m]", ylabel="Y [m]")
    lines = [f"{collision.KINDS[k]}: {f.clearances.value[k] * 1e3:.1f} mm" for k in s.model().active()]
    ax.text(0.02, 0.02, "min. clearance\n" + "\n".join(lines), transform=ax.transAxes,
            fontsize=MIN_FONT_PT, va="bottom",
            bbox={"boxstyle": "round", "fc": "white", "alpha": 0.8, "lw": 0.4})  # fmt: skip
    which = f"gamma set z = {p.attempt.z}" if p.attempt.setting.planner == "ovf" else "fallback planner"
    ax.set_title(f"{FIGURES[2]} ({which})")
    into.legend(loc="outside lower center", ncol=3, frameon=False, columnspacing=1.0)
    ax.grid(True)


def _series(into: Any, p: Plan, n: int) -> None:
    """Figs. 3-5: the time histories, one axes per quantity, stacked to fit a column."""
    s, f = p.scenario, p.flight
    ref = f.reference
    rows: list[tuple[Array, float | None, str, str]]
    if n == 3:
        rows = [
            (ref[:, 0], s.target_position[0], "X [m]", "reference"),
            (ref[:, 1], s.target_position[1], "Y [m]", "reference"),
        ]
    elif n == 4:
        rows = [
            (np.degrees(ref[:, 2]), math.degrees(s.target_orientation), "psi_g [deg]", "reference"),
            (np.degrees(f.q[:, 2]), None, "psi_ch [deg]", "simulation"),
        ]
    else:
        ax = into.add_subplot()
        for j in range(3):
            ax.plot(f.t, np.degrees(f.q[:, 3 + j]), label=f"theta{j + 1}")
        ax.set(xlabel="t [s]", ylabel="joint angle [deg]", title=f"{FIGURES[5]} (simulation)")
        ax.grid(True)
        ax.legend(ncol=3)
        return
    axes = into.subplots(len(rows), 1, sharex=True)
    for ax, (values, desired, label, what) in zip(axes, rows, strict=True):
        ax.plot(f.t, values, label=what)
        if desired is not None:
            ax.axhline(desired, color="r", ls="--", lw=0.8, label="desired")
        ax.set_ylabel(label)
        ax.grid(True)
        ax.legend(loc="best")
    axes[-1].set_xlabel("t [s]")
    axes[0].set_title(FIGURES[n])


def style() -> Any:
    """The context (matplotlib.rc_context) the figures are made and saved in: STYLE's fonts and lines."""
    import matplotlib

    rc: Any = STYLE  # (matplotlib types the keys as literals)
    return matplotlib.rc_context(rc)


def _draw(into: Any, n: int, p: Plan) -> None:
    if n == 2:
        _xy(into, p)
    else:
        _series(into, p, n)


def figure(n: int, p: Plan) -> Figure:
    """Fig. n alone, at a single column's width (made inside style())."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=SIZES[n], layout="constrained")
    _draw(fig, n, p)
    return fig


def sheet(p: Plan) -> Figure:
    """Figs. 2-5 on one page, two columns wide, each at its single-column size."""
    from matplotlib.figure import Figure

    top, bottom = max(SIZES[2][1], SIZES[3][1]), max(SIZES[4][1], SIZES[5][1])
    page = Figure(figsize=(2 * COLUMN_IN, top + bottom), layout="constrained")
    subs: Any = page.subfigures(2, 2, height_ratios=[top, bottom])
    for sub, n in zip(np.ravel(subs), FIGURES, strict=True):
        _draw(sub, n, p)
    return page


def output_paths(out: str | Path, figures: tuple[int, ...] | None) -> list[Path]:
    """One sheet, or (figures given) one file per figure beside it: plan-fig2.pdf, ..."""
    dest = Path(out)
    if not figures:
        return [dest]
    return [dest.with_name(f"{dest.stem}-fig{n}{dest.suffix}") for n in figures]


def draw(
    p: Plan, out: str | Path, figures: tuple[int, ...] | None = None, dpi: int | None = None
) -> list[Path]:
    """Writes the plan's figures (format by the extension, dpi for raster formats); the paths written."""
    paths = output_paths(out, figures)
    with style():
        figs = [figure(n, p) for n in figures] if figures else [sheet(p)]
        for fig, path in zip(figs, paths, strict=True):
            try:
                # cropped to what is drawn: never wider than the figure (a column for one figure)
                fig.savefig(path, dpi=dpi if dpi is not None else 300, bbox_inches="tight", pad_inches=0.02)
            except OSError as exc:
                raise HostError(f"cannot write the plot {path}: {exc.strerror or exc}") from None
    return paths
