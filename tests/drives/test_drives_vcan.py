"""On a real vcan bus (run-on-vcan guest): `host drives` against the C drive model and against LocalNode
drives, and the firmware flying LocalNode drives (bring-up, flight, CSP drill, restart after SIGTERM)."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path
from typing import Any

import pytest

from hil.vm import guestjob

pytestmark = pytest.mark.hil

REPO = Path(__file__).resolve().parents[2]
FW = "build/native/firmware/ovf-fw"
MARK = "DRIVES-VCAN-JSON: "


@pytest.fixture(scope="module")
def res() -> dict[str, Any]:
    mk = subprocess.run(["make", "-s", FW], cwd=REPO, capture_output=True, text=True, check=False)
    assert mk.returncode == 0, mk.stdout + mk.stderr
    # one vCPU (the default): with two, the TCG guest's clock ran ahead of the host's on a loaded machine
    job = ["tests/drives/drives_vcan_guest.py", "--fw", str(REPO / FW)]
    out, _ = guestjob.run_json(job, MARK, os.environ.get("HIL_DRIVES_TIMEOUT", "1500"))
    (REPO / "build" / "hil").mkdir(parents=True, exist_ok=True)
    (REPO / "build" / "hil" / "drives-vcan.json").write_text(json.dumps(out, indent=1))
    return out


def mismatch_objects(lines: list[str]) -> set[str]:
    return {ln.split(": ")[1].split()[0] for ln in lines if ": expected " in ln}


@pytest.mark.parametrize("drives", ["c_model", "localnode"])
def test_host_drives_on_vcan(res: dict[str, Any], drives: str) -> None:
    r = res[drives]
    assert "error" not in r, r
    scan = json.loads(r["scan"]["out"][-1])
    assert r["scan"]["rc"] == 0 and sorted(scan["nodes"]) == ["1", "2", "3"]
    for n, info in scan["nodes"].items():
        assert info["objects"]["0x1018:01"] == 0x4F5646 and info["objects"]["0x1800:01"] == 0x180 + int(n)
    # at power-on every object is as the EDS and the firmware config say, except the mode where the drive
    # does not start in CST: check names exactly those
    off = {f"0x{i:04X}:00" for i in (0x6060, 0x6061) if any(x["objects"][f"0x{i:04X}:00"] != 10 for x in
                                                             scan["nodes"].values())}  # fmt: skip
    assert mismatch_objects(r["check"]["out"]) == off, r["check"]["out"]
    assert r["check"]["rc"] == (1 if off else 0), r["check"]
    assert r["configure"]["rc"] == 0, r["configure"]
    assert r["check_after"]["rc"] == 0 and r["check_after"]["out"][-1] == "check: 3 node(s) as configured"


def test_bring_up_against_localnode_drives(res: dict[str, Any]) -> None:
    d = res["drill"]
    assert "error" not in d, d
    st = d["bring_up"]["status"]
    assert st["state_name"] == "idle" and st["fault_names"] == [], st
    assert all(x["nmt"] == 0x05 and x["state"] == "switch on disabled" for x in d["bring_up"]["drives"])


def test_short_flight_moves_the_joints(res: dict[str, Any]) -> None:
    f = res["drill"]["flight"]
    assert f["upload_rc"] == 0 and f["start_rc"] == 0
    assert "running" in f["seen"] and f["status"]["state_name"] == "idle" and f["status"]["fault_names"] == []
    assert max(abs(m) for m in f["joint_move_rad"]) > 0.05  # the trajectory moves the joints by 0.15 rad
    assert max(f["max_torque_Nm"]) > 0
    assert all(x["state"] == "switch on disabled" for x in f["drives"])


def test_drive_left_in_csp_is_refused(res: dict[str, Any]) -> None:
    c = res["drill"]["csp"]
    assert c["status"]["state_name"] == "fault" or c["start_rc"] != 0
    assert {"drive_mode", "drive_config"} & set(c["status"]["fault_names"]), c["status"]
    assert "running" not in c["seen"] and "holding" not in c["seen"]
    assert max(abs(m) for m in c["joint_move_rad"]) < 1e-3  # it never flew
    assert c["reset_rc"] == 0 and c["after_reset"]["state_name"] == "idle"


def test_restart_after_sigterm(res: dict[str, Any]) -> None:
    r = res["drill"]["restart"]
    assert r["sigterm_rc"] == 0
    assert all(x["state"] != "fault" for x in r["drives_while_down"]), r["drives_while_down"]
    assert r["status"]["state_name"] == "idle" and r["status"]["fault_names"] == [], r["status"]
    assert all(x["state"] != "fault" for x in r["drives"])
    f = r["flight"]
    assert f["start_rc"] == 0 and "running" in f["seen"] and f["status"]["state_name"] == "idle"
