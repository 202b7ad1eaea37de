"""The paper's figures of a plan (matplotlib Agg): XY plane (Fig. 2), x/y/psi (Figs. 3-4), joints (Fig. 5)."""

from __future__ import annotations

import math
import textwrap
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from host.dynamics import Rect
from host.errors import HostError
from host.plan import collision, ovf
from host.plan.planner import Plan
from host.plan.scenario import Obstacle, Scenario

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
    ax.plot([tx], [ty], "r*", ms=12, label="target $p_T$")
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


def _arm(ax: Any, s: Scenario, q: Array, color: Any, label: str | None = None) -> None:
    """The arm (links with their capsule width) and the chaser body at q."""
    pts = joint_points(s, q)
    ax.plot(pts[1:, 0], pts[1:, 1], "-o", ms=2.5, lw=1.2, color=color, label=label)
    ax.plot(pts[:2, 0], pts[:2, 1], ":", lw=0.8, color=color)
    for j, w in enumerate(s.widths):
        if w > 0.0:
            c = _capsule(pts[1 + j], pts[2 + j], 0.5 * w)
            ax.fill(c[:, 0], c[:, 1], color=color, alpha=0.18, lw=0)
    if s.model().has_body:
        body = Rect((float(q[0]), float(q[1])), s.chaser_size[0], s.chaser_size[1], float(q[2]))
        c = _rect_corners(body)
        ax.plot(c[:, 0], c[:, 1], "-", lw=0.8, color=color)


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


def draw(p: Plan, out: str | Path) -> None:
    """Writes one PNG with the XY plane and the time histories of the plan."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s, f = p.scenario, p.flight
    fig = plt.figure(figsize=(16, 10), dpi=100)
    grid = fig.add_gridspec(3, 4)

    ax = fig.add_subplot(grid[:, :2])
    _scene(ax, s)
    planned = p.attempt.path
    ax.plot(
        planned[:, 6],
        planned[:, 7],
        "--",
        color="0.35",
        lw=1.0,
        label=f"planned path (raw, {p.attempt.setting.planner})",
    )
    ax.plot(f.reference[:, 0], f.reference[:, 1], color="C0", lw=1.8, label="gripper reference")
    cmap = matplotlib.colormaps["viridis"]
    t_f = float(f.t[-1]) if f.t[-1] > 0 else 1.0
    for idx in np.linspace(0, len(f.q) - 1, 9).astype(int):
        _arm(ax, s, f.q[idx], cmap(float(f.t[idx]) / t_f))
    key = matplotlib.cm.ScalarMappable(norm=matplotlib.colors.Normalize(0.0, t_f), cmap=cmap)
    fig.colorbar(key, ax=ax, fraction=0.04, pad=0.02, label="t [s] (arm and chaser drawn at)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("X [m]")
    ax.set_ylabel("Y [m]")
    model = s.model()
    key_lines = [
        f"{collision.KINDS[k]}: {f.clearances.value[k] * 1e3:.1f} mm ({f.clearances.where(k)})"
        for k in model.active()
    ]
    ax.text(
        0.02,
        0.02,
        "clearance (simulated reference)\n" + "\n".join(key_lines),
        transform=ax.transAxes,
        fontsize=7,
        va="bottom",
        bbox={"boxstyle": "round", "fc": "white", "alpha": 0.8, "lw": 0.5},
    )
    which = f"gamma set z = {p.attempt.z}" if p.attempt.setting.planner == "ovf" else "fallback planner"
    ax.set_title(f"Gripper trajectory on the XY plane ({which})")
    ax.legend(loc="best", fontsize=8)
    ax.grid(True, lw=0.3)

    poses = f.reference
    panels = [
        (grid[0, 2], poses[:, 0], s.target_position[0], "gripper X [m]", "Gripper position X (Fig. 3)"),
        (grid[0, 3], poses[:, 1], s.target_position[1], "gripper Y [m]", "Gripper position Y (Fig. 3)"),
        (
            grid[1, 2],
            np.degrees(poses[:, 2]),
            math.degrees(s.target_orientation),
            "psi_g [deg]",
            "Gripper orientation (Fig. 4 left)",
        ),
        (grid[1, 3], np.degrees(f.q[:, 2]), None, "psi_ch [deg]", "Chaser orientation (Fig. 4 right)"),
    ]
    for cell, values, desired, label, title in panels:
        a = fig.add_subplot(cell)
        a.plot(f.t, values, label="reference" if desired is not None else "simulation")
        if desired is not None:
            a.axhline(desired, color="r", ls="--", lw=0.8, label="desired")
        a.set_xlabel("t [s]")
        a.set_ylabel(label)
        a.set_title(title, fontsize=9)
        a.grid(True, lw=0.3)
        a.legend(fontsize=7)
    a = fig.add_subplot(grid[2, 2:])
    for j in range(3):
        a.plot(f.t, np.degrees(f.q[:, 3 + j]), label=f"theta{j + 1}")
    a.set_xlabel("t [s]")
    a.set_ylabel("joint angle [deg]")
    a.set_title("Angular positions of the joints, simulation of the reference (Fig. 5)", fontsize=9)
    a.grid(True, lw=0.3)
    a.legend(fontsize=7)

    fig.tight_layout()
    _save(fig, plt, out)
