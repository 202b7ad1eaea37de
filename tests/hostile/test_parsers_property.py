"""Property-based fuzzing of the host's parsers: any input is parsed or refused with the host's own error."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from host import fwconfig
from host.commands import plot
from host.errors import HostError
from host.link import trajcsv
from host.plan import scenario

# make test runs a bounded number of examples; HOSTILE_EXAMPLES=100000 for a long run.
EXAMPLES = int(os.environ.get("HOSTILE_EXAMPLES", "150"))
SETTINGS = settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=list(HealthCheck))
ROOT = Path(__file__).resolve().parents[2]
PAPER = (ROOT / "scenarios" / "paper.toml").read_text()
HEADER = ",".join(trajcsv.HEADER)
# Keys of scenarios/paper.toml whose values the mutation test replaces.
KEYS = sorted(
    {"duration", "mass", "inertia", "length", "width", "height", "center", "joints_deg", "position"}
)

toml_scalars = st.one_of(
    st.integers(min_value=-(10**30), max_value=10**30).map(str),
    st.floats(allow_nan=True).map(repr),
    st.text(max_size=20).map(lambda s: '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'),
    st.sampled_from(["true", "[]", "[1, 2]", "{}", "[[1]]", "1e400", "-0.0"]),
)


def _write(data: bytes) -> Path:
    fd, name = tempfile.mkstemp(suffix=".in")
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    return Path(name)


def _only_host_errors(fn: object, path: Path) -> None:
    try:
        fn(path)  # type: ignore[operator]
    except HostError as exc:
        assert str(exc) and "\n" not in str(exc).strip()
    finally:
        path.unlink()


@SETTINGS
@given(st.binary(max_size=600))
def test_scenario_loader_on_arbitrary_bytes(data: bytes) -> None:
    _only_host_errors(scenario.load, _write(data))


@SETTINGS
@given(st.lists(st.tuples(st.sampled_from(KEYS), toml_scalars), max_size=4))
def test_scenario_loader_on_mutated_paper_values(edits: list[tuple[str, str]]) -> None:
    # Each edit replaces the value of one key of the paper's scenario with an arbitrary TOML value.
    lines = PAPER.splitlines()
    for key, value in edits:
        lines = [f"{key} = {value}" if ln.split("=")[0].strip() == key else ln for ln in lines]
    _only_host_errors(scenario.load, _write("\n".join(lines).encode()))


@SETTINGS
@given(st.binary(max_size=800))
def test_trajectory_csv_reader_on_arbitrary_bytes(data: bytes) -> None:
    _only_host_errors(trajcsv.read_csv, _write(data))


@SETTINGS
@given(
    st.lists(
        st.lists(st.one_of(st.floats(width=32).map(repr), st.text(max_size=6)), min_size=0, max_size=12),
        max_size=8,
    )
)
def test_trajectory_csv_reader_on_csv_shaped_text(rows: list[list[str]]) -> None:
    text = HEADER + "\n" + "\n".join(",".join(r) for r in rows) + "\n"

    def read_and_time(p: Path) -> None:
        table = trajcsv.read_csv(p)
        assert table.shape[1] == len(trajcsv.HEADER) and np.isfinite(table).all()
        trajcsv.sample_rate(table, p)

    _only_host_errors(read_and_time, _write(text.encode()))


@SETTINGS
@given(st.binary(max_size=800))
def test_plot_csv_reader_on_arbitrary_bytes(data: bytes) -> None:
    _only_host_errors(lambda p: plot.read_table(p, plot.COLUMNS), _write(data))


@SETTINGS
@given(st.binary(max_size=600))
def test_firmware_config_reader_on_arbitrary_bytes(data: bytes) -> None:
    path = _write(data)
    try:
        fwconfig.load(path)
    except fwconfig.ConfigError as exc:
        assert str(exc).startswith(str(path))
    finally:
        path.unlink()
