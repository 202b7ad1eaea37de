"""`host log --resume`: a download that broke off keeps its bytes and continues at the next offset."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import pytest

from host.cli import main
from host.link import ops
from host.link.client import Client
from host.link.errors import NoAnswerError
from link import trajgen
from link.conftest import Firmware
from link.relay import Relay


def _fly(port: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> int:
    """Uploads and flies a 1 s trajectory; the run id once its log is complete."""
    csv = trajgen.write(tmp_path / "t.csv", trajgen.table(1.0))
    assert main(["upload", str(csv), "--port", port, "--quiet"]) == 0
    assert main(["start", "--port", port]) == 0
    with ops.session(port, 115200) as c:
        for _ in range(3000):  # the harness flies 20x real time; only a dead loop exhausts this
            _, run_id, complete = ops.log_info(c)
            if complete:
                break
            time.sleep(0.01)
    assert complete
    capsys.readouterr()
    return run_id


def test_resume_continues_where_the_kept_bytes_end(
    firmware: Firmware, line: Relay, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run_id = _fly(line.host_path, tmp_path, capsys)
    full = tmp_path / "full.csv"
    assert main(["log", "--port", line.host_path, "-o", str(full), "--quiet"]) == 0
    data = full.read_bytes()
    out = tmp_path / "run.csv"
    part = ops.partial_path(out, run_id)
    n = len(data) // 2
    part.write_bytes(b"#" * n)  # marked: a resumed download does not read these again
    assert main(["log", "--port", line.host_path, "-o", str(out), "--quiet", "--resume"]) == 0
    assert out.read_bytes() == b"#" * n + data[n:]
    assert f"resumed at byte {n}" in capsys.readouterr().err
    assert not part.exists()
    part.write_bytes(b"#" * n)  # without --resume a kept part is not used
    assert main(["log", "--port", line.host_path, "-o", str(out), "--quiet"]) == 0
    assert out.read_bytes() == data and not part.exists()


def test_a_broken_download_keeps_its_bytes(
    firmware: Firmware,
    line: Relay,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    run_id = _fly(line.host_path, tmp_path, capsys)
    full = tmp_path / "full.csv"
    assert main(["log", "--port", line.host_path, "-o", str(full), "--quiet"]) == 0
    data = full.read_bytes()
    batch = 8 * 1024
    assert len(data) > 3 * batch
    monkeypatch.setattr(ops, "LOG_BATCH_BYTES", batch)
    real = Client.pipeline
    calls = [0]

    def breaks_at_the_third_batch(self: Client, *a: Any, **k: Any) -> Any:
        calls[0] += 1
        if calls[0] == 3:
            raise NoAnswerError("no answer (cable pulled)")
        return real(self, *a, **k)

    monkeypatch.setattr(Client, "pipeline", breaks_at_the_third_batch)
    out = tmp_path / "run.csv"
    assert main(["log", "--port", line.host_path, "-o", str(out), "--quiet"]) == 1
    err = capsys.readouterr().err
    assert f"{2 * batch} of {len(data)} bytes kept" in err and "--resume" in err, err
    assert not out.exists()
    assert ops.partial_path(out, run_id).read_bytes() == data[: 2 * batch]
    monkeypatch.setattr(Client, "pipeline", real)
    assert main(["log", "--port", line.host_path, "-o", str(out), "--quiet", "--resume"]) == 0
    assert out.read_bytes() == data
    assert f"resumed at byte {2 * batch}" in capsys.readouterr().err
