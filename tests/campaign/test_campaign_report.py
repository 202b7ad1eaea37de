"""campaign.report on made-up runs: target judgement, percentiles, faults, worst seeds, sensitivity, check."""

from __future__ import annotations

import math
import random
from typing import Any

from campaign import report

NAMES = ("mass_chaser", "vision_bias_x", "drift_vx")


def run(seed: int, ex_mm: float, ey_mm: float, ep_deg: float, **kw: Any) -> dict[str, Any]:
    r: dict[str, Any] = {
        "seed": seed,
        "completed": True,
        "faults": [],
        "collision": False,
        "plant_status": 0,
        "final_error": [ex_mm * 1e-3, ey_mm * 1e-3, math.radians(ep_deg)],
        "rms_tracking_m": 0.003,
        "min_clearance_m": 0.009,
        "drawn": dict.fromkeys(NAMES, 0.0),
    }
    r.update(kw)
    return r


def test_within_target_is_on_every_axis_and_needs_a_clean_run() -> None:
    assert report.within(run(0, 1.99, -1.99, 0.199))
    assert not report.within(run(0, 2.01, 0, 0))
    assert not report.within(run(0, 0, -2.01, 0))
    assert not report.within(run(0, 0, 0, -0.201))
    assert not report.within(run(0, 0, 0, 0, faults=["tracking"]))
    assert not report.within(run(0, 0, 0, 0, collision=True))
    assert not report.within(run(0, 0, 0, 0, completed=False))


def test_build_counts_percentiles_and_worst() -> None:
    runs = [run(i, 0.01 * i, -0.02 * i, 0.001 * i) for i in range(100)]
    runs[7] = run(7, 0.1, 0.1, 0.01, faults=["singular"], completed=False)
    runs[9] = run(9, 0.1, 0.1, 0.01, collision=True, min_clearance_m=-0.001)
    rep = report.build("s.toml", runs)
    assert tuple(rep) == report.KEYS
    # |ey| = 0.02 i mm exceeds 2 mm from i = 101: every clean run is within, 7 and 9 are not.
    assert rep["within_target"] == 98
    assert rep["collisions"] == 1
    assert rep["faults"] == {"singular": 1}
    fe = rep["final_error"]["y_mm"]
    assert fe["max"] == max(abs(-0.02 * i) for i in range(100) if i not in (7, 9))
    assert fe["p50"] <= fe["p95"] <= fe["p99"] <= fe["max"]
    assert rep["worst_seeds"][:2] in ([7, 9], [9, 7])
    assert rep["worst_seeds"][2] == 99
    assert rep["min_clearance_mm"]["min"] == -1.0
    assert report.check(rep, 100) == []


def test_sensitivity_finds_the_drawn_value_that_explains_an_error() -> None:
    rng = random.Random(4)
    runs = []
    for i in range(400):
        b, m, d = rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-1, 1)
        # x error follows the camera bias, psi the drift; y is noise.
        r = run(i, -b + 0.05 * rng.gauss(0, 1), 0.3 * rng.gauss(0, 1), 0.1 * d)
        r["drawn"] = {"mass_chaser": m, "vision_bias_x": b, "drift_vx": d}
        runs.append(r)
    s = report.sensitivity(runs)
    assert s["vision_bias_x"]["x_mm"] < -0.99
    assert s["drift_vx"]["psi_deg"] > 0.99
    assert abs(s["mass_chaser"]["x_mm"]) < 0.15
    assert all(abs(s[n]["y_mm"]) < 0.15 for n in NAMES)


def test_sensitivity_leaves_out_values_never_drawn() -> None:
    runs = [run(i, 0.1 * i, 0, 0) for i in range(10)]
    for i, r in enumerate(runs):
        r["drawn"]["drift_vx"] = float(i)
    assert set(report.sensitivity(runs)) == {"drift_vx"}


def test_check_reports_what_is_wrong() -> None:
    rep = report.build("s.toml", [run(i, 0.1, 0.1, 0.01) for i in range(5)])
    assert report.check(rep, 5) == []
    assert any("runs 5 != 6" in b for b in report.check(rep, 6))
    bad = dict(rep)
    bad["extra"] = 1
    assert report.check(bad, 5) and "keys" in report.check(bad, 5)[0]
    broken = {**rep, "final_error": {**rep["final_error"], "x_mm": {"p50": 2, "p95": 1, "p99": 3, "max": 4}}}
    assert any("not ordered" in b for b in report.check(broken, 5))
