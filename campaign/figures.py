"""Campaign figures: final-error CDFs against the paper's experiments, worst paths, sensitivity, a replay."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from campaign.report import AXES, TARGET, final_error
from campaign.runner import Run
from hil.report.criteria import PAPER_TABLE2

Array = npt.NDArray[np.float64]

LABELS = {"x_mm": "|X - X_T| [mm]", "y_mm": "|Y - Y_T| [mm]", "psi_deg": "|psi - psi_T| [deg]"}
PAPER_KEY = {"x_mm": ("x_m", 1e3), "y_mm": ("y_m", 1e3), "psi_deg": ("psi_deg", 1.0)}


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def read_path(path_csv: Path) -> dict[str, Array]:
    with path_csv.open() as f:
        names = f.readline().strip().split(",")
    data = np.loadtxt(path_csv, delimiter=",", skiprows=1, ndmin=2)
    return {n: data[:, i] for i, n in enumerate(names)}


def cdf(runs: list[Run], out: Path, title: str) -> None:
    """Empirical CDF of each final error, with the capture tolerance and the paper's experiments."""
    plt = _plt()
    fig, axs = plt.subplots(1, 3, figsize=(13, 3.8))
    errs = np.array([[abs(v) for v in final_error(r)] for r in runs])
    tol = {"x_mm": 1e3 * TARGET["x_m"], "y_mm": 1e3 * TARGET["y_m"], "psi_deg": TARGET["psi_deg"]}
    for k, axis in enumerate(AXES):
        ax = axs[k]
        v = np.sort(errs[:, k])
        ax.step(v, np.arange(1, len(v) + 1) / len(v), where="post", label=f"campaign ({len(v)} runs)")
        key, scale = PAPER_KEY[axis]
        paper = PAPER_TABLE2[key]
        for what, style in (("min", ":"), ("avg", "--"), ("max", "-.")):
            ax.axvline(
                scale * paper[what], color="tab:red", ls=style, lw=1, label=f"paper experiments {what}"
            )
        ax.axvline(0.5 * scale * paper["avg"], color="tab:purple", lw=1, label="half the paper's average")
        ax.axvline(tol[axis], color="k", lw=1.2, label="capture tolerance")
        ax.set_xscale("log")
        ax.set_xlabel(LABELS[axis])
        ax.set_ylim(0, 1.01)
        ax.grid(True, which="both", alpha=0.3)
    axs[0].set_ylabel("fraction of runs")
    axs[2].legend(fontsize=7, loc="lower right")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def _obstacles(ax: Any, obstacles: tuple[tuple[float, float, float, float, float], ...]) -> None:
    from matplotlib.patches import Polygon

    for cx, cy, w, h, a in obstacles:
        c, s = math.cos(a), math.sin(a)
        corners = [
            (cx + c * dx - s * dy, cy + s * dx + c * dy)
            for dx, dy in ((-w / 2, -h / 2), (w / 2, -h / 2), (w / 2, h / 2), (-w / 2, h / 2))
        ]
        ax.add_patch(Polygon(corners, closed=True, color="0.6", alpha=0.7))


def worst_paths(
    paths: list[tuple[Run, dict[str, Array]]],
    target: tuple[float, float, float],
    obstacles: tuple[tuple[float, float, float, float, float], ...],
    out: Path,
) -> None:
    """The true gripper paths of the worst runs over the reference, and their final approach."""
    plt = _plt()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(12, 5))
    _obstacles(a1, obstacles)
    for i, (run, p) in enumerate(paths):
        ex, ey, ep = final_error(run)
        lab = f"seed {run['seed']}: {ex:+.2f} mm, {ey:+.2f} mm, {ep:+.3f} deg" + (
            f" [{', '.join(run['faults'])}]" if run["faults"] else ""
        )
        if i == 0:
            a1.plot(p["x_ref"], p["y_ref"], "k--", lw=1, label="reference")
        a1.plot(p["x"], p["y"], lw=1, label=lab)
        a2.plot(1e3 * (p["x"] - target[0]), 1e3 * (p["y"] - target[1]), lw=1)
    a1.plot(target[0], target[1], "k+", ms=12)
    a1.set_aspect("equal")
    a1.set_xlabel("x [m]")
    a1.set_ylabel("y [m]")
    a1.legend(fontsize=7)
    a1.set_title("true gripper paths of the worst runs")
    a2.add_patch(plt.Rectangle((-2, -2), 4, 4, fill=False, color="k", lw=1))
    a2.set_xlim(-8, 8)
    a2.set_ylim(-8, 8)
    a2.set_aspect("equal")
    a2.set_xlabel("x - X_T [mm]")
    a2.set_ylabel("y - Y_T [mm]")
    a2.set_title("final approach (square: capture tolerance)")
    a2.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def sensitivity_chart(sens: dict[str, dict[str, float]], out: Path, top: int = 14) -> None:
    """r^2 of each drawn value with each final error: which error of the truth explains the final error."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 0.35 * top + 1.5))
    if sens:
        names = sorted(sens, key=lambda n: max(v * v for v in sens[n].values()), reverse=True)[:top][::-1]
        y = np.arange(len(names))
        for k, axis in enumerate(AXES):
            ax.barh(y + (k - 1) * 0.27, [sens[n][axis] ** 2 for n in names], height=0.27, label=LABELS[axis])
        ax.set_yticks(y)
        ax.set_yticklabels(names, fontsize=8)
        ax.legend(fontsize=8)
    ax.set_xlabel("share of the final error's variance explained (r^2)")
    ax.set_xlim(0, 1)
    ax.grid(True, axis="x", alpha=0.3)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def replay(
    run: Run,
    p: dict[str, Array],
    target: tuple[float, float, float],
    obstacles: tuple[tuple[float, float, float, float, float], ...],
    out: Path,
) -> None:
    """One run: the arm and the gripper path, the true tracking error and the torques over time."""
    plt = _plt()
    fig, axs = plt.subplots(1, 3, figsize=(15, 4.5))
    a = axs[0]
    _obstacles(a, obstacles)
    a.plot(p["x_ref"], p["y_ref"], "k--", lw=1, label="reference")
    a.plot(p["x"], p["y"], lw=1.2, label="true gripper")
    a.plot(p["x_seen"], p["y_seen"], lw=0.8, alpha=0.7, label="firmware's estimate")
    for i in np.linspace(0, len(p["t"]) - 1, 6).astype(int):
        xs = [p["x_ch"][i], p["j1x"][i], p["j2x"][i], p["j3x"][i], p["x"][i]]
        ys = [p["y_ch"][i], p["j1y"][i], p["j2y"][i], p["j3y"][i], p["y"][i]]
        a.plot(xs, ys, "o-", color="0.4", lw=1, ms=2)
    a.plot(target[0], target[1], "k+", ms=12)
    a.set_aspect("equal")
    a.legend(fontsize=7)
    ex, ey, ep = final_error(run)
    a.set_title(f"seed {run['seed']}: final {ex:+.2f} mm, {ey:+.2f} mm, {ep:+.3f} deg", fontsize=9)
    b = axs[1]
    b.plot(p["t"], 1e3 * (p["x"] - p["x_ref"]), label="x true - ref [mm]")
    b.plot(p["t"], 1e3 * (p["y"] - p["y_ref"]), label="y true - ref [mm]")
    b.plot(p["t"], np.degrees(p["psi"] - p["psi_ref"]) * 10, label="psi true - ref [0.1 deg]")
    b.set_xlabel("t since start [s]")
    b.grid(True, alpha=0.3)
    b.legend(fontsize=7)
    c = axs[2]
    for j in range(3):
        c.plot(p["t"], p[f"torque{j + 1}"], label=f"tau{j + 1} [N m]")
    c.set_xlabel("t since start [s]")
    c.grid(True, alpha=0.3)
    c.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
