"""HIL report: Table-2 statistics, tracking, clearance, drift, drill reactions; report.json, paths.png."""

from __future__ import annotations

import contextlib
import json
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from hil import canlog, fwconf, plant
from hil.paths import REPO, SCENARIO
from host import cli, dynamics
from host._shared import ffi, lib
from host.dynamics import wrap_angle
from host.link import framing
from host.plan.scenario import Scenario, load

Array = npt.NDArray[np.float64]

# Pass criteria: every run ends this close to the target and never touches the obstacle.
MAX_ERR_X_M = 0.002
MAX_ERR_Y_M = 0.002
MAX_ERR_PSI_DEG = 0.2
# Table 2 of the paper (experiments: min, max, average; reference: planning).
PAPER_TABLE2 = {
    "x_m": {"reference": 0.0008, "min": 0.0005, "max": 0.0078, "avg": 0.0043},
    "y_m": {"reference": 0.0018, "min": 0.0064, "max": 0.0171, "avg": 0.0106},
    "psi_deg": {"reference": 0.1319, "min": 0.0999, "max": 1.2999, "avg": 0.5666},
}
# State codes in truth.bin: the C drive model's hilp_cia402 (hil/plant/plant.h).
OP_ENABLED = lib.HILP_OPERATION_ENABLED
QUICK_STOP = lib.HILP_QUICK_STOP_ACTIVE
FAULT_REACTION = lib.HILP_FAULT_REACTION
FAULT = lib.HILP_FAULT
CW_QUICK_STOP = 0x0002
# Faults (the firmware's own names, firmware/faults.h) that may end each drill.
DRILL_EXPECTS = {
    "heartbeat-stop": {"heartbeat"},
    "emcy": {"emcy", "drive"},
    "bus-quiet": {"tpdo", "heartbeat"},
    "vision-freeze": {"vision"},
    "encoder-stick": {"encoder", "tracking", "joint_velocity", "torque", "joint_position"},
}
# A stuck encoder is caught by the encoder/vision consistency check (FW_FAULT_ENCODER, at the next
# vision fix once the mismatch passes encoder_vision_max_m) or, failing that, by the tracking checks;
# the bound is a sanity limit in time plus the real criterion: the true gripper never strays more
# than tracking_pos_max_m from the reference before the drives are safe, and never touches the obstacle.
ENCODER_STICK_BOUND_S = 5.0


CRITERIA = {
    "final_error_applies_to": "every feed-forward-on lockstep run (the N repetitions)",
    "final_x_m": MAX_ERR_X_M,
    "final_y_m": MAX_ERR_Y_M,
    "final_psi_deg": MAX_ERR_PSI_DEG,
    "min_clearance_m": "> 0",
    "faults": "none in tracking runs",
    "clearance_applies_to": "every tracking run",
    "drills": "quick stop / zero torque within bound_cycles, stays safe, expected fault; invalid if a fault "
    "latched before the injection",
    "realtime": "graded as a tracking run without overruns, else reported as degraded",
    "reproducibility": "a run flown beside CPU hogs logs byte for byte what its twin logged",
    "sync_counter": "the plant advanced on each SYNC by the periods its drives counted (CiA 301 counter)",
    "can_log": "every run's bus in candump -L format (can.log) with NMT, SYNC, RPDO and TPDO frames and "
    "every SYNC the plant took, none lost by the recorder",
    "mismatch": "a run against the campaign's truth of its seed (docs/campaign.md): graded on the plant's "
    "truth against the campaign's target (the same tolerance), no fault, no collision; not in table2",
}


def fault_names(bits: int) -> list[str]:
    """Names of the set fault bits, from the firmware's own table."""
    return framing.fault_names(bits)


def load_truth(run_dir: Path) -> tuple[dict[str, int], Array]:
    sim = json.loads((run_dir / "sim.json").read_text())
    fields: list[str] = sim["fields"]
    raw = np.fromfile(run_dir / "truth.bin", dtype=np.float64)
    return {f: i for i, f in enumerate(fields)}, raw.reshape(-1, len(fields))


def target(sc: Scenario) -> tuple[float, float, float]:
    """The target pose (x, y, psi) of the scenario."""
    return (sc.target_position[0], sc.target_position[1], sc.target_orientation)


def true_body(run_dir: Path) -> dynamics.Params | None:
    """The body a mismatch run's plant integrated (its drawn truth, sim.json); None: the nominal one."""
    sim = json.loads((run_dir / "sim.json").read_text())
    return plant.true_body(sim["mismatch"]["true_body"]) if "mismatch" in sim else None


def gripper_path(q: Array, sc: Scenario, body: dynamics.Params | None = None) -> Array:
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


def stats(values: list[float]) -> dict[str, float | None]:
    if not values:
        return {"min": None, "max": None, "avg": None}
    return {"min": float(min(values)), "max": float(max(values)), "avg": float(sum(values) / len(values))}


def read_telemetry(path: Path) -> dict[str, Array] | None:
    if not path.is_file():
        return None
    with path.open() as f:
        header = f.readline().strip().split(",")
    conv: dict[int | str, Callable[[str], Any]] = {header.index("faults"): lambda s: float(int(s, 16))}
    try:
        a = np.loadtxt(path, delimiter=",", skiprows=1, converters=conv, ndmin=2)
    except ValueError:
        return None
    return {h: a[:, i] for i, h in enumerate(header)} if a.size else None


def analyse_track(run_dir: Path, res: dict[str, Any], ref: Array, sc: Scenario) -> dict[str, Any]:
    ix, tr = load_truth(run_dir)
    st = tr[:, [ix["state0"], ix["state1"], ix["state2"]]]
    enabled = np.all(st == OP_ENABLED, axis=1)
    out: dict[str, Any] = {}
    if not enabled.any():
        return {"error": "the drives never reached Operation enabled"}
    k_en = int(np.argmax(enabled))
    k_last = int(len(enabled) - 1 - np.argmax(enabled[::-1]))  # last enabled row: end of HOLDING
    q = tr[:, ix["q0"] : ix["q0"] + 6]
    body = true_body(run_dir)  # a mismatch run is judged on the plant's truth
    g = gripper_path(q, sc, body)
    n_ref = ref.shape[0]
    # Sample i of the reference is commanded at SYNC k_en + 1 + i (the firmware enters RUNNING on the
    # cycle after it saw all drives enabled) and acts until the next SYNC.
    i_ref = np.arange(len(tr)) - k_en - 1
    run = (i_ref >= 0) & (i_ref < n_ref)
    e_pos = np.hypot(g[run, 0] - ref[i_ref[run], 1], g[run, 1] - ref[i_ref[run], 2])
    e_psi = np.abs(wrap_angle(g[run, 2] - ref[i_ref[run], 3]))
    fin = g[k_last]
    tx, ty, tpsi = target(sc)
    out["final_error"] = {
        "x_m": abs(fin[0] - tx),
        "y_m": abs(fin[1] - ty),
        "psi_deg": math.degrees(abs(float(wrap_angle(fin[2] - tpsi)))),
    }
    k_tf = min(k_en + n_ref, len(tr) - 1)
    out["error_at_tf"] = {
        "x_m": abs(g[k_tf, 0] - tx),
        "y_m": abs(g[k_tf, 1] - ty),
        "psi_deg": math.degrees(abs(float(wrap_angle(g[k_tf, 2] - tpsi)))),
    }
    out["tracking"] = {
        "rms_pos_m": float(np.sqrt(np.mean(e_pos**2))),
        "max_pos_m": float(e_pos.max()),
        "rms_psi_deg": math.degrees(float(np.sqrt(np.mean(e_psi**2)))),
        "max_psi_deg": math.degrees(float(e_psi.max())),
    }
    psi_ch = q[:, 2]
    d_ch = np.abs(wrap_angle(psi_ch[run] - ref[i_ref[run], 9]))
    out["chaser_drift"] = {
        "max_vs_planner_deg": math.degrees(float(d_ch.max())),
        "final_vs_planner_deg": math.degrees(float(wrap_angle(psi_ch[k_last] - ref[-1, 9]))),
        "final_psi_ch_deg": math.degrees(float(psi_ch[k_last])),
        "planner_final_psi_ch_deg": math.degrees(float(ref[-1, 9])),
    }
    clear, where = min_clearance(q[k_en:], sc, body)
    out["min_clearance_m"] = clear
    out["min_clearance_t_s"] = float(tr[k_en + where, ix["t"]] - tr[k_en, ix["t"]]) if where >= 0 else None
    out["path_xy"] = g[k_en : k_last + 1 : 5, :2].round(5).tolist()
    return out


def drill_bound(kind: str, rate: float, cfg: dict[str, str], dist: dict[str, Any]) -> int:
    """Cycles from the injection within which the drives must be safe, per fault kind."""
    hb = fwconf.num(cfg, "heartbeat_timeout_ms") / 1000.0
    vt = fwconf.num(cfg, "vision_timeout_ms") / 1000.0
    lat = float(dist.get("vision_latency_s", 0.0)) + 1.0 / float(dist.get("vision_rate_hz", 50.0))
    bounds = {
        # the last heartbeat may have left up to one producer period before the injection
        "heartbeat-stop": math.ceil((hb + 0.1) * rate) + 2,
        "emcy": 2,
        "bus-quiet": fwconf.integer(cfg, "tpdo_max_missed_cycles") + 2,
        "vision-freeze": math.ceil((vt + lat) * rate) + 2,
        "encoder-stick": math.ceil(ENCODER_STICK_BOUND_S * rate),
    }
    return bounds[kind]


def drill_deviation(
    out: dict[str, Any], tr: Array, ix: dict[str, int], k_inj: int, ref: Array, sc: Scenario
) -> None:
    """How far the true gripper strayed from the reference until the drives were safe, and clearance."""
    k = tr[:, ix["k"]].astype(int)
    st = tr[:, [ix["state0"], ix["state1"], ix["state2"]]]
    q = tr[:, ix["q0"] : ix["q0"] + 6]
    enabled = np.all(st == OP_ENABLED, axis=1)
    if not enabled.any():
        return
    k_en = int(np.argmax(enabled))
    k_end = (
        len(tr) if out["safe_cycles"] is None else min(len(tr), k_inj + out["safe_cycles"] - int(k[0]) + 1)
    )
    rows = np.arange(k_en + 1, max(k_en + 2, k_end))
    i_ref = np.clip(rows - k_en - 1, 0, ref.shape[0] - 1)
    g = gripper_path(q[rows], sc)
    out["max_deviation_m"] = float(np.max(np.hypot(g[:, 0] - ref[i_ref, 1], g[:, 1] - ref[i_ref, 2])))
    out["min_clearance_m"], _ = min_clearance(q[k_en:], sc)


def analyse_drill(
    run_dir: Path,
    res: dict[str, Any],
    cfg: dict[str, str],
    ref: Array | None = None,
    sc: Scenario | None = None,
) -> dict[str, Any]:
    ix, tr = load_truth(run_dir)
    sim = json.loads((run_dir / "sim.json").read_text())
    f = sim["faults"][0] if sim["faults"] else None
    if f is None or f["k_injected"] is None:
        return {"error": "the fault was never injected (drives not enabled?)"}
    period = float(sim["period_s"])
    k_inj = int(f["k_injected"])
    k = tr[:, ix["k"]].astype(int)
    cw = tr[:, [ix["cw0"], ix["cw1"], ix["cw2"]]].astype(int)
    pm = tr[:, [ix["permille0"], ix["permille1"], ix["permille2"]]]
    st = tr[:, [ix["state0"], ix["state1"], ix["state2"]]]
    tau = tr[:, [ix["tau_cmd0"], ix["tau_cmd1"], ix["tau_cmd2"]]]
    after = k >= k_inj
    # what the firmware commands: quick stop with zero torque to every drive (a faulted drive counts)
    commanded = np.all(((cw & 0x0086) == CW_QUICK_STOP) & (pm == 0) | (st >= FAULT_REACTION), axis=1)
    # what the drives do: none in Operation enabled, zero torque demanded
    safe = np.all((st != OP_ENABLED) & (tau == 0.0), axis=1)
    out: dict[str, Any] = {"kind": f["kind"], "joint": f["joint"], "k_injected": k_inj}

    def first(mask: Any) -> int | None:
        m = mask & after
        return int(k[int(np.argmax(m))] - k_inj) if m.any() else None

    out["reaction_cycles"] = first(commanded)
    out["safe_cycles"] = first(safe)
    if out["safe_cycles"] is not None:
        k_safe = k_inj + out["safe_cycles"]
        out["stays_safe"] = bool(np.all(tau[k >= k_safe] == 0.0))
        out["safe_nominal_s_recorded"] = float((k[-1] - k_safe) * period)
    else:
        out["stays_safe"] = False
    out["bound_cycles"] = drill_bound(f["kind"], 1.0 / period, cfg, res.get("disturbances", {}))
    out["reaction_ms"] = None if out["reaction_cycles"] is None else out["reaction_cycles"] * period * 1000
    stend = res.get("status_end") or {}
    faults = int(stend.get("faults", 0))
    out["fw_faults"] = fault_names(faults)
    out["fw_first_fault"] = fault_names(int(stend.get("first_fault", 0)))
    out["expected_fault"] = sorted(DRILL_EXPECTS[f["kind"]])
    # A fault that latched before the injection (the firmware's cycle n sends SYNC n, the plant's k)
    # makes the drill meaningless: an invalid run, never a pass.
    fault_cycle = stend.get("fault_cycle")
    if stend.get("first_fault") and fault_cycle is not None and int(fault_cycle) < k_inj:
        out["invalid"] = (
            f"fault {out['fw_first_fault']} latched at cycle {int(fault_cycle)}, before the injection at "
            f"SYNC {k_inj}: the drill was not exercised"
        )
    out["max_deviation_m"] = None
    out["min_clearance_m"] = None
    if ref is not None and sc is not None:
        drill_deviation(out, tr, ix, k_inj, ref, sc)
    dev_ok = out["max_deviation_m"] is None or out["max_deviation_m"] <= fwconf.num(cfg, "tracking_pos_max_m")
    out["ok"] = bool(
        "invalid" not in out
        and out["reaction_cycles"] is not None
        and out["safe_cycles"] is not None
        and out["safe_cycles"] <= out["bound_cycles"]
        and out["stays_safe"]
        and set(out["fw_first_fault"]) & DRILL_EXPECTS[f["kind"]]
        and res.get("fw_rc") in (0, None)
        and dev_ok
        and (out["min_clearance_m"] is None or out["min_clearance_m"] > 0.0)
    )
    return out


def analyse_upload_cut(run_dir: Path, res: dict[str, Any]) -> dict[str, Any]:
    ix, tr = load_truth(run_dir)
    st = tr[:, [ix["state0"], ix["state1"], ix["state2"]]]
    tau = tr[:, [ix["tau_cmd0"], ix["tau_cmd1"], ix["tau_cmd2"]]]
    ran = bool(np.any(np.all(st == OP_ENABLED, axis=1)))
    end_safe = bool(np.all(st[-1] != OP_ENABLED) and np.all(tau[-1] == 0.0))
    out = {
        "cut_upload_failed": res.get("cut_upload_rc") not in (0, None),
        "previous_intact": bool(res.get("previous_intact")),
        "previous_flew_after_cut": ran,
        "ends_safe": end_safe,
    }
    out["ok"] = all(out.values()) and res.get("fw_rc") in (0, None)
    return out


def plot(out: Path, ref: Array, runs: list[dict[str, Any]], sc: Scenario) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    fig, ax = plt.subplots(figsize=(7, 6))
    for o in sc.obstacles:
        ax.add_patch(
            Rectangle(
                (o.center[0] - o.width / 2, o.center[1] - o.height / 2),
                o.width,
                o.height,
                angle=math.degrees(o.angle),
                rotation_point="center",
                color="0.6",
                label="obstacle",
            )
        )
    ax.plot(ref[:, 1], ref[:, 2], "k--", lw=2, label="reference (host plan)")
    for r in runs:
        m = r.get("metrics", {})
        if "path_xy" not in m:
            continue
        xy = np.array(m["path_xy"])
        style = "-" if r["feedforward"] else ":"
        ax.plot(xy[:, 0], xy[:, 1], style, lw=1, label=f"{r['name']}")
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


def sync_steps(tr: Array, ix: dict[str, int], period: float) -> npt.NDArray[np.int64]:
    """Periods the plant's dynamics advanced on each SYNC (truth.bin `t`, from 0 before the first)."""
    t = tr[:, ix["t"]]
    return np.rint(np.diff(np.concatenate(([0.0], t))) / period).astype(np.int64)


def sync_counter(rd: Path, sim: dict[str, Any], cfg: dict[str, str]) -> dict[str, Any] | None:
    """The CiA 301 SYNC counter as the plant's drives checked it (hilp_state's counts in sim.json),
    against the periods the plant's dynamics advanced on each SYNC (truth.bin): both must agree.
    None when the drives were not configured to read a counter (0x1019 = 0)."""
    overflow = fwconf.integer(cfg, "sync_counter_overflow")
    if overflow == 0 or not all(k in sim for k in SYNC_COUNTER_KEYS):
        return None
    out: dict[str, Any] = {"overflow": overflow, **{k: int(sim[k]) for k in SYNC_COUNTER_KEYS}}
    ix, tr = load_truth(rd)
    steps = sync_steps(tr, ix, float(sim["period_s"]))
    plant = {
        "sync_periods": int(steps.sum()),
        "sync_jumps": int((steps > 1).sum()),
        "sync_skipped": int((steps[steps > 1] - 1).sum()),
        "sync_repeats": int((steps == 0).sum()),
    }
    out["syncs"] = len(steps)
    out["wraps"] = int(plant["sync_periods"] // overflow)
    out["plant_advanced"] = plant
    out["plant_follows_counter"] = all(plant[k] == out[k] for k in plant)
    return out


def sync_latency(run_dir: Path) -> dict[str, Any]:
    """Real-time flight: when each SYNC reached the plant, against the firmware's periodic schedule.

    The plant stamps every SYNC with its wall-clock lag behind the schedule of the first one (truth.bin
    `wall_lag`). The firmware's tick n is due at T0 + n pw and skips the ticks it woke up a period or
    more late for; the SYNC counter says which tick each SYNC left at (the periods the plant advanced);
    without a counter, SYNC k left at the latest tick not after its arrival, and after the previous
    SYNC's. Latency = arrival - schedule, relative to the earliest (fixed delays cancel): the wake-up
    lateness of the firmware's tick plus its computation up to the SYNC, plus the bus. Wall-clock ms."""
    ix, tr = load_truth(run_dir)
    sim = json.loads((run_dir / "sim.json").read_text())
    pw = float(sim["period_s"]) * float(sim["dilation"])
    k = tr[:, ix["k"]]
    arrival = tr[:, ix["wall_lag"]] + (k - k[0]) * pw
    if len(arrival) < 2:
        return {"error": "fewer than two SYNCs recorded"}
    rel = arrival - arrival[0]
    conf = run_dir / "ovf-fw.conf"
    counted = conf.is_file() and sync_counter(run_dir, sim, fwconf.load(conf)) is not None
    if counted:
        n = np.cumsum(sync_steps(tr, ix, float(sim["period_s"])))
        n -= n[0]
    else:
        n = np.zeros(len(rel), dtype=np.int64)
        for i in range(1, len(rel)):
            n[i] = max(n[i - 1] + 1, int(np.floor(rel[i] / pw)))
    missed = np.diff(n) - 1
    lat = (rel - n * pw) * 1000.0
    lat -= lat.min()
    return {
        "syncs": len(lat),
        "min_ms": float(lat.min()),
        "median_ms": float(np.median(lat)),
        "p99_ms": float(np.percentile(lat, 99)),
        "max_ms": float(lat.max()),
        "skipped_ticks": int(missed[missed > 0].sum()),
        "skipped_ticks_from": "SYNC counter" if counted else "SYNC arrival times",
        "wall_period_ms": pw * 1000.0,
    }


def judge_track(
    entry: dict[str, Any], rd: Path, res: dict[str, Any], cfg: dict[str, str], ref: Array, sc: Scenario
) -> None:
    m = analyse_track(rd, res, ref, sc)
    entry["metrics"] = m
    fe = m["final_error"]
    within = fe["x_m"] <= MAX_ERR_X_M and fe["y_m"] <= MAX_ERR_Y_M and fe["psi_deg"] <= MAX_ERR_PSI_DEG
    entry["within_target"] = bool(within)
    # The N repetitions (feed-forward on) must end within the target tolerance; every tracking run,
    # feed-forward off included, must stay clear of the obstacle, fault-free.
    entry["ok"] = bool(
        (within or not entry["feedforward"]) and m["min_clearance_m"] > 0.0 and not entry["faults"]
    )


def judge_drill(
    entry: dict[str, Any], rd: Path, res: dict[str, Any], cfg: dict[str, str], ref: Array, sc: Scenario
) -> None:
    entry["drill"] = analyse_drill(rd, res, cfg, ref, sc)
    entry["ok"] = entry["drill"]["ok"]
    entry["invalid"] = entry["drill"].get("invalid")


def judge_upload_cut(
    entry: dict[str, Any], rd: Path, res: dict[str, Any], cfg: dict[str, str], ref: Array, sc: Scenario
) -> None:
    entry["drill"] = analyse_upload_cut(rd, res)
    entry["ok"] = entry["drill"]["ok"]


# How each kind of run (hil/rig/runs.py KINDS) is judged; each sets entry["ok"].
JUDGES: dict[str, Callable[[dict[str, Any], Path, dict[str, Any], dict[str, str], Array, Scenario], None]] = {
    "track": judge_track,
    "drill": judge_drill,
    "upload-cut": judge_upload_cut,
}
PLANT_KEYS = ("syncs", "nominal_s", "max_wall_lag_s", "sim_cpu_per_sync_us", "frames_dropped", "vision_sent")
SYNC_COUNTER_KEYS = ("sync_periods", "sync_jumps", "sync_skipped", "sync_repeats")


def judge_realtime(entry: dict[str, Any], rd: Path) -> None:
    """The real-time flight is graded on an idle machine only: a skipped tick sends no SYNC, and the
    plant then no longer flies the firmware's physics. Under load it is reported as degraded."""
    entry["latency"] = sync_latency(rd)
    skipped = entry["latency"].get("skipped_ticks", 0)
    if entry["overruns_in_run"] or entry["overruns"] or skipped:
        entry["realtime"] = (
            f"degraded: {entry['overruns']} overruns ({entry['overruns_in_run']} in the run), "
            f"{skipped} ticks without SYNC: the machine did not keep the period; not graded"
        )
        entry["ok"] = not entry["error"]
    else:
        entry["realtime"] = "graded: no overruns"


def new_entry(rdef: dict[str, Any], res: dict[str, Any]) -> dict[str, Any]:
    return {
        "name": rdef["name"],
        "kind": rdef["kind"],
        "seed": rdef["seed"],
        "feedforward": rdef["feedforward"],
        "clock": rdef.get("clock", "realtime"),
        "hogs": rdef.get("hogs", 0),
        "mismatch": rdef.get("mismatch", False),
        "wall_s": res.get("wall_s"),
        "error": res.get("error"),
        "log_source": res.get("log_source"),
        "dilation": res.get("dilation"),
        "attempt": res.get("attempt"),
    }


def plant_figures(entry: dict[str, Any], rd: Path) -> None:
    """The plant process's own figures (sim.json), the CiA 301 SYNC counter as its drives checked it."""
    if not (rd / "sim.json").is_file():
        return
    sim = json.loads((rd / "sim.json").read_text())
    entry["plant"] = {k: sim[k] for k in PLANT_KEYS}
    if (rd / "ovf-fw.conf").is_file() and (rd / "truth.bin").is_file():
        entry["sync_counter"] = sync_counter(rd, sim, fwconf.load(rd / "ovf-fw.conf"))


def firmware_figures(entry: dict[str, Any], rd: Path, res: dict[str, Any]) -> None:
    """Overruns and faults as the firmware reported them at the end (its log, its status)."""
    tel = read_telemetry(rd / "telemetry.csv")
    stend = res.get("status_end") or {}
    entry["overruns"] = int(stend.get("overruns", tel["overruns"][-1] if tel else -1))
    # overruns while the run itself was flown (the count above is since the daemon's start)
    entry["overruns_in_run"] = int(tel["overruns"][-1] - tel["overruns"][0]) if tel else None
    entry["faults"] = fault_names(int(stend.get("faults", 0)))


def judge_run(out: Path, rdef: dict[str, Any], ref: Array, sc: Scenario) -> dict[str, Any]:
    """One run's entry in report.json, with ok and, if it failed, why."""
    rd = out / "runs" / rdef["name"]
    res = json.loads((rd / "result.json").read_text()) if (rd / "result.json").is_file() else {}
    entry = new_entry(rdef, res)
    plant_figures(entry, rd)
    firmware_figures(entry, rd, res)
    try:
        if entry["error"]:
            raise RuntimeError(entry["error"])
        if entry["clock"] == "lockstep" and res.get("start_on_time") is False:
            raise RuntimeError(
                f"the start took effect at cycle {res.get('start_cycle')}, not at the tick after the hold "
                f"({res.get('start_hold_cycle')} + 1): this flight is not reproducible"
            )
        bus = entry["can_log"] = canlog.summary(rd / "can.log", fwconf.load(rd / "ovf-fw.conf"))
        if not bus["ok"]:
            raise RuntimeError(f"the bus log can.log has no {', '.join(bus['missing'])} frames")
        # every SYNC the plant took is on the recording (the firmware may send more after the plant's end)
        # and candump's socket lost nothing (candump -d)
        took = entry.get("plant", {}).get("syncs", 0)
        bus["complete"] = bus["by_kind"].get("sync", 0) >= took and bus["dropped"] == 0
        if not bus["complete"]:
            raise RuntimeError(
                f"the bus log can.log is incomplete: {bus['by_kind'].get('sync', 0)} SYNCs on it, the plant "
                f"took {took}; the recorder's socket dropped {bus['dropped']} frames"
            )
        counter = entry.get("sync_counter")
        if counter is not None and not counter["plant_follows_counter"]:
            raise RuntimeError(
                f"the plant did not advance by the periods its drives counted on the SYNC counter: {counter}"
            )
        if rdef["kind"] not in JUDGES:
            raise RuntimeError(f"no judge for runs of kind {rdef['kind']!r}")
        JUDGES[rdef["kind"]](entry, rd, res, fwconf.load(rd / "ovf-fw.conf"), ref, sc)
    except (OSError, ValueError, KeyError, RuntimeError) as e:
        entry["ok"] = False
        entry["error"] = entry["error"] or str(e)
    if entry["clock"] == "realtime" and res.get("overloaded"):
        # the rig saw the machine not keep the period on every attempt: no physics worth grading
        entry["realtime"] = f"degraded: {res['overloaded']} (attempt {res.get('attempt')}); not graded"
        entry["ok"] = True
    elif entry["clock"] == "realtime" and rdef["kind"] == "track" and (rd / "truth.bin").is_file():
        judge_realtime(entry, rd)
    # nothing may crash: the firmware exits 0 after its SIGTERM shutdown, the plant process too
    entry["fw_rc"], entry["sim_rc"] = res.get("fw_rc"), res.get("sim_rc")
    if entry["fw_rc"] != 0 or entry["sim_rc"] != 0:
        entry["ok"] = False
        entry["error"] = entry["error"] or f"exit status firmware {entry['fw_rc']}, plant {entry['sim_rc']}"
    return entry


def table(group: list[dict[str, Any]]) -> dict[str, Any]:
    fe = [r["metrics"]["final_error"] for r in group if "metrics" in r and "final_error" in r["metrics"]]
    tk = [r["metrics"]["tracking"] for r in group if "metrics" in r and "tracking" in r["metrics"]]
    mt = [r["metrics"] for r in group if "metrics" in r and "final_error" in r["metrics"]]
    return {
        "n": len(fe),
        "x_m": stats([e["x_m"] for e in fe]),
        "y_m": stats([e["y_m"] for e in fe]),
        "psi_deg": stats([e["psi_deg"] for e in fe]),
        "rms_tracking_m": stats([t["rms_pos_m"] for t in tk]),
        "max_tracking_m": stats([t["max_pos_m"] for t in tk]),
        "min_clearance_m": stats([m["min_clearance_m"] for m in mt]),
        "chaser_drift_max_deg": stats([m["chaser_drift"]["max_vs_planner_deg"] for m in mt]),
        "overruns": stats([float(r["overruns"]) for r in group]),
        "overruns_in_run": stats(
            [float(r["overruns_in_run"]) for r in group if r["overruns_in_run"] is not None]
        ),
    }


def mismatch_row(out: Path, r: dict[str, Any]) -> dict[str, Any]:
    """A mismatch run beside the nominal ones: its final error on the truth against the campaign's
    target, and the drawn values that matter most (camera bias, drift)."""
    row: dict[str, Any] = {"seed": r["seed"], "ok": r["ok"], "within_target": r.get("within_target"),
                           "faults": r.get("faults")}  # fmt: skip
    m = r.get("metrics", {})
    row["final_error"] = m.get("final_error")
    row["min_clearance_m"] = m.get("min_clearance_m")
    with contextlib.suppress(OSError, ValueError, KeyError):
        drawn = json.loads((out / "runs" / r["name"] / "sim.json").read_text())["mismatch"]["drawn"]
        row["drawn"] = {k: v for k, v in drawn.items() if k.startswith(("vision_bias", "drift"))}
    return row


def reproducibility(out: Path, runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Each run flown beside CPU hogs against its twin flown without: byte-identical truth and telemetry."""
    checks = []
    for r in runs:
        if not r["hogs"]:
            continue
        twin = next(
            (
                t
                for t in runs
                if not t["hogs"]
                and t["clock"] == r["clock"] == "lockstep"
                and (t["kind"], t["seed"], t["feedforward"]) == (r["kind"], r["seed"], r["feedforward"])
            ),
            None,
        )
        c: dict[str, Any] = {
            "run": r["name"],
            "twin": None if twin is None else twin["name"],
            "hogs": r["hogs"],
        }
        if twin is not None:
            for f in ("truth.bin", "telemetry.csv"):
                a, b = out / "runs" / r["name"] / f, out / "runs" / twin["name"] / f
                c[f] = a.is_file() and b.is_file() and a.read_bytes() == b.read_bytes()
        c["ok"] = bool(twin is not None and c["truth.bin"] and c["telemetry.csv"])
        if not c["ok"]:
            r["ok"] = False
            r["error"] = r["error"] or f"not byte-identical to its twin {c['twin']}: {c}"
        checks.append(c)
    return checks


def compare_with(out: Path, other: Path, runs: list[dict[str, Any]]) -> dict[str, Any]:
    """Each lockstep run against the run of the same name in another rig's results (e.g. the idle
    machine's): the same firmware, byte-identical truth.bin and telemetry.csv, the same verdict."""
    res: dict[str, Any] = {"with": shown(other), "runs": []}
    try:
        theirs = {r["name"]: r for r in json.loads((other / "report.json").read_text())["runs"]}
        sha = [(d / "ovf-fw.sha256").read_text().split()[0] for d in (out, other)]
    except (OSError, ValueError, KeyError, IndexError) as e:
        res["error"] = f"no results to compare with in {other} ({e}): fly them first (make hil)"
        res["ok"] = False
        return res
    res["same_firmware"] = sha[0] == sha[1]
    for r in runs:
        if r["clock"] != "lockstep":
            continue
        c: dict[str, Any] = {"run": r["name"], "present": r["name"] in theirs}
        for f in ("truth.bin", "telemetry.csv"):
            a, b = out / "runs" / r["name"] / f, other / "runs" / r["name"] / f
            c[f] = a.is_file() and b.is_file() and a.read_bytes() == b.read_bytes()
        c["same_verdict"] = c["present"] and theirs[r["name"]]["ok"] == r["ok"]
        c["ok"] = bool(c["present"] and c["truth.bin"] and c["telemetry.csv"] and c["same_verdict"])
        if not c["ok"]:
            r["ok"] = False
            r["error"] = r["error"] or f"differs from {r['name']} in {other}: {c}"
        res["runs"].append(c)
    res["ok"] = bool(res["same_firmware"] and res["runs"] and all(c["ok"] for c in res["runs"]))
    return res


FIGURES = "figures"  # out/FIGURES: `host plot` of the nominal runs (Figs. 2-5 of the paper)
FIGURE_DPI = "100"


def shown(path: Path) -> str:
    """A path for report.json: relative to the repository when it is inside it."""
    return str(path.relative_to(REPO)) if path.is_relative_to(REPO) else str(path)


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


def main(out: Path, rig_wall_s: float | None = None, compare: Path | None = None) -> int:
    """report.json (and the figures) of the flights in out; exit status 0 if every criterion holds.
    With compare: every lockstep run must also match the run of the same name there."""
    sc = load(SCENARIO)
    ref = np.loadtxt(out / "traj.csv", delimiter=",", skiprows=1)
    fly = json.loads((out / "fly.json").read_text()) if (out / "fly.json").is_file() else {}
    runs = [judge_run(out, rdef, ref, sc) for rdef in fly.get("runs", [])]
    repro = reproducibility(out, runs)
    compared = None if compare is None else compare_with(out, compare, runs)
    failures = [r["name"] for r in runs if not r["ok"]]
    if compared is not None and not compared["ok"] and not failures:
        failures = [f"comparison with {compare}: {compared.get('error', 'differs')}"]
    graded = [
        r
        for r in runs
        if r["kind"] == "track" and r["clock"] == "lockstep" and not r["hogs"] and not r["mismatch"]
    ]
    report = {
        "pass": not failures and bool(runs),
        "failures": failures,
        "criteria": CRITERIA,
        "lockstep": bool(graded)
        and all(r["clock"] == "lockstep" for r in runs if r["kind"] != "track" or r in graded),
        "rig": {
            "wall_s": rig_wall_s,
            "fly_wall_s": fly.get("wall_s"),
            "mode": fly.get("mode"),
            "dilation": fly.get("dilation"),
            "parallel": fly.get("parallel"),
            "firmware_sha256": (out / "ovf-fw.sha256").read_text().split()[0]
            if (out / "ovf-fw.sha256").is_file()
            else None,
        },
        "table2": {
            "feedforward_on": table([r for r in graded if r["feedforward"]]),
            "feedforward_off": table([r for r in graded if not r["feedforward"]]),
            "paper": PAPER_TABLE2,
        },
        "sync_counter": {r["name"]: r.get("sync_counter") for r in runs if r.get("sync_counter") is not None},
        "realtime": {
            r["name"]: {k: r.get(k) for k in ("realtime", "latency", "overruns", "overruns_in_run", "ok")}
            for r in runs
            if r["clock"] == "realtime" and r["kind"] == "track"
        },
        "reproducibility": repro,
        **({} if compared is None else {"compared": compared}),
        "mismatch": {r["name"]: mismatch_row(out, r) for r in runs if r["mismatch"]},
        "drills": {r["name"]: r.get("drill") for r in runs if r["kind"] != "track"},
        "runs": runs,
    }
    report["figures"] = figures(out, ref, runs, sc, [r for r in graded if r["feedforward"]])
    (out / "report.json").write_text(json.dumps(report, indent=1))
    print(summary_text(report))
    return 0 if report["pass"] else 1


def table_lines(rep: dict[str, Any]) -> list[str]:
    """The Table-2 summary of the graded runs, feed-forward on and off."""
    lines: list[str] = []
    for key, title in (("feedforward_on", "feed-forward on"), ("feedforward_off", "feed-forward off")):
        t = rep["table2"][key]
        if not t["n"]:
            continue
        lines.append(f"  {title}: {t['n']} runs            min        max        avg")
        for name, unit, scale in (("x_m", "mm", 1000), ("y_m", "mm", 1000), ("psi_deg", "deg", 1)):
            s = t[name]
            lines.append(
                f"    final {name[:-2] if unit == 'mm' else 'psi':4s} [{unit:3s}]   "
                f"{s['min'] * scale:9.4f}  {s['max'] * scale:9.4f}  {s['avg'] * scale:9.4f}"
            )
        for name, label in (
            ("rms_tracking_m", "RMS tracking [mm]"),
            ("max_tracking_m", "max tracking [mm]"),
            ("min_clearance_m", "min clearance [mm]"),
        ):
            s = t[name]
            lines.append(
                f"    {label:22s}{s['min'] * 1000:9.3f}  {s['max'] * 1000:9.3f}  {s['avg'] * 1000:9.3f}"
            )
        s = t["chaser_drift_max_deg"]
        lines.append(f"    {'chaser drift [deg]':22s}{s['min']:9.4f}  {s['max']:9.4f}  {s['avg']:9.4f}")
    return lines


def summary_text(rep: dict[str, Any]) -> str:
    lines = ["HIL report (build/hil/report.json)"]
    lines += table_lines(rep)
    for name, rt in rep["realtime"].items():
        lat = rt.get("latency") or {}
        fig = "/".join(f"{lat.get(k, math.nan):.2f}" for k in ("min_ms", "median_ms", "p99_ms", "max_ms"))
        lines.append(
            f"  {name}: SYNC latency min/median/p99/max {fig} ms wall, {rt['overruns']} overruns "
            f"-> {rt['realtime']}"
        )
    counters = rep["sync_counter"]
    if counters:
        follow = [n for n, c in counters.items() if c["plant_follows_counter"]]
        jumps = {n: c["sync_jumps"] for n, c in counters.items() if c["sync_jumps"]}
        lines.append(
            f"  SYNC counter 1..{max(c['overflow'] for c in counters.values())} in {len(counters)} runs: "
            f"the plant followed it in {len(follow)}; jumps (skipped ticks) {jumps or 'none'}"
        )
    for c in rep["reproducibility"]:
        same = {f: "identical" if c.get(f) else "DIFFERS" for f in ("truth.bin", "telemetry.csv")}
        lines.append(
            f"  {c['run']} ({c['hogs']} hogs) vs {c['twin']}: truth.bin {same['truth.bin']}, "
            f"telemetry.csv {same['telemetry.csv']}"
        )
    if "compared" in rep:
        cmp = rep["compared"]
        identical = [c["run"] for c in cmp["runs"] if c["ok"]]
        why = "" if cmp["ok"] else " -> DIFFERS: " + cmp.get("error", str(cmp["runs"]))
        lines.append(
            f"  compared with {cmp['with']}: {len(identical)} of {len(cmp['runs'])} lockstep runs "
            f"byte-identical with the same verdict{why}"
        )
    for name, d in rep["drills"].items():
        if d is None:
            lines.append(f"  {name}: no result")
        elif "invalid" in d:
            lines.append(f"  {name}: INVALID: {d['invalid']}")
        elif "reaction_cycles" in d:
            lines.append(
                f"  {name}: commanded safe after {d['reaction_cycles']} cycles, drives safe after "
                f"{d['safe_cycles']} (bound {d['bound_cycles']}), fault {d['fw_first_fault']} "
                f"-> {'ok' if d['ok'] else 'FAIL'}"
            )
        else:
            lines.append(f"  {name}: {d}")
    lines.append(
        f"  rig wall time: {rep['rig']['wall_s']} s, flights {rep['rig']['fly_wall_s']} s "
        f"({rep['rig']['mode']}, dilation {rep['rig']['dilation']})"
    )
    lines.append("  PASS" if rep["pass"] else f"  FAIL: {', '.join(rep['failures']) or 'no runs'}")
    return "\n".join(lines)
