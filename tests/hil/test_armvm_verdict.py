"""hil/armvm/run.py: what a guest console means (run and drill split, the bus-off verdict, degradation)."""

from __future__ import annotations

import json
from typing import Any

from hil.armvm import run

STOP = (
    "ovf-fw: stopping (signal), {cycles} cycles, {overruns} overruns, faults {faults} "
    "(first {first}, node 0, code 0x0, cycle 9), telemetry dropped 0"
)


def _console(
    run_faults: str, drill_faults: str, drill_first: str, drill_ok: bool = True, run_first: str = "signal"
) -> str:
    drives: dict[str, Any] = {"ok": True, "syncs": 1400, "sync_interval_periods": {"max": 1.2}}
    drill: dict[str, Any] = {"ok": drill_ok, "syncs": 700, "sync_interval_periods": {"max": 30.0}}
    return "\n".join(
        [
            "ARMVM-BOOTED: 8.66 6.1.0-59-armmp armv7l",
            "ARMVM-CLOCKSOURCE: arch_sys_counter",
            "ARMVM-STEP: cansmoke 8.99",
            "cansmoke: OK vcan0 123#DEADBEEF01020304 round trip 6489 us",
            "ARMVM-STEP: bench 9.00",
            "cansmoke: bench 200000 iterations 0.5636 us/iter (x=-0.234976)",
            "ARMVM-STEP: firmware 9.11 load 0.16 0.03 0.01 1/46 96",
            STOP.format(cycles=1400, overruns=12, faults=run_faults, first=run_first),
            "ARMVM-JSON: " + json.dumps(drives),
            "ARMVM-STEP: drill 70.0",
            STOP.format(cycles=700, overruns=7, faults=drill_faults, first=drill_first),
            "ARMVM-JSON: " + json.dumps(drill),
            "ARMVM-STEP: done 101.0 load 0.60 0.17 0.06 2/46 101",
            "ARMVM-RC: 0",
        ]
    )


def test_run_and_drill_are_told_apart() -> None:
    res = run.parse_console(_console("0x0800", "0x0804", "can_bus"))
    assert res["fw_stop"]["cycles"] == 1400 and res["drill_fw_stop"]["cycles"] == 700
    assert res["drives"]["syncs"] == 1400 and res["drill_drives"]["syncs"] == 700
    assert res["drill_fw_stop"]["first_fault"] == "can_bus"
    assert res["guest_clocksource"] == "arch_sys_counter" and res["cansmoke_ok"]
    assert res["rk4_us_per_iter"] == 0.5636 and res["job_rc"] == 0


def test_bus_off_must_latch_on_the_arm_kernel_only() -> None:
    seen = run.parse_console(_console("0x0800", "0x0804", "can_bus"))
    assert run.verdict(seen, arm_kernel=True) == [] and seen["drill_busoff_detected"]
    # Another fault first (a starved guest's heartbeat) still counts when the bus-off bit is set.
    late = run.parse_console(_console("0x0800", "0x0805", "heartbeat"))
    assert run.verdict(late, arm_kernel=True) == []
    missed = run.parse_console(_console("0x0800", "0x0800", "signal"))
    assert any("FW_FAULT_CAN_BUS" in p for p in run.verdict(missed, arm_kernel=True))
    # Under qemu-user the firmware cannot see error frames: reported, not a failure of today's path.
    missed = run.parse_console(_console("0x0800", "0x0800", "signal"))
    assert run.verdict(missed, arm_kernel=False) == [] and not missed["drill_busoff_detected"]


def test_a_failed_exchange_or_a_missing_line_fails() -> None:
    broken = run.parse_console(_console("0x0800", "0x0804", "can_bus", drill_ok=False))
    assert any("drill" in p for p in run.verdict(broken, arm_kernel=True))
    text = _console("0x0800", "0x0804", "can_bus")
    head = text.split("ARMVM-STEP: drill")[0].replace("ARMVM-JSON: ", "ARMVM-XSON: ")
    cut = run.parse_console(head + "ARMVM-STEP: drill" + text.split("ARMVM-STEP: drill")[1])
    assert any("no ARMVM-JSON" in p for p in run.verdict(cut, arm_kernel=True))


def test_degradation_is_reported_not_failed() -> None:
    res = run.parse_console(_console("0x0801", "0x0804", "can_bus", run_first="heartbeat"))
    d = run.degraded(res)
    assert any("12 firmware overruns" in x for x in d) and any("heartbeat" in x for x in d)
    assert run.verdict(res, arm_kernel=True) == []
