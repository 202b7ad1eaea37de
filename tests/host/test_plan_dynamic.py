"""The dynamic-loop option (eqs. 21-22-4, finite g_u): the printed g_v collides, a scaled one plans."""

from __future__ import annotations

import dataclasses
import math

from plan_helpers import PAPER

from host._shared import lib
from host.plan import collision, config, ovf, planner, scenario


def test_printed_gain_collides_within_tens_of_ms() -> None:
    """g_v = 1, g_u = 3.125 as printed: ~250 m/s asked of the gripper, the arm hits the obstacle at once."""
    s = scenario.load(PAPER)
    for z in (1, 2):
        for h in (1e-3, 1e-4):
            a = ovf.run(s, z, ovf.Setting("dynamic", 1.0, h, 1e-3, 2e-3), max_steps=int(0.5 / h))
            assert not a.reached
            # Within a millimetre of the obstacle (or through it) in the first 60 ms.
            first = a.path[: int(0.06 / h) + 1]
            clear = min(collision.clearance_to(s.params(), q, s.obstacles[0]) for q in first[:, :6])
            assert clear < 1e-3, (z, h, clear)
            assert a.outcome in (lib.OVF_COLLISION, lib.OVF_NUMERIC) or a.min_clearance < 1e-3


def test_kinematic_path_does_not_depend_on_gv() -> None:
    s = scenario.load(PAPER)
    setting = planner.settings_for("kinematic")[0]
    a = ovf.run(s, 1, setting)
    scaled = dataclasses.replace(s, ovf={**s.ovf, "gv": 1e-3})
    b = ovf.run(scaled, 1, setting)
    assert a.steps == b.steps
    assert abs(a.path[:, 6:9] - b.path[:, 6:9]).max() < 1e-9


def test_dynamic_option_plans_the_paper_scenario() -> None:
    p = planner.plan(scenario.load(PAPER), mode="dynamic")
    assert p.attempt.setting.mode == "dynamic"
    ex, ey, epsi = p.flight.final_err
    # The dynamic loop stops at its (Table-2-level) tolerance.
    assert math.hypot(ex, ey) <= config.DYNAMIC_TOL_POSITION * 1.01
    assert abs(epsi) <= config.DYNAMIC_TOL_ORIENTATION * 1.01
    assert abs(ex) < 0.0008 and abs(ey) < 0.0018 and abs(math.degrees(epsi)) < 0.1319
    assert p.flight.min_clearance > 0.002
