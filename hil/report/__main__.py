"""`python -m hil.report --out DIR`: report.json of the flights in DIR (the rig's report step)."""

import argparse
import sys
from pathlib import Path

from hil.paths import OUT
from hil.report.build import main

ap = argparse.ArgumentParser(prog="python -m hil.report", description=__doc__)
ap.add_argument("--out", type=Path, default=OUT)
ap.add_argument("--rig-wall", type=float, default=None, help="the rig's wall time (s), for the report")
ap.add_argument("--compare", type=Path, default=None, help="every lockstep run must match the run of DIR too")
a = ap.parse_args()
sys.exit(main(a.out, rig_wall_s=a.rig_wall, compare=a.compare))
