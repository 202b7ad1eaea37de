"""Entry point of `python -m hil.rig` (steps prepare | fly | report | all)."""

import sys

from hil.rig.cli import main

sys.exit(main())
