"""Provenance over the pty link against the firmware harness: the plan's sidecar, upload, status, run log,
restart, and the robot-model check of `host upload` (refused with both values named)."""

from __future__ import annotations

import hashlib
import json
import shutil
import time
from pathlib import Path

import pytest

from host import __version__
from host.cli import main
from host.link import ops, provenance, trajcsv
from host.plan import csvout
from link import trajgen
from link.conftest import Firmware
from link.relay import Relay

ROOT = Path(__file__).resolve().parents[2]


def planned_csv(tmp_path: Path, scenario: Path, name: str = "t.csv") -> tuple[Path, provenance.Provenance]:
    """A trajectory CSV as `host plan` writes it (csvout), with the provenance of scenario."""
    prov = provenance.of_scenario(scenario, __version__)
    path = tmp_path / name
    csvout.write(path, trajgen.table(1.0), prov)
    return path, prov


def scenario_copy(tmp_path: Path, name: str = "lab_run.toml") -> Path:
    dst = tmp_path / name
    shutil.copy(ROOT / "scenarios/paper.toml", dst)
    return dst


def _cli(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str]:
    rc = main(list(argv))
    out = capsys.readouterr()
    return rc, out.out + out.err


def _wait_log_complete(port: str) -> None:
    with ops.session(port, 115200) as c:
        for _ in range(
            3000
        ):  # the harness run ends after ~50 ms of its cycles; only a dead loop exhausts this
            if ops.log_info(c)[2]:
                return
            time.sleep(0.01)
    raise AssertionError("the run never ended")


def test_plan_sidecar_carries_provenance_and_the_csv_stays_plain(tmp_path: Path) -> None:
    sc = scenario_copy(tmp_path)
    csv, prov = planned_csv(tmp_path, sc)
    # the CSV is the column line and numbers only, the bytes a plan without provenance has
    plain = tmp_path / "plain.csv"
    csvout.write(plain, trajgen.table(1.0))
    assert csv.read_bytes() == plain.read_bytes()
    assert not provenance.sidecar(plain).exists()
    got, source = provenance.of_csv(csv)
    assert got == prov and source == str(provenance.sidecar(csv))
    assert got.scenario == "lab_run" and got.planner == f"ovf-host {__version__}"
    assert got.scenario_sha == hashlib.sha256(sc.read_bytes()).hexdigest()
    assert Path(got.scenario_file) == sc.resolve()


def test_a_sidecar_of_other_bytes_is_not_believed(tmp_path: Path) -> None:
    sc = scenario_copy(tmp_path)
    csv, _ = planned_csv(tmp_path, sc)
    # the CSV replaced (a crash between CSV and sidecar, an edit, another plan copied over it)
    csvout.write(csv, trajgen.table(1.0, phase=0.5))
    got, source = provenance.of_csv(csv)
    assert not got.known and "another version" in source
    # hand-made provenance lines in a CSV without a sidecar are read
    provenance.sidecar(csv).unlink()
    head, rest = csv.read_text().split("\n", 1)
    csv.write_text(f"{head}\n# scenario: by_hand\n{rest}")
    got, source = provenance.of_csv(csv)
    assert got.scenario == "by_hand" and "provenance lines" in source


def test_upload_status_log_and_restart(
    firmware: Firmware, line: Relay, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    sc = scenario_copy(tmp_path)
    csv, prov = planned_csv(tmp_path, sc)
    rc, out = _cli(capsys, "upload", str(csv), "--port", line.host_path, "--quiet")
    assert rc == 0, out
    assert "scenario lab_run" in out and "matches the firmware's" in out
    image = trajcsv.encode_image(trajcsv.read_csv(csv), 500)
    rc, out = _cli(capsys, "status", "--port", line.host_path)
    assert rc == 0 and f"scenario lab_run, sha256 {prov.scenario_sha}, planned by {prov.planner}" in out
    rc, out = _cli(capsys, "status", "--port", line.host_path, "--json")
    st = json.loads(out)
    assert (st["scenario"], st["scenario_sha"], st["planner"]) == ("lab_run", prov.scenario_sha, prov.planner)
    assert len(st["firmware"]["robot"]) == 19
    # the run log's header names the flown trajectory and its provenance
    assert main(["start", "--port", line.host_path]) == 0
    _wait_log_complete(line.host_path)
    log = tmp_path / "run.csv"
    assert main(["log", "--port", line.host_path, "-o", str(log), "--quiet"]) == 0
    head = provenance.of_file(log)
    assert head["traj_sha"] == image[32:64].hex()
    assert (head["scenario"], head["scenario_sha"], head["planner"]) == (
        "lab_run",
        prov.scenario_sha,
        prov.planner,
    )
    text = log.read_text().splitlines()
    assert text[0].startswith("cycle,") and all(ln.startswith("#") for ln in text[1:5])
    capsys.readouterr()
    # stored with the trajectory: a restarted firmware reports it again
    firmware.stop()
    firmware.start()
    for _ in range(1000):  # until the restarted loop's first snapshot shows the stored trajectory
        rc, out = _cli(capsys, "status", "--port", line.host_path)
        if "trajectory:  none" not in out:
            break
        time.sleep(0.01)
    assert rc == 0 and "scenario lab_run" in out, out


def test_old_csv_uploads_with_empty_metadata(
    firmware: Firmware, line: Relay, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    sc = scenario_copy(tmp_path)
    csv, _ = planned_csv(tmp_path, sc)
    assert _cli(capsys, "upload", str(csv), "--port", line.host_path, "--quiet")[0] == 0
    old = trajgen.write(tmp_path / "old.csv", trajgen.table(1.0, phase=0.5))
    rc, out = _cli(capsys, "upload", str(old), "--port", line.host_path, "--quiet")
    assert rc == 0, out
    assert "no provenance: no old.csv.meta" in out and "empty metadata" in out
    assert "robot model not checked" in out
    rc, out = _cli(capsys, "status", "--port", line.host_path)
    # the previous trajectory's provenance is not shown for the new one
    assert "provenance:  none" in out and "lab_run" not in out


def test_robot_mismatch_refused_with_both_values(
    harnesses: dict[str, Path],
    line: Relay,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    conf = tmp_path / "fw.conf"
    conf.write_text("robot_link2_mass_kg = 3.5\n")
    monkeypatch.setenv("FW_HARNESS_CONFIG", str(conf))
    work = tmp_path / "fw"
    work.mkdir()
    with Firmware(harnesses["native"], False, line.fw_path, work) as fw:
        sc = scenario_copy(tmp_path)
        csv, _ = planned_csv(tmp_path, sc)
        rc, out = _cli(capsys, "upload", str(csv), "--port", line.host_path, "--quiet")
        assert rc == 2, out
        assert "robot_link2_mass_kg: firmware 3.5, scenario 2.82" in out, out
        assert fw.stored() is None  # nothing sent
        # --scenario must be the planned file: another one is refused before anything is compared
        other = tmp_path / "other.toml"
        other.write_text(sc.read_text() + "\n# edited\n")
        rc, out = _cli(
            capsys, "upload", str(csv), "--port", line.host_path, "--quiet", "--scenario", str(other)
        )
        assert rc == 2 and "is not the file" in out, out
        # a scenario with the firmware's robot passes: within the documented tolerance
        sc.write_text(sc.read_text().replace("mass = 2.82", "mass = 3.5000001"))
        csv2, _ = planned_csv(tmp_path, sc, "t2.csv")
        rc, out = _cli(capsys, "upload", str(csv2), "--port", line.host_path, "--quiet")
        assert rc == 0 and "matches the firmware's" in out, out
        assert fw.stored() is not None


def test_changed_scenario_file_is_not_checked_silently(
    firmware: Firmware, line: Relay, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    sc = scenario_copy(tmp_path)
    csv, _ = planned_csv(tmp_path, sc)
    sc.write_text(sc.read_text() + "\n# edited after planning\n")
    rc, out = _cli(capsys, "upload", str(csv), "--port", line.host_path, "--quiet")
    assert rc == 0 and "changed since planning (give --scenario)" in out, out
