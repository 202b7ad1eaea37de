"""Scenarios beyond the paper's, same coefficients, no tuning: above, in front, rotated, two obstacles."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from plan_helpers import ROOT, paper_data, write_scenario

from host.plan import collision, ovf, planner, scenario


def _obstacle(center: list[float], w: float, h: float, deg: float) -> dict[str, Any]:
    return {"center": center, "width": w, "height": h, "orientation_deg": deg}


PAPER_OBSTACLE = _obstacle([1.2, 0.55], 0.12, 0.22, 0.0)

# name, target position, target orientation (deg), obstacles
CASES: list[tuple[str, list[float], float, list[dict[str, Any]]]] = [
    ("above", [1.2, 0.76], -90.0, [PAPER_OBSTACLE]),
    ("in front", [1.06, 0.55], -90.0, [PAPER_OBSTACLE]),
    ("in front, facing it", [1.04, 0.55], 0.0, [PAPER_OBSTACLE]),
    ("below, from the side", [1.2, 0.36], 0.0, [PAPER_OBSTACLE]),
    ("behind, rotated 30 deg", [1.35, 0.55], -90.0, [_obstacle([1.2, 0.55], 0.12, 0.22, 30.0)]),
    ("behind, rotated 45 deg", [1.38, 0.5], -90.0, [_obstacle([1.2, 0.55], 0.12, 0.22, 45.0)]),
    ("behind, -60 deg", [1.35, 0.55], -60.0, [PAPER_OBSTACLE]),
    ("two obstacles", [1.35, 0.45], -90.0, [PAPER_OBSTACLE, _obstacle([1.45, 0.7], 0.1, 0.1, 0.0)]),
    ("large orientation change", [1.0, 0.9], 45.0, [PAPER_OBSTACLE]),
    ("half turn, free space", [0.9, 0.9], 90.0, []),
    ("behind, lower", [1.35, 0.45], -90.0, [PAPER_OBSTACLE]),
    ("behind, higher", [1.35, 0.65], -90.0, [PAPER_OBSTACLE]),
    ("behind, rotated -30 deg", [1.38, 0.55], -90.0, [_obstacle([1.2, 0.55], 0.12, 0.22, -30.0)]),
    ("behind, rotated 90 deg", [1.38, 0.55], -90.0, [_obstacle([1.2, 0.55], 0.12, 0.22, 90.0)]),
    ("above, near the right edge", [1.25, 0.78], -90.0, [PAPER_OBSTACLE]),
    ("above, tilted", [1.2, 0.8], -60.0, [PAPER_OBSTACLE]),
    (
        "two stacked",
        [1.35, 0.55],
        -90.0,
        [_obstacle([1.2, 0.5], 0.12, 0.12, 0.0), _obstacle([1.2, 0.35], 0.12, 0.12, 0.0)],
    ),
    ("two, one high above", [1.35, 0.55], -90.0, [PAPER_OBSTACLE, _obstacle([1.2, 1.15], 0.3, 0.1, 0.0)]),
    ("behind, turned 20 deg", [1.36, 0.6], -60.0, [PAPER_OBSTACLE]),
]


def _scenario(tmp_path: Path, target: list[float], psi: float, obstacles: list[dict[str, Any]]) -> Path:
    data = paper_data()
    data["target"] = {"position": target, "orientation_deg": psi}
    data["obstacles"] = obstacles
    if not obstacles:
        del data["obstacles"]
    return write_scenario(tmp_path, data)


@pytest.mark.parametrize(("name", "target", "psi", "obstacles"), CASES, ids=[c[0] for c in CASES])
def test_plans_collision_free_to_the_target(
    name: str, target: list[float], psi: float, obstacles: list[dict[str, Any]], tmp_path: Path
) -> None:
    s = scenario.load(_scenario(tmp_path, target, psi, obstacles))
    p = planner.plan(s)
    ex, ey, epsi = p.flight.final_err
    assert math.hypot(ex, ey) < 2e-4, name
    assert abs(math.degrees(epsi)) < 0.02, name
    if obstacles:
        assert p.flight.min_clearance > 0.0, name
        for o in s.obstacles:
            assert min(collision.clearance_to(s.params(), q, o) for q in p.flight.q[::4]) > 0.0
    # The output starts at the initial state and ends at rest.
    assert np.allclose(p.flight.q[0], s.q0)
    assert np.allclose(p.flight.reference[-1, 3:], 0.0, atol=1e-12)


def test_gamma_sets_follow_eq_18() -> None:
    # eq. (18) for m = 2: z = 1..4 -> (-1,-1), (1,-1), (-1,1), (1,1)
    assert [ovf.gamma_set(z, 2) for z in range(1, 5)] == [(-1, -1), (1, -1), (-1, 1), (1, 1)]
    sets = {ovf.gamma_set(z, 3) for z in range(1, 9)}
    assert len(sets) == 8


@pytest.mark.parametrize("path", sorted((ROOT / "scenarios").glob("*.toml")), ids=lambda p: p.stem)
def test_every_shipped_scenario_plans(path: Path) -> None:
    s = scenario.load(path)
    p = planner.plan(s)
    assert math.hypot(*p.flight.final_err[:2]) < 2e-4
    assert not s.obstacles or p.flight.min_clearance > 0.002


def test_margin_inflates_the_field_so_the_band_lies_outside_the_safe_zone(tmp_path: Path) -> None:
    """The field is computed against the obstacles grown by the margin: the path keeps the margin and
    passes at about the unmargined clearance beyond it (7.1 mm at margin 0), with OVF alone."""
    for margin in (0.0075, 0.02):
        data = paper_data()
        data["planner"] = {"margin": margin}
        p = planner.plan(scenario.load(write_scenario(tmp_path, data, "m")), planner="ovf")
        assert p.attempt.setting.planner == "ovf"
        assert margin < p.flight.min_clearance < margin + 0.02
        assert margin < p.attempt.min_clearance < margin + 0.02
