"""The paper's figures of a plan (matplotlib Agg): XY plane (Fig. 2), x/y/psi (Figs. 3-4), joints (Fig. 5)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import numpy.typing as npt

from host.errors import HostError
from host.plan import ovf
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


def draw(p: Plan, out: str | Path) -> None:
    """Writes one PNG with the XY plane and the time histories of the plan."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s, f = p.scenario, p.flight
    fig = plt.figure(figsize=(16, 10), dpi=100)
    grid = fig.add_gridspec(3, 4)

    ax = fig.add_subplot(grid[:, :2])
    for i, o in enumerate(s.obstacles):
        c = _rect_corners(o)
        ax.fill(c[:, 0], c[:, 1], color="0.6", alpha=0.6, label="obstacle" if i == 0 else None)
    planned = p.attempt.path
    ax.plot(planned[:, 6], planned[:, 7], color="0.7", lw=0.8, label="OVF path (raw)")
    ax.plot(f.reference[:, 0], f.reference[:, 1], color="C0", lw=1.8, label="gripper reference")
    for k, idx in enumerate(np.linspace(0, len(f.q) - 1, 9).astype(int)):
        pts = joint_points(s, f.q[idx])
        shade = 0.25 + 0.6 * k / 8.0
        ax.plot(pts[1:, 0], pts[1:, 1], "-o", ms=2.5, lw=1.2, color=(shade, 0.3, 1.0 - shade))
        ax.plot(pts[:2, 0], pts[:2, 1], ":", lw=0.8, color=(shade, 0.3, 1.0 - shade))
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
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("X [m]")
    ax.set_ylabel("Y [m]")
    ax.set_title(f"Gripper trajectory on the XY plane (gamma set z = {p.attempt.z})")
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
    dest = Path(out)
    try:
        dest.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(dest)
    except OSError as exc:
        raise HostError(f"cannot write the plot {dest}: {exc.strerror or exc}") from None
    finally:
        plt.close(fig)
