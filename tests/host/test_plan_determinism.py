"""Determinism: two plans of one scenario give byte-identical CSV files (in-process and in a new process)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from plan_helpers import PAPER, ROOT, run_host


def test_two_runs_give_identical_bytes(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    a, b, c = tmp_path / "a.csv", tmp_path / "b.csv", tmp_path / "c.csv"
    assert run_host(["plan", str(PAPER), "-o", str(a)], capsys)[0] == 0
    assert run_host(["plan", str(PAPER), "-o", str(b)], capsys)[0] == 0
    done = subprocess.run(
        [sys.executable, "-m", "host.cli", "plan", str(PAPER), "-o", str(c)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    assert a.read_bytes() == b.read_bytes() == c.read_bytes()


def test_rate_option_changes_only_the_sampling(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "r.csv"
    assert run_host(["plan", str(PAPER), "-o", str(out), "--rate", "100"], capsys)[0] == 0
    lines = [ln for ln in out.read_text().splitlines() if not ln.startswith("#")]  # not the provenance lines
    assert len(lines) == 1 + 16 * 100 + 1
    assert lines[-1].startswith("16.000000000,")


@pytest.mark.parametrize("rate", ["1", "7", "2000"])
def test_low_and_high_rates_stay_accurate(
    rate: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Low output rates are sub-stepped internally: the last row is still the target."""
    out = tmp_path / "r.csv"
    status, _, stderr = run_host(["plan", str(PAPER), "-o", str(out), "--rate", rate], capsys)
    assert status == 0, stderr
    rows = [ln for ln in out.read_text().splitlines() if not ln.startswith("#")]  # not the provenance lines
    assert len(rows) == 2 + 16 * int(rate)
    last = [float(v) for v in rows[-1].split(",")]
    assert last[0] == 16.0
    assert abs(last[1] - 1.35) < 2e-4 and abs(last[2] - 0.55) < 2e-4
