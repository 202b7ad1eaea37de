"""`host plot` on real firmware logs: RUNNING rows only, several runs, the scenario drawn, Table 2 per run."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest

from host.cli import main
from host.commands import plot
from host.plan import scenario
from plot.conftest import PAPER, TILTS


def rows(log: Path) -> list[dict[str, str]]:
    with log.open(newline="") as f:
        return list(csv.DictReader(f))


def table2(out: str) -> dict[str, list[float]]:
    """The printed Table 2: parameter -> [reference, run 1..N, min, max, average]."""
    t = {}
    for line in out.splitlines():
        for name in ("Position X", "Position Y", "Orientation"):
            if line.startswith(name):
                t[name] = [float(v) for v in line[len(name) :].split()[1:]]
    return t


def test_logs_are_real_firmware_runs(flown: tuple[Path, list[Path]]) -> None:
    """The premise of the filter: the firmware logs enabling rows with a zero reference, and a hold after."""
    _, logs = flown
    states = {r["state"] for r in rows(logs[0])}
    first = rows(logs[0])[0]
    assert first["state"] != "3" and float(first["x_ref"]) == 0.0 == float(first["y_ref"])
    assert {"2", "3", "4"} <= states, states


def test_table2_has_one_column_per_run_from_the_last_running_row(
    flown: tuple[Path, list[Path]], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    traj, logs = flown
    out = tmp_path / "runs.png"
    assert (
        main(["plot", *map(str, logs), "--reference", str(traj), "--scenario", str(PAPER), "-o", str(out)])
        == 0
    )
    printed = capsys.readouterr().out
    t = table2(printed)
    s = scenario.load(PAPER)
    (tx, ty), tp = s.target_position, s.target_orientation
    for k, log in enumerate(logs):
        last = [r for r in rows(log) if r["state"] == "3"][-1]
        assert t["Position X"][1 + k] == pytest.approx(abs(float(last["x_g"]) - tx) * 1e3, abs=5e-4)
        assert t["Position Y"][1 + k] == pytest.approx(abs(float(last["y_g"]) - ty) * 1e3, abs=5e-4)
        dpsi = abs(math.degrees(math.remainder(float(last["psi_g"]) - tp, 2 * math.pi)))
        assert t["Orientation"][1 + k] == pytest.approx(dpsi, abs=5e-5)
    for name, v in t.items():
        per_run = v[1 : 1 + len(TILTS)]
        assert len(v) == 1 + len(TILTS) + 3, name
        assert v[-3:] == pytest.approx([min(per_run), max(per_run), sum(per_run) / len(per_run)], abs=1e-3)
    # The runs differ (the disturbance does) and end close to the target, as the paper's do (mm, deg).
    assert len(set(t["Position X"][1:4])) == len(TILTS)
    assert max(t["Position X"][1:4] + t["Position Y"][1:4]) < 20.0
    assert "Table 2" in printed and f"Run {len(TILTS)}: {logs[-1]}" in printed
    assert out.stat().st_size > 50_000


def test_figures_draw_running_rows_only_and_the_scenario(flown: tuple[Path, list[Path]]) -> None:
    traj, logs = flown
    s = scenario.load(PAPER)
    runs = [plot.load_run(p) for p in logs]
    p = plot.Plot(
        runs, plot.read_table(traj, plot.REFERENCE_COLUMNS), s, (*s.target_position, s.target_orientation)
    )
    fig2 = plot.figure(2, p)
    (ax,) = fig2.axes
    paths = [
        ln for ln in ax.get_lines() if ln.get_label() in ("reference", *(f"run {i + 1}" for i in range(3)))
    ]
    assert len(paths) == 1 + len(logs)
    # No line from (0, 0): the enabling rows' zero reference is not drawn; every point is in the workspace.
    for ln in paths:
        xy = np.asarray(ln.get_xydata(), dtype=np.float64)
        assert xy[:, 0].min() > 0.9 and xy[:, 1].min() > 0.5, ln.get_label()
    # The obstacles and the start/end arm and chaser.
    assert len(ax.patches) >= len(s.obstacles)
    arms = [ln for ln in ax.get_lines() if str(ln.get_label()).startswith("arm and chaser")]
    assert len(arms) == 2 and all(np.asarray(a.get_xdata()).shape == (5,) for a in arms)
    # The time axes start at the trajectory's first sample.
    fig3 = plot.figure(3, p)
    for a in fig3.axes:
        for ln in a.get_lines()[:2]:
            assert float(np.min(np.asarray(ln.get_xdata(), dtype=np.float64))) == pytest.approx(0.0, abs=1e-9)


def test_figures_option_writes_one_file_per_figure_in_the_extensions_format(
    flown: tuple[Path, list[Path]], tmp_path: Path
) -> None:
    _, logs = flown
    assert main(["plot", str(logs[0]), "--figures", "5,2", "-o", str(tmp_path / "r.svg")]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r-fig2.svg", "r-fig5.svg"]
    assert b"<svg" in (tmp_path / "r-fig2.svg").read_bytes()[:500]
    assert main(["plot", str(logs[0]), "-o", str(tmp_path / "r.pdf")]) == 0
    assert (tmp_path / "r.pdf").read_bytes()[:5] == b"%PDF-"
    small = tmp_path / "small.png"
    big = tmp_path / "big.png"
    assert main(["plot", str(logs[0]), "--figures", "2", "--dpi", "50", "-o", str(small)]) == 0
    assert main(["plot", str(logs[0]), "--figures", "2", "--dpi", "200", "-o", str(big)]) == 0
    assert (tmp_path / "big-fig2.png").stat().st_size > (tmp_path / "small-fig2.png").stat().st_size


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["-o", "{tmp}/r.jpg"], "one of .png, .pdf, .svg"),
        (["-o", "{tmp}/missing/r.png"], "folder {tmp}/missing does not exist (create it first)"),
        (["--figures", "1,2"], "no Fig. 1"),
        (["--dpi", "0"], "expected a number > 0"),
    ],
)
def test_bad_options_fail_before_anything_is_written(
    flown: tuple[Path, list[Path]],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    args: list[str],
    message: str,
) -> None:
    _, logs = flown
    argv = ["plot", str(logs[0]), *(a.format(tmp=tmp_path) for a in args)]
    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse's own checks
        rc = int(exc.code or 0)
    err = capsys.readouterr().err
    # One line says what is wrong (argparse's own checks print their usage above it).
    assert rc == 2 and message.format(tmp=tmp_path) in err.strip().splitlines()[-1], err
    assert list(tmp_path.iterdir()) == []


def test_a_log_that_never_ran_names_its_states(
    flown: tuple[Path, list[Path]], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _, logs = flown
    lines = logs[0].read_text().splitlines()
    head = [lines[0]] + [ln for ln in lines[1:] if ln.startswith("#") or ln.split(",")[3] == "2"]
    log = tmp_path / "enabling.csv"
    log.write_text("\n".join(head) + "\n")
    assert main(["plot", str(log), "-o", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err
    assert "no row logged while running (states in the log: enabling)" in err
    assert not (tmp_path / "x.png").exists()


def test_provenance_of_the_logs_checked_against_reference_and_scenario(
    flown: tuple[Path, list[Path]], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import hashlib

    from host.link import trajcsv

    traj, logs = flown
    table = trajcsv.read_csv(traj)
    image_sha = trajcsv.encode_image(table, trajcsv.sample_rate(table, traj))[32:64].hex()
    paper_sha = hashlib.sha256(PAPER.read_bytes()).hexdigest()
    lines = logs[0].read_text().splitlines()

    def with_header(name: str, traj_sha: str, scenario_sha: str) -> Path:
        head = [
            f"# traj_sha: {traj_sha}",
            "# scenario: paper",
            f"# scenario_sha: {scenario_sha}",
            "# planner: x",
        ]
        p = tmp_path / name
        p.write_text("\n".join([lines[0], *head, *lines[1:]]) + "\n")
        return p

    good = with_header("good.csv", image_sha, paper_sha)
    argv = [
        "plot",
        str(good),
        "--reference",
        str(traj),
        "--scenario",
        str(PAPER),
        "-o",
        str(tmp_path / "g.png"),
    ]
    assert main(argv) == 0
    out = capsys.readouterr()
    assert f"(scenario paper, trajectory {image_sha[:16]})" in out.out and "warning" not in out.err
    other = with_header("other.csv", "ab" * 32, "cd" * 32)
    argv = [
        "plot",
        str(other),
        "--reference",
        str(traj),
        "--scenario",
        str(PAPER),
        "-o",
        str(tmp_path / "o.png"),
    ]
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert f"run 1 flew trajectory abababababababab..., not {traj}" in err
    assert f"run 1 was planned from another scenario file than {PAPER}" in err
