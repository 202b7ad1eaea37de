"""`host monitor` over a real pty against the firmware link server flying a run: live, read-only."""

from __future__ import annotations

import re
import time
from pathlib import Path

import pytest
from link import trajgen
from link.conftest import Firmware, firmware, harnesses, line  # noqa: F401 (fixtures)
from link.relay import Relay

from host.cli import main
from host.link import ops

HANG_GUARD_S = 1200.0


def refreshes(out: str) -> list[str]:
    return [b for b in out.split("host monitor: ")[1:]]


def test_monitor_follows_a_run_without_disturbing_it(
    firmware: Firmware,  # noqa: F811
    line: Relay,  # noqa: F811
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    # 60 s at 500 Hz: the harness flies it 20x faster than real time, about 3 s.
    rows = trajgen.table(60.0)
    csv = trajgen.write(tmp_path / "t.csv", rows)
    port = line.host_path
    assert main(["upload", str(csv), "--port", port, "--quiet"]) == 0
    assert main(["monitor", "--port", port, "--count", "1"]) == 0
    idle = refreshes(capsys.readouterr().out)
    assert len(idle) == 1 and "state      idle" in idle[0] and "faults     none" in idle[0]
    assert main(["start", "--port", port]) == 0
    capsys.readouterr()
    assert main(["monitor", "--port", port, "--count", "4", "--interval", "0.2"]) == 0
    live = refreshes(capsys.readouterr().out)
    assert len(live) == 4
    running = [b for b in live if "state      running (run #1)" in b]
    assert len(running) >= 2, live
    samples = [int(m.group(1)) for b in running if (m := re.search(r"sample +(\d+) of (\d+)", b))]
    assert len(samples) == len(running) and samples == sorted(samples) and samples[-1] > samples[0]
    # The joints come from the run's telemetry log (the harness logs no torques: shown as "-").
    joints = re.search(r"joints +theta1 ([-+\d.]+), theta2 ([-+\d.]+), theta3 ([-+\d.]+) deg", running[-1])
    assert joints is not None, running[-1]
    assert "torques    tau1 -, tau2 -, tau3 - N m" in running[-1]
    # Not disturbed: the run completes and its log holds every sample. The harness flies 20 samples a
    # cycle of its loop, so a busy machine makes the run last longer: wait for its end, not for a time
    # (the guard only stops a hang).
    guard = time.monotonic() + HANG_GUARD_S
    with ops.session(port, 115200) as c:
        while not ops.log_info(c)[2]:
            assert time.monotonic() < guard, "the run did not end"
            time.sleep(0.05)
    assert main(["monitor", "--port", port, "--count", "1"]) == 0
    assert "state      idle" in capsys.readouterr().out
    log = tmp_path / "run.csv"
    assert main(["log", "--port", port, "-o", str(log), "--quiet"]) == 0
    assert len([ln for ln in log.read_text().splitlines() if not ln.startswith("#")]) == rows.shape[0] + 1


@pytest.mark.parametrize(
    ("args", "message"),
    [(["--interval", "0"], "expected 0.05 to 3600 s"), (["--count", "0"], "expected a number >= 1")],
)
def test_bad_options_are_one_line_errors(
    capsys: pytest.CaptureFixture[str], args: list[str], message: str
) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["monitor", "--port", "/nonexistent", *args])
    assert exc.value.code == 2
    assert message in capsys.readouterr().err.strip().splitlines()[-1]


def test_plot_without_a_display_says_what_to_do(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setenv("MPLBACKEND", "Agg")
    assert main(["monitor", "--port", "/nonexistent", "--plot", "--count", "1"]) == 2
    assert "--plot needs an interactive matplotlib backend" in capsys.readouterr().err
