"""Bad scenario files: a one-line error naming the key, exit status 2, nothing written."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from plan_helpers import PAPER, paper_data, run_host, to_toml

Edit = Callable[[dict[str, Any]], None]


def _del(table: str, key: str) -> Edit:
    def edit(d: dict[str, Any]) -> None:
        del d[table][key]

    return edit


def _set(table: str, key: str, value: Any) -> Edit:
    def edit(d: dict[str, Any]) -> None:
        d[table][key] = value

    return edit


def _link(i: int, key: str, value: Any) -> Edit:
    def edit(d: dict[str, Any]) -> None:
        d["links"][i][key] = value

    return edit


def _obstacle(key: str, value: Any) -> Edit:
    def edit(d: dict[str, Any]) -> None:
        d["obstacles"][0][key] = value

    return edit


def _links(n: int) -> Edit:
    def edit(d: dict[str, Any]) -> None:
        d["links"] = (d["links"] * 2)[:n]

    return edit


def _drop(table: str) -> Edit:
    def edit(d: dict[str, Any]) -> None:
        del d[table]

    return edit


# (edit, text that must appear in the message: the key and what is expected)
CASES: list[tuple[str, Edit, list[str]]] = [
    ("missing mass", _del("chaser", "mass"), ["chaser.mass", "missing"]),
    ("missing target", _drop("target"), ["target", "missing"]),
    ("missing ovf key", _del("ovf", "gA1"), ["ovf.gA1", "missing"]),
    ("missing duration", _del("trajectory", "duration"), ["trajectory.duration", "missing"]),
    ("string mass", _set("chaser", "mass", "heavy"), ["chaser.mass", "number"]),
    ("bool inertia", _set("chaser", "inertia", True), ["chaser.inertia", "number"]),
    ("negative mass", _set("chaser", "mass", -1.0), ["chaser.mass", "> 0"]),
    ("nan gain", _set("ovf", "gh", math.nan), ["ovf.gh", "finite"]),
    ("inf target", _set("target", "position", [math.inf, 0.5]), ["target.position[0]", "finite"]),
    ("short mount", _set("chaser", "mount", [0.377]), ["chaser.mount", "2 numbers"]),
    ("joints scalar", _set("initial", "joints_deg", 80.5), ["initial.joints_deg", "3 numbers"]),
    ("two links", _links(2), ["links", "exactly 3"]),
    ("four links", _links(4), ["links", "exactly 3"]),
    ("link length zero", _link(1, "length", 0.0), ["links[1].length", "> 0"]),
    ("link com string", _link(2, "com", ["a", 0.0]), ["links[2].com[0]", "number"]),
    ("unknown key", _set("chaser", "masss", 58.0), ["chaser.masss", "unknown key"]),
    ("unknown ovf key", _set("ovf", "gA6", 1.0), ["ovf.gA6", "unknown key"]),
    ("obstacle width", _obstacle("width", -0.1), ["obstacles[0].width", "> 0"]),
    ("obstacle orientation", _obstacle("orientation_deg", "zero"), ["obstacles[0].orientation_deg"]),
    ("negative d_a", _set("ovf", "da", -0.1), ["ovf.da", ">= 0"]),
    ("zero duration", _set("trajectory", "duration", 0.0), ["trajectory.duration", "> 0"]),
    ("start inside obstacle", _obstacle("center", [1.0, 0.7]), ["obstacles[0]", "initial", "collision-free"]),
    ("bad planner mode", lambda d: d.update(planner={"mode": "fast"}), ["planner.mode", "kinematic"]),
]


def _run(tmp_path: Path, text: str, capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str, Path]:
    src = tmp_path / "bad.toml"
    src.write_text(text)
    out = tmp_path / "out" / "traj.csv"
    out.parent.mkdir(exist_ok=True)  # `host plan` writes into an existing folder only
    status, stdout, stderr = run_host(["plan", str(src), "-o", str(out)], capsys)
    return status, stdout, stderr, out


@pytest.mark.parametrize(("name", "edit", "needles"), CASES, ids=[c[0] for c in CASES])
def test_bad_scenario_exit_2_names_the_key(
    name: str, edit: Edit, needles: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = paper_data()
    edit(data)
    status, stdout, stderr, out = _run(tmp_path, to_toml(data), capsys)
    assert status == 2, (name, stderr)
    assert stderr.count("\n") == 1, stderr  # one line
    for needle in needles:
        assert needle in stderr, (needle, stderr)
    assert not out.exists()
    assert not out.parent.exists() or not any(out.parent.iterdir())
    assert stdout == ""


def test_not_toml(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    status, _, stderr, out = _run(tmp_path, "[chaser\nmass = 1\n", capsys)
    assert status == 2 and "not valid TOML" in stderr and stderr.count("\n") == 1
    assert not out.exists()


def test_missing_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "o.csv"
    status, _, stderr = run_host(["plan", str(tmp_path / "nope.toml"), "-o", str(out)], capsys)
    assert status == 2 and "no such scenario file" in stderr
    assert not out.exists()


def test_bad_rate(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "o.csv"
    status, _, stderr = run_host(["plan", str(PAPER), "-o", str(out), "--rate", "7.3"], capsys)
    assert status == 2 and "trajectory.duration" in stderr and "7.3 Hz" in stderr
    status, _, stderr = run_host(["plan", str(PAPER), "-o", str(out), "--rate", "-5"], capsys)
    assert status == 2 and "--rate" in stderr
    assert not out.exists()


def test_existing_output_untouched_on_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = paper_data()
    del data["chaser"]["mass"]
    src = tmp_path / "bad.toml"
    src.write_text(to_toml(data))
    out = tmp_path / "keep.csv"
    out.write_text("old\n")
    status, _, _ = run_host(["plan", str(src), "-o", str(out)], capsys)
    assert status == 2
    assert out.read_text() == "old\n"


def test_obstacle_orientation_is_optional(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = paper_data()
    del data["obstacles"][0]["orientation_deg"]
    src = tmp_path / "ok.toml"
    src.write_text(to_toml(data))
    out = tmp_path / "o.csv"
    status, _, stderr = run_host(["plan", str(src), "-o", str(out), "--rate", "10"], capsys)
    assert status == 0, stderr
    assert out.exists()


_LEAVES = [
    ("chaser", "mass"),
    ("chaser", "inertia"),
    ("chaser", "mount"),
    ("initial", "chaser_position"),
    ("initial", "chaser_orientation_deg"),
    ("initial", "joints_deg"),
    ("target", "position"),
    ("target", "orientation_deg"),
    ("ovf", "gA1"),
    ("ovf", "dv"),
    ("trajectory", "duration"),
]
_JUNK = st.one_of(
    st.text(alphabet="abcxyz019 .-", max_size=5),
    st.booleans(),
    st.just(math.nan),
    st.just(-math.inf),
    st.floats(max_value=0.0, allow_nan=False, allow_infinity=False),
    st.lists(st.integers(-3, 3), max_size=4),
    st.lists(st.text(alphabet="ab1", max_size=2), min_size=1, max_size=3),
)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(leaf=st.sampled_from(_LEAVES), junk=_JUNK)
def test_any_junk_value_is_a_clean_error(
    leaf: tuple[str, str], junk: Any, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Whatever goes into a key: exit 0 (if still valid), 1 or 2 with one line, never a traceback."""
    data = paper_data()
    data[leaf[0]][leaf[1]] = junk
    status, _, stderr, out = _run(tmp_path, to_toml(data), capsys)
    assert status in (0, 1, 2)
    if status != 0:
        assert stderr.count("\n") == 1 and stderr.startswith("host plan: error:")
        assert not out.exists()
    if status == 2:
        assert f"{leaf[0]}.{leaf[1]}" in stderr or leaf[0] in stderr
    out.unlink(missing_ok=True)
