"""Judging a drill (a fault injected mid-flight) and the upload-cut run: reaction, safe state, fault named."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from hil import fwconf
from hil.report.runfiles import (
    FAULT_REACTION,
    OP_ENABLED,
    Array,
    drives_enabled,
    load_sim,
    load_truth,
    per_drive,
)
from hil.report.track import gripper_path, min_clearance
from host.link import framing
from host.plan.scenario import Scenario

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


def reaction(tr: Array, ix: dict[str, int], k_inj: int, period: float) -> dict[str, Any]:
    """Cycles from the injection until the firmware commanded safe and until the drives were safe."""
    k = tr[:, ix["k"]].astype(int)
    cw, pm = per_drive(tr, ix, "cw").astype(int), per_drive(tr, ix, "permille")
    st, tau = per_drive(tr, ix, "state"), per_drive(tr, ix, "tau_cmd")
    after = k >= k_inj
    # what the firmware commands: quick stop with zero torque to every drive (a faulted drive counts)
    commanded = np.all(((cw & 0x0086) == CW_QUICK_STOP) & (pm == 0) | (st >= FAULT_REACTION), axis=1)
    # what the drives do: none in Operation enabled, zero torque demanded
    safe = np.all((st != OP_ENABLED) & (tau == 0.0), axis=1)

    def first(mask: Any) -> int | None:
        m = mask & after
        return int(k[int(np.argmax(m))] - k_inj) if m.any() else None

    out: dict[str, Any] = {"reaction_cycles": first(commanded), "safe_cycles": first(safe)}
    if out["safe_cycles"] is not None:
        k_safe = k_inj + out["safe_cycles"]
        out["stays_safe"] = bool(np.all(tau[k >= k_safe] == 0.0))
        out["safe_nominal_s_recorded"] = float((k[-1] - k_safe) * period)
    else:
        out["stays_safe"] = False
    return out


def drill_deviation(
    out: dict[str, Any], tr: Array, ix: dict[str, int], k_inj: int, ref: Array, sc: Scenario
) -> None:
    """How far the true gripper strayed from the reference until the drives were safe, and clearance."""
    k = tr[:, ix["k"]].astype(int)
    q = per_drive(tr, ix, "q")
    enabled = drives_enabled(tr, ix)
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


def firmware_faults(out: dict[str, Any], stend: dict[str, Any], kind: str, k_inj: int) -> None:
    """The faults the firmware reported at the end, the ones expected, and whether one came too early."""
    out["fw_faults"] = framing.fault_names(int(stend.get("faults", 0)))
    out["fw_first_fault"] = framing.fault_names(int(stend.get("first_fault", 0)))
    out["expected_fault"] = sorted(DRILL_EXPECTS[kind])
    # A fault that latched before the injection (the firmware's cycle n sends SYNC n, the plant's k)
    # makes the drill meaningless: an invalid run, never a pass.
    fault_cycle = stend.get("fault_cycle")
    if stend.get("first_fault") and fault_cycle is not None and int(fault_cycle) < k_inj:
        out["invalid"] = (
            f"fault {out['fw_first_fault']} latched at cycle {int(fault_cycle)}, before the injection at "
            f"SYNC {k_inj}: the drill was not exercised"
        )


def analyse_drill(
    run_dir: Path,
    res: dict[str, Any],
    cfg: dict[str, str],
    ref: Array | None = None,
    sc: Scenario | None = None,
) -> dict[str, Any]:
    """A drill's figures and verdict (ok); with ref and sc also the deviation and clearance until safe."""
    ix, tr = load_truth(run_dir)
    sim = load_sim(run_dir)
    f = sim["faults"][0] if sim["faults"] else None
    if f is None or f["k_injected"] is None:
        return {"error": "the fault was never injected (drives not enabled?)"}
    period = float(sim["period_s"])
    k_inj = int(f["k_injected"])
    out: dict[str, Any] = {"kind": f["kind"], "joint": f["joint"], "k_injected": k_inj}
    out |= reaction(tr, ix, k_inj, period)
    out["bound_cycles"] = drill_bound(f["kind"], 1.0 / period, cfg, res.get("disturbances", {}))
    out["reaction_ms"] = None if out["reaction_cycles"] is None else out["reaction_cycles"] * period * 1000
    firmware_faults(out, res.get("status_end") or {}, f["kind"], k_inj)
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
    """An upload cut off mid-way must fail, leave the previous trajectory intact and flyable, end safe."""
    ix, tr = load_truth(run_dir)
    st, tau = per_drive(tr, ix, "state"), per_drive(tr, ix, "tau_cmd")
    out = {
        "cut_upload_failed": res.get("cut_upload_rc") not in (0, None),
        "previous_intact": bool(res.get("previous_intact")),
        "previous_flew_after_cut": bool(np.any(drives_enabled(tr, ix))),
        "ends_safe": bool(np.all(st[-1] != OP_ENABLED) and np.all(tau[-1] == 0.0)),
    }
    out["ok"] = all(out.values()) and res.get("fw_rc") in (0, None)
    return out


def judge_drill(
    entry: dict[str, Any], rd: Path, res: dict[str, Any], cfg: dict[str, str], ref: Array, sc: Scenario
) -> None:
    """A drill run's entry: its analysis, ok and why it is invalid, if it is."""
    entry["drill"] = analyse_drill(rd, res, cfg, ref, sc)
    entry["ok"] = entry["drill"]["ok"]
    entry["invalid"] = entry["drill"].get("invalid")


def judge_upload_cut(
    entry: dict[str, Any], rd: Path, res: dict[str, Any], cfg: dict[str, str], ref: Array, sc: Scenario
) -> None:
    """The upload-cut run's entry."""
    entry["drill"] = analyse_upload_cut(rd, res)
    entry["ok"] = entry["drill"]["ok"]
