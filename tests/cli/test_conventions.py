"""The `host` command's conventions: help with description, examples and environment; checked environment;
machine-readable status and its exit status; a refused start that names the firmware's state."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest
from link import trajgen
from link.conftest import Firmware, firmware, harnesses, line  # noqa: F401 (fixtures)
from link.relay import Relay

from host import env
from host.cli import build_parser, main

LINK_COMMANDS = ("upload", "status", "start", "stop", "log", "monitor")


def subcommands() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    (sub,) = (a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


def test_every_subcommand_has_a_description_and_an_example() -> None:
    cmds = subcommands()
    assert {"plan", "upload", "status", "start", "stop", "log", "plot", "monitor"} <= set(cmds)
    for name, p in cmds.items():
        text = p.format_help()
        assert p.description and len(p.description) > 40, name
        assert "examples:" in text and f"host {name} " in text.split("examples:", 1)[1], name
        # every option has a help text
        for a in p._actions:
            assert a.help, f"host {name} {a.option_strings}: no help"


def test_every_environment_variable_is_documented_with_its_default() -> None:
    cmds = subcommands()
    for text in [build_parser().format_help(), *(cmds[c].format_help() for c in LINK_COMMANDS)]:
        for v in env.VARIABLES:
            assert v.name in text and f"(default {v.default})" in text
    # --port shows where its default comes from, not an already-resolved value
    assert "default: $OVF_PORT, else /dev/ttyUSB0" in " ".join(cmds["status"].format_help().split())


@pytest.mark.parametrize(
    ("name", "value", "message"),
    [
        ("OVF_BAUD", "fast", "environment variable OVF_BAUD: 'fast' is not a supported baud rate"),
        ("OVF_BAUD", "1234", "use one of 9600, 19200"),
        ("OVF_PORT", " ", "environment variable OVF_PORT: empty"),
    ],
)
def test_a_bad_environment_variable_is_a_one_line_usage_error(
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    tmp_path: Path,
    name: str,
    value: str,
    message: str,
) -> None:
    monkeypatch.setenv(name, value)
    root = Path(__file__).resolve().parents[2]
    assert main(["plan", str(root / "scenarios/paper.toml"), "-o", str(tmp_path / "t.csv")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err
    assert not (tmp_path / "t.csv").exists()


def test_bad_baud_option_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["status", "--baud", "fast"])
    assert exc.value.code == 2
    assert "not a supported baud rate" in capsys.readouterr().err.strip().splitlines()[-1]


def test_version() -> None:
    import host

    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0 and host.__version__


def test_status_json_and_exit_status(
    firmware: Firmware,  # noqa: F811
    line: Relay,  # noqa: F811
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setenv("OVF_PORT", line.host_path)  # the environment's port is used
    assert main(["status", "--json"]) == 0
    st = json.loads(capsys.readouterr().out)
    assert st["state_name"] == "idle" and st["fault_names"] == [] and st["port"] == line.host_path
    assert st["firmware"]["fw_version"] and isinstance(st["traj_sha"], str)


def test_latched_faults_fail_status_and_a_refused_start_names_the_state(
    harnesses: dict[str, Path],  # noqa: F811
    line: Relay,  # noqa: F811
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    with Firmware(harnesses["native"], False, line.fw_path, tmp_path, ("500", "0x10")):
        csv = trajgen.write(tmp_path / "t.csv", trajgen.table(0.5))
        assert main(["upload", str(csv), "--port", line.host_path, "--quiet"]) == 0
        capsys.readouterr()
        assert main(["status", "--port", line.host_path, "--json"]) == 1
        st = json.loads(capsys.readouterr().out)
        assert st["state_name"] == "fault" and st["fault_names"] == ["vision"]
        assert main(["start", "--port", line.host_path]) == 1
        err = capsys.readouterr().err
        assert "refused START in state fault" in err and "vision" in err and "--reset-faults" in err, err
        assert err.count("\n") == 1


ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("command", ["plan", "log", "plot"])
def test_an_output_in_a_missing_folder_is_refused_naming_it(
    command: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "no" / "such" / "out.csv"
    argv = {
        "plan": ["plan", str(ROOT / "scenarios/paper.toml"), "-o", str(out)],
        "log": ["log", "--port", "/nonexistent", "-o", str(out)],
        "plot": ["plot", str(tmp_path / "run.csv"), "-o", str(out.with_suffix(".png"))],
    }[command]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert f"folder {tmp_path / 'no' / 'such'} does not exist" in err and err.count("\n") == 1, err
    assert not (tmp_path / "no").exists()


def test_table2_reference_only_in_the_papers_summary(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    copy = tmp_path / "renamed.toml"
    copy.write_text((ROOT / "scenarios/paper.toml").read_text())
    assert main(["plan", str(copy), "-o", str(tmp_path / "a.csv")]) == 0
    assert "Table 2 reference" in capsys.readouterr().out
    other = ROOT / "scenarios/above_obstacle.toml"
    assert main(["plan", str(other), "-o", str(tmp_path / "b.csv")]) == 0
    out = capsys.readouterr().out
    assert "final error:" in out and "Table 2" not in out
