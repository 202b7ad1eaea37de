"""Helpers of the planner tests: the paper scenario as a dict, a small TOML writer, `host` run in-process."""

from __future__ import annotations

import copy
import math
import tomllib
from pathlib import Path
from typing import Any

import pytest

from host import cli

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "scenarios" / "paper.toml"


def paper_data() -> dict[str, Any]:
    """A fresh copy of scenarios/paper.toml as a dict."""
    return copy.deepcopy(tomllib.loads(PAPER.read_text()))


def ovf_stalls_data() -> dict[str, Any]:
    """The paper system with a target low beside a small obstacle, where OVF's field stalls or runs a
    link into the obstacle for every gamma set and setting, while the fallback planner plans it."""
    data = paper_data()
    data["target"] = {"position": [0.84, 0.36], "orientation_deg": -147.0}
    data["obstacles"] = [{"center": [0.94, 0.54], "width": 0.056, "height": 0.127, "orientation_deg": 0.0}]
    data["planner"] = {"margin": 0.01}
    return data


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {v!r} as TOML")


def to_toml(data: dict[str, Any]) -> str:
    """TOML text of a scenario-shaped dict (scalars, arrays, tables, arrays of tables)."""
    lines: list[str] = []
    for key, value in data.items():
        if not isinstance(value, dict | list) or (
            isinstance(value, list) and not all(isinstance(x, dict) for x in value)
        ):
            lines.append(f"{key} = {_value(value)}")
    for key, value in data.items():
        if isinstance(value, dict):
            lines.append(f"\n[{key}]")
            lines.extend(f"{k} = {_value(v)}" for k, v in value.items())
        elif isinstance(value, list) and value and all(isinstance(x, dict) for x in value):
            for item in value:
                lines.append(f"\n[[{key}]]")
                lines.extend(f"{k} = {_value(v)}" for k, v in item.items())
    return "\n".join(lines) + "\n"


def run_host(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    """Runs `host ARGV` in-process; returns (exit status, stdout, stderr)."""
    status = cli.main(argv)
    out = capsys.readouterr()
    return status, out.out, out.err


def write_scenario(directory: Path, data: dict[str, Any], name: str = "scenario") -> Path:
    """Writes a scenario dict to DIRECTORY/NAME.toml and returns the path."""
    path = directory / f"{name}.toml"
    path.write_text(to_toml(data))
    return path
