"""The planning figure (host/plan/plot.py): what it draws, legibility at one column, per-figure export."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.text import Text

from host.cli import main
from host.plan import planner, plot, scenario
from host.plan.planner import Plan

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "scenarios/paper.toml"


@pytest.fixture(scope="module")
def paper() -> Plan:
    return planner.plan(scenario.load(PAPER))


def _lines(fig: Figure) -> list[Line2D]:
    return [a for ax in fig.axes for a in ax.get_lines()]


def test_fig2_draws_raw_path_above_reference_chaser_bodies_and_time_key(paper: Plan) -> None:
    with plot.style():
        fig = plot.figure(2, paper)
        fig.canvas.draw()
    by_label = {ln.get_label(): ln for ln in _lines(fig)}
    raw, ref = by_label["raw OVF path"], by_label["reference"]
    assert np.allclose(raw.get_xydata(), paper.attempt.path[:, 6:8])
    assert raw.get_zorder() > ref.get_zorder()  # the raw path stays visible where the two coincide
    # a chaser outline (closed 5-point polygon) centred on the chaser's CoM at the start and at the end
    xy = [np.asarray(ln.get_xydata(), dtype=float) for ln in _lines(fig)]
    outlines = [o for o in xy if o.shape == (5, 2)]
    for q in (paper.flight.q[0], paper.flight.q[-1]):
        assert any(np.allclose(o[:4].mean(axis=0), q[:2], atol=1e-9) for o in outlines), q[:2]
    # the time key: a colour bar spanning the flight
    bars = [ax for ax in fig.axes if "t [s]" in ax.get_xlabel()]
    assert len(bars) == 1 and bars[0].get_xlim() == pytest.approx((0.0, paper.flight.t[-1]))


@pytest.mark.parametrize("n", sorted(plot.FIGURES))
def test_each_figure_legible_at_one_column(paper: Plan, n: int) -> None:
    with plot.style():
        fig = plot.figure(n, paper)
        fig.canvas.draw()
    assert fig.get_size_inches()[0] == pytest.approx(plot.COLUMN_IN)
    texts = [t for t in fig.findobj(Text) if t.get_visible() and t.get_text().strip()]
    assert texts
    small = [(t.get_text(), t.get_fontsize()) for t in texts if float(t.get_fontsize()) < plot.MIN_FONT_PT]
    assert not small, small
    thin = [ln.get_label() for ln in _lines(fig) if ln.get_visible() and ln.get_linewidth() < 0.5]
    assert not thin, thin


def _png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    w, h = struct.unpack(">II", data[16:24])
    return int(w), int(h)


def test_cli_exports_each_figure_by_extension(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    csv = tmp_path / "t.csv"
    assert (
        main(["plan", str(PAPER), "-o", str(csv), "--plot", str(tmp_path / "p.pdf"), "--figures", "2,5"]) == 0
    )
    out = capsys.readouterr().out
    for n in (2, 5):
        f = tmp_path / f"p-fig{n}.pdf"
        assert f.read_bytes()[:5] == b"%PDF-" and str(f) in out
    assert not (tmp_path / "p.pdf").exists() and not (tmp_path / "p-fig3.pdf").exists()
    assert (
        main(["plan", str(PAPER), "-o", str(csv), "--plot", str(tmp_path / "p.svg"), "--figures", "3"]) == 0
    )
    assert b"<svg" in (tmp_path / "p-fig3.svg").read_bytes()[:400]
    assert (
        main(
            [
                "plan",
                str(PAPER),
                "-o",
                str(csv),
                "--plot",
                str(tmp_path / "p.png"),
                "--figures",
                "2",
                "--dpi",
                "300",
            ]
        )
        == 0
    )
    w, _ = _png_size(tmp_path / "p-fig2.png")
    assert 0.8 * plot.COLUMN_IN * 300 <= w <= plot.COLUMN_IN * 300  # cropped, never wider than a column
    # the sheet of all four, two columns wide
    assert (
        main(["plan", str(PAPER), "-o", str(csv), "--plot", str(tmp_path / "all.png"), "--dpi", "100"]) == 0
    )
    w, _ = _png_size(tmp_path / "all.png")
    assert w <= 2 * plot.COLUMN_IN * 100
    capsys.readouterr()
    assert main(["plan", str(PAPER), "-o", str(csv), "--figures", "2"]) == 2
    assert "--figures needs --plot" in capsys.readouterr().err
