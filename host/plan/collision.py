"""Collision checks of the planner through the C core (host/chelper/clearance.c): clearances at one state."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from host._shared import ffi, lib
from host.dynamics import Params, Rect

Array = npt.NDArray[np.float64]


def clearance_to(params: Params, q: tuple[float, ...] | Array, obstacle: Rect) -> float:
    """Smallest distance between the three links at q and one obstacle."""
    r = ffi.new("ffd_rect[1]")
    obstacle.fill_c(r[0])
    qa = np.ascontiguousarray(q, dtype=np.float64)
    return float(lib.ovf_clearance(params.c, r, 1, ffi.from_buffer("double[]", qa)))
