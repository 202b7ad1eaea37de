"""The scenario's robot model against the firmware's (HELLO_REPLY robot): every robot_* key compared."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from host import fwconfig
from host._shared import ffi, lib

# Equal when |firmware - scenario| <= ABS_TOL + REL_TOL * max(|firmware|, |scenario|): the values are
# typed in by people in two files (scenario TOML, ovf-fw.conf), so decimal rounding in the
# seventh significant digit is the same robot; anything larger is another robot.
REL_TOL = 1e-6
ABS_TOL = 1e-9


def _keyed(p: Any) -> dict[str, float]:
    """robot_* key -> value of an ffd_params, named by the firmware's configuration table."""
    c = fwconfig.defaults()
    c.robot = p[0]
    return {k: float(v) for k, v in fwconfig.values(c).items() if k.startswith("robot_")}


def firmware_params(robot: Sequence[float]) -> Any | None:
    """The ffd_params the firmware reported (None if it has none configured: NaN)."""
    if len(robot) != lib.LINK_ROBOT_VALUES or not all(math.isfinite(v) for v in robot):
        return None
    p = ffi.new("ffd_params *")
    ffi.memmove(p, ffi.new("double[]", list(robot)), ffi.sizeof("ffd_params"))
    return p


def mismatches(firmware: Any, scenario: Any) -> list[tuple[str, float, float]]:
    """(key, firmware value, scenario value) of every robot_* key outside the tolerance."""
    fw, sc = _keyed(firmware), _keyed(scenario)
    out = []
    for k, a in fw.items():
        b = sc[k]
        if not abs(a - b) <= ABS_TOL + REL_TOL * max(abs(a), abs(b)):
            out.append((k, a, b))
    return out
