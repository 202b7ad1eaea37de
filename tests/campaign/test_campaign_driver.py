"""campaign-run on the planned paper trajectory: seeded, reproducible, split alike; physics of the truth."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from campaign import report
from campaign.prepare import DRIVER, REPO, Prepared, prepare
from campaign.runner import Run, run_seeds

SCENARIO = REPO / "scenarios" / "paper.toml"


@pytest.fixture(scope="module")
def prep(tmp_path_factory: pytest.TempPathFactory) -> Prepared:
    assert DRIVER.is_file(), f"{DRIVER} not built: make {DRIVER.relative_to(REPO)}"
    return prepare(SCENARIO, tmp_path_factory.mktemp("campaign"))


def one(prep: Prepared, seed: int, *extra: str) -> Run:
    runs = run_seeds(prep, [seed], extra, jobs=1)
    return runs[0]


def test_same_seed_same_run_whatever_the_split(prep: Prepared) -> None:
    a = run_seeds(prep, range(3, 7), jobs=1)
    b = run_seeds(prep, range(3, 7), jobs=3)
    assert [r["seed"] for r in a] == [3, 4, 5, 6]
    assert a == b
    assert a[0] != a[1]
    for r in a:
        assert r["completed"] and r["start_result"] == 0 and r["plant_status"] == 0
        # Started, tracked the 16 s trajectory and its 2 s hold in simulated time.
        assert r["t_end_s"] == pytest.approx(18.0, abs=0.1)


def test_no_uncertainty_draws_nothing(prep: Prepared) -> None:
    r = one(prep, 5, "--without", "mismatch")
    assert all(v == 0.0 for v in r["drawn"].values())
    assert len(r["drawn"]) == 28


def test_camera_bias_moves_the_true_end_by_minus_the_bias(prep: Prepared) -> None:
    """The loop drives the biased view onto the target, so the true gripper ends off by -bias (rigid about
    the target), while what the firmware sees stays as it was."""
    big = ("--set", "vision_bias_m=0.005", "--set", "vision_bias_rad=0.01")
    for seed in (0, 1):
        base = one(prep, seed, "--set", "mm_effects=0")
        biased = one(prep, seed, "--set", "mm_effects=256", *big)
        d = biased["drawn"]
        bias = (d["vision_bias_x"], d["vision_bias_y"], d["vision_bias_psi"])
        assert max(abs(b) for b in bias[:2]) > 0.001
        for k in range(3):
            shift = biased["final_error"][k] - base["final_error"][k]
            assert shift == pytest.approx(-bias[k], abs=2e-4 if k < 2 else 5e-4)
            assert biased["final_seen"][k] == pytest.approx(
                base["final_seen"][k], abs=2e-4 if k < 2 else 5e-4
            )


def test_cli_writes_a_report_that_checks(prep: Prepared, tmp_path: Path) -> None:
    out = tmp_path / "c"
    cmd = [
        sys.executable,
        "-m",
        "campaign",
        "run",
        "--runs",
        "4",
        "--out",
        str(out),
        "--quiet",
        "--no-figures",
    ]
    p = subprocess.run(cmd, capture_output=True, text=True, check=False, cwd=REPO)
    assert p.returncode == 0, p.stderr
    rep = json.loads((out / "report.json").read_text())
    assert report.check(rep, 4) == []
    assert len((out / "runs.jsonl").read_text().splitlines()) == 4
    chk = [sys.executable, "-m", "campaign", "check", str(out / "report.json"), "--runs", "5"]
    p = subprocess.run(chk, capture_output=True, text=True, check=False, cwd=REPO)
    assert p.returncode == 1 and "runs 4 != 5" in p.stderr


def test_bad_input_is_exit_2_with_one_line(prep: Prepared) -> None:
    p = subprocess.run(
        [str(DRIVER), *prep.driver_args(), "--set", "no_such_key=1"], capture_output=True, text=True
    )
    assert p.returncode == 2 and "no_such_key" in p.stderr
    p = subprocess.run(
        [str(DRIVER), *prep.driver_args(), "--without", "gravity"], capture_output=True, text=True
    )
    assert p.returncode == 2 and "gravity" in p.stderr
    p = subprocess.run(
        [sys.executable, "-m", "campaign", "run", "--scenario", "nope.toml"],
        capture_output=True,
        text=True,
        cwd=REPO,
    )
    assert p.returncode == 2 and "nope.toml" in p.stderr and "Traceback" not in p.stderr


def test_firmware_keys_over_the_boards(tmp_path: Path) -> None:
    """--fw / --rig: the key replaces the board's line (a key is set once), the firmware's parser
    refuses a bad one, and the trajectory is planned at the configured control rate."""
    from campaign import cli
    from campaign.prepare import firmware_config
    from hil import fwconf
    from host.errors import UsageError
    from host.link import trajcsv

    text = firmware_config({"hold_integral": "1", "rate_hz": "100"})
    vals = fwconf.parse(text)
    assert vals["hold_integral"] == "1" and fwconf.num(vals, "rate_hz") == 100.0
    assert sum(ln.split("=")[0].strip() == "rate_hz" for ln in text.splitlines()) == 1
    with pytest.raises(UsageError, match="no_such_key"):
        firmware_config({"no_such_key": "1"})
    with pytest.raises(UsageError, match="rate_hz"):
        firmware_config({"rate_hz": "5"})
    args = cli.parser().parse_args(["run", "--rig", "--fw", "gc_per_s=3"])
    keys = cli.firmware_keys(args)
    assert keys["gc_per_s"] == "3" and "joint1_kp_Nm_per_rad" in keys and int(keys["rate_hz"]) < 500
    with pytest.raises(UsageError, match="scenario"):
        cli.firmware_keys(cli.parser().parse_args(["run", "--fw", "robot_chaser_mass_kg=1"]))
    prep = prepare(SCENARIO, tmp_path, {"rate_hz": "100"})
    table = trajcsv.read_csv(tmp_path / "traj.csv")
    assert trajcsv.sample_rate(table, tmp_path / "traj.csv") == pytest.approx(100.0)
    assert fwconf.num(fwconf.load(prep.config), "rate_hz") == 100.0
