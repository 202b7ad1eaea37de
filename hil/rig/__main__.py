"""Entry point of `python -m hil.rig` (steps prepare | fly | fly-one | report | all)."""

import sys

from hil.rig.cli import main

sys.exit(main())
