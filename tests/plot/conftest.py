"""Fixtures of the plot tests: the paper plan, and real firmware logs of it flown by tests/plot/fw_fly."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from host.cli import main
from host.link import trajcsv

ROOT = Path(__file__).resolve().parents[1].parent
FW_FLY = ROOT / "build/native/tests/plot/fw_fly"
PAPER = ROOT / "scenarios/paper.toml"
# Table-tilt directions of the flown runs (deg): the disturbance differs from run to run.
TILTS = (0.0, 120.0, 240.0)


@pytest.fixture(scope="session")
def flown(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[Path]]:
    """(the planned trajectory CSV, the telemetry logs of its runs) as `host plan` and `host log` give."""
    subprocess.run(["make", "-s", "-C", str(ROOT), str(FW_FLY.relative_to(ROOT))], check=True)
    work = tmp_path_factory.mktemp("flown")
    traj = work / "traj.csv"
    assert main(["plan", str(PAPER), "-o", str(traj)]) == 0
    table = trajcsv.read_csv(traj)
    image = work / "traj.bin"
    image.write_bytes(trajcsv.encode_image(table, trajcsv.sample_rate(table, traj)))
    logs = []
    for i, tilt in enumerate(TILTS, 1):
        log = work / f"run-{i}.csv"
        subprocess.run([str(FW_FLY), str(image), str(log), f"{tilt}"], check=True)
        logs.append(log)
    return traj, logs
