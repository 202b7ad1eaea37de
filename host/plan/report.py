"""The summary `host plan` prints: gamma set, steps, final errors (Table 2 style), clearance, timing."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from host.plan import collision, scenario
from host.plan.planner import Plan
from host.plan.scenario import Scenario

# Section 4.2 of the paper as the repository declares it: the only scenario Table 2's numbers belong to.
PAPER = Path(__file__).resolve().parents[2] / "scenarios" / "paper.toml"


def is_paper(s: Scenario) -> bool:
    """Whether s is the paper's scenario (every value, whatever the file is called)."""
    if not PAPER.is_file():
        return False  # an installed package without the repository's scenarios
    return dataclasses.replace(scenario.load(PAPER), source=s.source) == s


def clearance_lines(p: Plan) -> list[str]:
    """Clearance per kind of the collision model: smoothed reference (simulated) and planned path."""
    model, f, a = p.scenario.model(), p.flight, p.attempt
    lines = []
    for k in model.active():
        limit = model.limit(k)
        bound = f"limit {limit:g} m" if limit > 0.0 else "may not touch"
        lines.append(
            f"    {collision.KINDS[k]:<21} {f.clearances.value[k]:.4f} m at t = {f.worst_time(k):.2f} s "
            f"({f.clearances.where(k)}); planned {a.clearances.value[k]:.4f} m; {bound}"
        )
    return ["  clearance by kind: (surface to surface, smoothed reference; planned path)", *lines]


def planner_line(p: Plan) -> str:
    """`ovf`, or `fallback (...)` with why OVF was not used."""
    if p.attempt.setting.planner == "ovf":
        return "ovf"
    ovf_tried = [a for a in p.attempts if a.setting.planner == "ovf"]
    if not ovf_tried:
        return "fallback (RRT-Connect under zero momentum, OVF not tried)"
    reasons = "; ".join(
        sorted({a.reason for a in ovf_tried if not a.reached}) or {"smoothed reference rejected"}
    )
    return f"fallback (RRT-Connect under zero momentum; OVF: {len(ovf_tried)} attempts, {reasons})"


def summary(p: Plan, output: str, total_time: float, plot: str | None = None) -> str:
    a, f, s = p.attempt, p.flight, p.scenario
    ex, ey, epsi = f.final_err
    px, py, ppsi = a.final_err
    clear_plan = "no obstacles" if not s.obstacles else f"{a.min_clearance:.4f} m"
    clear_sim = (
        "no obstacles" if not s.obstacles else f"{f.min_clearance:.4f} m (at t = {f.worst_time():.2f} s)"
    )
    theta = f.q[:, 3:6]
    rates = np.abs(np.diff(theta, axis=0)) * p.rate if len(theta) > 1 else np.zeros((1, 3))
    lines = [
        "host plan: success, the gripper reaches the target collision-free",
        f"  scenario:          {s.source}",
        f"  planner:           {planner_line(p)}",
        f"  gamma set:         z = {a.z} of {2 ** len(s.obstacles)}, gamma = {list(a.gamma)} (eq. 18)"
        if a.setting.planner == "ovf"
        else "  gamma set:         none (not an OVF plan)",
        f"  planning loop:     {a.setting.describe()}",
        f"  attempts:          {len(p.attempts)}",
        f"  integration steps: {a.steps}",
        f"  final error:       X {abs(ex):.2e} m, Y {abs(ey):.2e} m, psi {abs(math.degrees(epsi)):.2e} deg "
        + (
            "(simulated system at t_f; Table 2 reference: 0.0008 m, 0.0018 m, 0.1319 deg)"
            if is_paper(s)
            else "(simulated system at t_f)"
        ),
        f"  planner stop:      X {abs(px):.2e} m, Y {abs(py):.2e} m, psi {abs(math.degrees(ppsi)):.2e} deg",
        f"  min clearance:     {clear_sim} along the smoothed reference; {clear_plan} along the planned path",
        f"  smoothing:         Gaussian {p.path.sigma * 1e3:g} mm (arc length), cubic spline, max deviation "
        f"{p.path.max_deviation * 1e3:.2f} mm; tracking {f.tracking_err:.1e} m",
        f"  joints:            range [{theta.min():.3f}, {theta.max():.3f}] rad, "
        f"largest rate {rates.max():.3f} rad/s",
        f"  trajectory:        {len(f.t)} rows at {p.rate:g} Hz, t_f = {f.t[-1]:g} s -> {output} "
        f"(provenance in {output}.meta)",
        f"  planning time:     {p.planning_time * 1e3:.1f} ms (command total {total_time * 1e3:.1f} ms)",
    ]
    if s.uses_shape:
        at = next(i for i, line in enumerate(lines) if line.startswith("  min clearance:")) + 1
        lines[at:at] = clearance_lines(p)
    if plot:
        lines.append(f"  plot:              {plot}")
    return "\n".join(lines)
