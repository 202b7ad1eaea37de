"""HIL report (`python -m hil.rig report`): every flown run judged from its files into report.json."""

from hil.report.build import main
from hil.report.runfiles import load_truth

__all__ = ["load_truth", "main"]
