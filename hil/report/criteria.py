"""The HIL rig's pass criteria (written into report.json) and the paper's Table 2 to set beside them."""

from __future__ import annotations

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
    "realtime": "graded as a tracking run; a miss after overruns is reported as degraded",
    "reproducibility": "a run flown beside CPU hogs logs byte for byte what its twin logged",
    "sync_counter": "the plant advanced on each SYNC by the periods its drives counted (CiA 301 counter)",
    "can_log": "every run's bus in candump -L format (can.log) with NMT, SYNC, RPDO and TPDO frames and "
    "every SYNC the plant took, none lost by the recorder",
    "mismatch": "a run against the campaign's truth of its seed (docs/campaign.md): graded on the plant's "
    "truth against the campaign's target (the same tolerance), no fault, no collision; not in table2",
}
