"""HIL report (`python -m hil.rig report`): every flown run judged from its files into report.json."""

from hil.report.build import main

__all__ = ["main"]
