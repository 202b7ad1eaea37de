"""What is on a HIL run's bus: its can.log (`candump -L`, recorded by hil/canlog.py), read with python-can."""

from __future__ import annotations

import io
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can

from hil import fwconf
from hil.sim import LOCKSTEP_COB_ID

COB_NMT = 0x000
# CiA 301 function codes (bits 10..7 of an 11-bit COB-id) of the frames that are not configured ids.
FC_EMCY, FC_SDO_TX, FC_SDO_RX, FC_HEARTBEAT = 0x080, 0x580, 0x600, 0x700
# A run's bus log must show the master's network management, its SYNC and both PDO directions.
REQUIRED = ("nmt", "sync", "rpdo", "tpdo")
# candump -d: "DROPCOUNT: dropped 3 CAN frames on 'vcan0' socket (total drops 7)" (SO_RXQ_OVFL)
DROPCOUNT = re.compile(r"^DROPCOUNT: .*\(total drops (\d+)\)")


def classify(cfg: dict[str, str]) -> Callable[[int], str]:
    """The kind of a frame by its COB-id, with the ids of the run's firmware configuration."""
    named = {COB_NMT: "nmt", fwconf.integer(cfg, "sync_cob_id"): "sync", LOCKSTEP_COB_ID: "lockstep-release"}
    for j in (1, 2, 3):
        named[fwconf.integer(cfg, f"joint{j}_rpdo_cob_id")] = "rpdo"
        named[fwconf.integer(cfg, f"joint{j}_tpdo_cob_id")] = "tpdo"
    by_function = {FC_EMCY: "emcy", FC_SDO_TX: "sdo-tx", FC_SDO_RX: "sdo-rx", FC_HEARTBEAT: "heartbeat"}

    def kind(cob: int) -> str:
        return named.get(cob) or by_function.get(cob & 0x780, "other")

    return kind


def summary(path: Path, cfg: dict[str, str]) -> dict[str, Any]:
    """Frames per kind in a candump -L log (python-can's log reader), and whether the required are there."""
    kind = classify(cfg)
    counts: dict[str, int] = {}
    counters: list[int] = []  # the SYNCs' CiA 301 counter bytes
    first = last = None
    text = path.read_text()
    complete = text[: text.rfind("\n") + 1]  # a line cut off by a killed candump is not a frame
    lines = complete.splitlines(keepends=True)
    frames = [ln for ln in lines if ln.startswith("(")]  # candump's own remarks are not frames
    drops = [int(m.group(1)) for ln in lines if (m := DROPCOUNT.match(ln))]
    with can.CanutilsLogReader(io.StringIO("".join(frames))) as reader:
        for msg in reader:
            if msg.is_error_frame:
                k = "error"
            else:
                k = "other" if msg.is_extended_id else kind(int(msg.arbitration_id))
            counts[k] = counts.get(k, 0) + 1
            if k == "sync" and msg.dlc == 1:
                counters.append(int(msg.data[0]))
            first = msg.timestamp if first is None else first
            last = msg.timestamp
    missing = [k for k in REQUIRED if not counts.get(k)]
    return {
        "path": path.name,
        "torn_tail": len(complete) != len(text),
        "other_lines": len(lines) - len(frames),
        "frames": sum(counts.values()),
        "by_kind": dict(sorted(counts.items())),
        "wall_s": None if first is None or last is None else round(last - first, 6),
        "sync_counter": {
            "syncs_with_counter": len(counters),
            "min": min(counters, default=None),
            "max": max(counters, default=None),
        },
        "missing": missing,
        "ok": not missing,
        # frames the recorder's socket queue overflowed with (candump -d): the log is incomplete
        "dropped": max(drops, default=0),
    }
