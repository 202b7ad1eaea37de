"""Judging a tracking run: final error against the target, tracking, chaser drift, clearance."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from hil.report.criteria import MAX_ERR_PSI_DEG, MAX_ERR_X_M, MAX_ERR_Y_M
from hil.report.runfiles import Array, drives_enabled, load_truth, per_drive, true_body
from host import dynamics
from host._shared import ffi, lib
from host.dynamics import wrap_angle
from host.plan.scenario import Scenario


def gripper_path(q: Array, sc: Scenario, body: dynamics.Params | None = None) -> Array:
    """The gripper pose (x, y, psi) at each row of q, of the scenario's body or the given one."""
    p = body or sc.params()
    return np.array([dynamics.gripper_pose(p, row) for row in q])


def min_clearance(q: Array, sc: Scenario, body: dynamics.Params | None = None) -> tuple[float, int]:
    """Smallest distance between the three link segments and any obstacle, and the row where it occurs."""
    p = body or sc.params()
    rects = [o.to_c() for o in sc.obstacles]
    if not rects:
        return math.inf, -1
    a = ffi.new("double[2]")
    b = ffi.new("double[2]")
    on_s = ffi.new("double[2]")
    on_r = ffi.new("double[2]")
    best, where = math.inf, -1
    for i, row in enumerate(q):
        pts = dynamics.joint_positions(p, row)
        for seg in range(3):
            a[0], a[1] = pts[seg]
            b[0], b[1] = pts[seg + 1]
            for r in rects:
                d = float(lib.ffd_segment_rect_closest(a, b, r, on_s, on_r))
                if d < best:
                    best, where = d, i
    return best, where


def pose_error(g: Array, sc: Scenario) -> dict[str, Any]:
    """How far one gripper pose is from the scenario's target, per coordinate."""
    return {
        "x_m": abs(g[0] - sc.target_position[0]),
        "y_m": abs(g[1] - sc.target_position[1]),
        "psi_deg": math.degrees(abs(float(wrap_angle(g[2] - sc.target_orientation)))),
    }


def tracking(g: Array, ref: Array) -> dict[str, float]:
    """The gripper poses g against the reference rows they were commanded with (traj.csv columns)."""
    e_pos = np.hypot(g[:, 0] - ref[:, 1], g[:, 1] - ref[:, 2])
    e_psi = np.abs(wrap_angle(g[:, 2] - ref[:, 3]))
    return {
        "rms_pos_m": float(np.sqrt(np.mean(e_pos**2))),
        "max_pos_m": float(e_pos.max()),
        "rms_psi_deg": math.degrees(float(np.sqrt(np.mean(e_psi**2)))),
        "max_psi_deg": math.degrees(float(e_psi.max())),
    }


def chaser_drift(psi_ch: Array, ref_psi_ch: Array, final: float, planned_final: float) -> dict[str, float]:
    """The chaser's attitude during the run (against the planner's) and at the end."""
    d_ch = np.abs(wrap_angle(psi_ch - ref_psi_ch))
    return {
        "max_vs_planner_deg": math.degrees(float(d_ch.max())),
        "final_vs_planner_deg": math.degrees(float(wrap_angle(final - planned_final))),
        "final_psi_ch_deg": math.degrees(final),
        "planner_final_psi_ch_deg": math.degrees(planned_final),
    }


def analyse_track(run_dir: Path, ref: Array, sc: Scenario) -> dict[str, Any]:
    """A tracking run's figures from the plant's truth (a mismatch run's on its own drawn body)."""
    ix, tr = load_truth(run_dir)
    enabled = drives_enabled(tr, ix)
    if not enabled.any():
        return {"error": "the drives never reached Operation enabled"}
    k_en = int(np.argmax(enabled))
    k_last = int(len(enabled) - 1 - np.argmax(enabled[::-1]))  # last enabled row: end of HOLDING
    q = per_drive(tr, ix, "q")
    body = true_body(run_dir)
    g = gripper_path(q, sc, body)
    n_ref = ref.shape[0]
    # Sample i of the reference is commanded at SYNC k_en + 1 + i (the firmware enters RUNNING on the
    # cycle after it saw all drives enabled) and acts until the next SYNC.
    i_ref = np.arange(len(tr)) - k_en - 1
    run = (i_ref >= 0) & (i_ref < n_ref)
    out: dict[str, Any] = {
        "final_error": pose_error(g[k_last], sc),
        "error_at_tf": pose_error(g[min(k_en + n_ref, len(tr) - 1)], sc),
        "tracking": tracking(g[run], ref[i_ref[run]]),
        "chaser_drift": chaser_drift(q[run, 2], ref[i_ref[run], 9], float(q[k_last, 2]), float(ref[-1, 9])),
    }
    clear, where = min_clearance(q[k_en:], sc, body)
    out["min_clearance_m"] = clear
    out["min_clearance_t_s"] = float(tr[k_en + where, ix["t"]] - tr[k_en, ix["t"]]) if where >= 0 else None
    out["path_xy"] = g[k_en : k_last + 1 : 5, :2].round(5).tolist()
    return out


def judge_track(
    entry: dict[str, Any], rd: Path, res: dict[str, Any], cfg: dict[str, str], ref: Array, sc: Scenario
) -> None:
    """The N repetitions (feed-forward on) must end within the target tolerance; every tracking run,
    feed-forward off included, must stay clear of the obstacle, fault-free."""
    m = entry["metrics"] = analyse_track(rd, ref, sc)
    fe = m["final_error"]
    within = fe["x_m"] <= MAX_ERR_X_M and fe["y_m"] <= MAX_ERR_Y_M and fe["psi_deg"] <= MAX_ERR_PSI_DEG
    entry["within_target"] = bool(within)
    entry["ok"] = bool(
        (within or not entry["feedforward"]) and m["min_clearance_m"] > 0.0 and not entry["faults"]
    )
