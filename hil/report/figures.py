"""The report's figures: paths.png (every run's gripper path), `host plot` of the nominal runs (Figs. 2-5)."""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from hil.paths import SCENARIO
from hil.report.runfiles import Array, shown
from host import cli
from host.plan.scenario import Scenario

FIGURES = "figures"  # out/FIGURES: `host plot` of the nominal runs (Figs. 2-5 of the paper)
FIGURE_DPI = "100"


def plot(out: Path, ref: Array, runs: list[dict[str, Any]], sc: Scenario) -> None:
    """Every run's gripper path (report.json path_xy) over the reference, the obstacles and the target."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    fig, ax = plt.subplots(figsize=(7, 6))
    for o in sc.obstacles:
        corner = (o.center[0] - o.width / 2, o.center[1] - o.height / 2)
        angle = math.degrees(o.angle)
        ax.add_patch(
            Rectangle(
                corner, o.width, o.height, angle=angle, rotation_point="center", color="0.6", label="obstacle"
            )
        )
    ax.plot(ref[:, 1], ref[:, 2], "k--", lw=2, label="reference (host plan)")
    for r in runs:
        m = r.get("metrics", {})
        if "path_xy" not in m:
            continue
        xy = np.array(m["path_xy"])
        ax.plot(xy[:, 0], xy[:, 1], "-" if r["feedforward"] else ":", lw=1, label=f"{r['name']}")
    ax.plot([sc.target_position[0]], [sc.target_position[1]], "r+", ms=14, mew=2, label="target")
    ax.set_xlabel("X [m]")
    ax.set_ylabel("Y [m]")
    ax.set_title("Gripper trajectory on the XY plane (HIL, cf. Fig. 2)")
    ax.set_aspect("equal")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)


def host_figures(out: Path, runs: list[dict[str, Any]]) -> dict[str, Any]:
    """Figs. 2-5 of the paper with every given run overlaid (`host plot --scenario`), one file each."""
    logs = [out / "runs" / r["name"] / "telemetry.csv" for r in runs]
    logs = [p for p in logs if p.is_file()]
    if not logs:
        return {"runs": [], "paths": [], "error": "no run log to plot"}
    fig_dir = out / FIGURES
    fig_dir.mkdir(parents=True, exist_ok=True)
    for old in fig_dir.glob("nominal*"):
        old.unlink()
    dst = fig_dir / "nominal.png"
    print(
        f"hil report: `host plot` of {len(logs)} nominal run logs (Figs. 2-5); its Table 2 is the firmware's "
        "view (the gripper pose it logged from the camera and the encoders, at its last RUNNING row), not "
        "the simulated truth",
        flush=True,
    )
    argv = ["plot", *map(str, logs), "--reference", str(out / "traj.csv"), "--scenario", str(SCENARIO)]
    rc = cli.main([*argv, "--figures", "2,3,4,5", "--dpi", FIGURE_DPI, "-o", str(dst)])
    paths = sorted(fig_dir.glob("nominal-fig*.png"))
    res: dict[str, Any] = {"runs": [p.parent.name for p in logs], "paths": [shown(p) for p in paths]}
    if rc != 0 or not paths:
        res["error"] = f"host plot exited with {rc}"
    return res


def figures(
    out: Path, ref: Array, runs: list[dict[str, Any]], sc: Scenario, nominal: list[dict[str, Any]]
) -> dict[str, Any]:
    """paths.png (every run's gripper path) and `host plot` of the nominal runs: illustrations, whose
    failure is reported, not fatal."""
    res: dict[str, Any] = {"paths_png": shown(out / "paths.png")}
    try:
        plot(out / "paths.png", ref, runs, sc)
    except Exception as e:
        print(f"hil report: plot failed: {e!r}", file=sys.stderr)
        res["paths_png"] = None
    try:
        res["host_plot"] = host_figures(out, nominal)
    except Exception as e:
        print(f"hil report: host plot failed: {e!r}", file=sys.stderr)
        res["host_plot"] = {"error": repr(e)}
    return res
