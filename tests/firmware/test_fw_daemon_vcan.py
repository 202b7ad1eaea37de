"""HIL layer: the ovf-fw daemon (native and ARM under qemu-arm) on a real vcan bus via run-on-vcan."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path
from typing import Any

import pytest

from hil.vm import guestjob

pytestmark = pytest.mark.hil

REPO = Path(__file__).resolve().parent.parent.parent
NATIVE = "build/native/firmware/ovf-fw"
ARM = "build/arm/firmware/ovf-fw"


@pytest.fixture(scope="module")
def smoke() -> dict[str, Any]:
    mk = subprocess.run(["make", NATIVE, ARM], cwd=REPO, capture_output=True, text=True, check=False)
    assert mk.returncode == 0, mk.stdout + mk.stderr
    job = ["tests/firmware/fw_daemon_smoke.py", "--native", NATIVE, "--arm", ARM]
    res, _ = guestjob.run_json(job, "FW-SMOKE-JSON: ", os.environ.get("HIL_FW_SMOKE_TIMEOUT", "600"))
    return res


@pytest.mark.parametrize("build", ["native", "arm"])
def test_boot_idle_emcy_and_sigterm(smoke: dict[str, Any], build: str) -> None:
    r = smoke[build]
    print(json.dumps(r))
    period_ms = r["dilation"] * 2.0
    assert r["rc"] == 0, r["stderr"]
    assert r["nmt_reset_at_boot"] == [1, 2, 3]  # the boot-up resets every drive's communication
    assert r["sdo_requests"] > 3 * 40  # identity, the DCF, 0x6060, read-back (docs/can.md 6)
    assert r["nmt_start"] == [1, 2, 3]  # NMT start to every drive, once configured
    assert r["syncs"] > 100 and r["master_heartbeats"] >= 3
    assert r["tpdos"] >= 2 * r["syncs"]  # the drives answer (almost) every SYNC
    assert r["idle_cws"] == [0]  # IDLE: disable voltage, no fault latched
    assert (
        r["emcy_reaction_ms"] is not None and r["emcy_reaction_ms"] <= 5 * period_ms
    )  # <= 1 cycle in firmware time; guest wake-up jitter
    assert r["emcy_cws_tail"] == [2] and r["emcy_torque_zero"]  # quick stop, zero torque, latched
    assert r["shutdown_quick_stop_cycles"] >= 25  # shutdown_cycles (docs/can.md section 7)
    assert r["final_cws"] == [0, 0, 0] and r["nmt_reset_comm"] == [1, 2, 3]
