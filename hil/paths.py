"""Where the HIL rig finds its inputs and puts its results (one place for the rig and the report)."""

from __future__ import annotations

import os
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
OUT = REPO / "build" / "hil"
FW_BIN = Path(os.environ.get("HIL_FW_BIN", str(REPO / "build" / "arm" / "firmware" / "ovf-fw")))
SCENARIO = REPO / "scenarios" / "paper.toml"
