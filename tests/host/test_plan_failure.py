"""Unreachable targets fail cleanly: exit status 1, the reason and closest approach, no CSV left behind."""

from __future__ import annotations

from pathlib import Path

import pytest
from plan_helpers import paper_data, run_host, write_scenario


def _plan(tmp_path: Path, target: list[float], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, Path]:
    data = paper_data()
    data["target"]["position"] = target
    src = write_scenario(tmp_path, data)
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    status, stdout, stderr = run_host(["plan", str(src), "-o", str(out_dir / "traj.csv")], capsys)
    assert stdout == ""
    return status, stderr, out_dir


def test_out_of_reach_target_exits_1_without_csv(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    status, stderr, out_dir = _plan(tmp_path, [2.5, 0.55], capsys)
    assert status == 1
    assert "no planner can reach the target: the target is out of reach from any chaser pose" in stderr
    assert stderr.count("\n") == 1
    assert list(out_dir.iterdir()) == []  # neither the CSV nor a temporary file


def test_target_inside_obstacle_exits_1(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    status, stderr, out_dir = _plan(tmp_path, [1.2, 0.55], capsys)
    assert status == 1
    assert "inside obstacles[0]" in stderr
    assert list(out_dir.iterdir()) == []
