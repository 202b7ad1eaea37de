"""The rig's runs: what each one flies (RunDef), the default table, and the rig's nominal timings."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

# HIL control rate and time dilation of the real-time flights (docs/hil.md, "Timing"): 100 Hz keeps a
# 16 s manoeuvre at 1600 cycles; the firmware's wall-clock period is dilation / rate, long enough for
# qemu-arm in a TCG guest plus the plant to finish every cycle.
HIL_RATE_HZ = 100
DILATION = {"direct": 4.0, "guest": 8.0}
START_AT_S = 3.0  # drills: fault injected this long after all drives reached Operation enabled
AFTER_FAULT_S = 1.0  # drills: nominal time recorded after the fault latched
# Lockstep (firmware/seam.h, docs/hil.md "Lockstep"): the plant holds the firmware's clock at these
# nominal times so that the rig's link commands take effect at a fixed tick: the upload at the first
# tick (the firmware is booting), the start command once it is idle (boot + first vision frames take
# well under 1 s), the end after the manoeuvre, the hold and the stop (track) or the drill.
HOLD_START_S = 2.0
HOLD_END_AFTER_S = 1.0  # track: after the trajectory's last sample + hold_after_end_s
DRILL_RECORD_S = START_AT_S + 1.0 + 5.0 + AFTER_FAULT_S  # drills: enabling, fault, its bound, after
LINK_RUNS = ("nominal-1", "drill-upload-cut")  # lockstep runs that upload and fetch the log over the link
KINDS = ("track", "drill", "upload-cut")  # what a run does: hil/rig/procedure.py, judged by hil/report


@dataclass
class RunDef:
    """One firmware run against the plant."""

    name: str
    kind: str  # one of KINDS
    seed: int
    feedforward: int = 1
    fault: dict[str, Any] | None = None
    dist: dict[str, Any] = field(default_factory=dict)
    clock: str = "lockstep"  # lockstep (simulator-released ticks) | realtime (the board's periodic clock)
    hogs: int = 0  # CPU-hog processes beside the flight (-1: one per CPU): the reproducibility twin
    mismatch: bool = False  # the plant flies the truth the campaign draws from seed (docs/campaign.md)

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"run {self.name}: kind {self.kind!r} is not one of {', '.join(KINDS)}")
        if self.clock not in ("lockstep", "realtime"):
            raise ValueError(f"run {self.name}: clock {self.clock!r} is not lockstep or realtime")


# The drills: (name, seed, injected fault, joint); each fault at START_AT_S (hil/sim.py FAULT_KINDS).
DRILLS: tuple[tuple[str, int, str, int], ...] = (
    ("drill-heartbeat-stop", 101, "heartbeat-stop", 1),
    ("drill-emcy", 102, "emcy", 0),
    ("drill-bus-quiet", 103, "bus-quiet", 0),
    ("drill-vision-freeze", 104, "vision-freeze", 0),
    ("drill-encoder-stick", 105, "encoder-stick", 1),
)
UPLOAD_CUT = RunDef("drill-upload-cut", "upload-cut", 106)
# Mismatch runs (the reality gap, docs/campaign.md): the campaign's truth of these seeds, its drift at
# release and camera bias; graded against the campaign's target (both end within it in the campaign
# of the rig's firmware configuration, `make campaign CAMPAIGN_ARGS=--rig`).
MISMATCH_SEEDS = (8, 13)


def default_runs(n: int, n_ff_off: int, drills: bool) -> list[RunDef]:
    """The real-time flight first (the machine is quietest then), the n nominal runs, the twin of
    nominal-2 beside one CPU hog per core (it must log byte for byte what nominal-2 logged), the
    feed-forward-off runs, the mismatch runs, the drills."""
    runs = [RunDef("realtime-1", "track", 1, clock="realtime")]
    runs += [RunDef(f"nominal-{i}", "track", i) for i in range(1, n + 1)]
    if n >= 2:
        runs.append(RunDef("repro-2", "track", 2, hogs=-1))
    runs += [RunDef(f"ff-off-{i}", "track", i, feedforward=0) for i in range(1, n_ff_off + 1)]
    runs += [RunDef(f"mismatch-{s}", "track", s, mismatch=True) for s in MISMATCH_SEEDS]
    if drills:
        runs += [
            RunDef(name, "drill", seed, fault={"kind": kind, "at_s": START_AT_S, "joint": joint})
            for name, seed, kind, joint in DRILLS
        ]
        runs.append(RunDef(UPLOAD_CUT.name, UPLOAD_CUT.kind, UPLOAD_CUT.seed))
    return runs
