"""HIL rig, pure parts: the simulated CiA 402 drive (state machine, PDO scaling, NMT, heartbeat, EMCY)."""

from __future__ import annotations

import math

import pytest

from hil import cia402
from hil.cia402 import Drive, DriveParams, State


def drive(**kw: object) -> Drive:
    p = DriveParams(node_id=2, rpdo_cob_id=0x202, tpdo_cob_id=0x182, **kw)  # type: ignore[arg-type]
    d = Drive(p)
    d.power_on(0.0)
    return d


def state(d: Drive) -> State:
    """The drive's state (a call, so that the type checker does not narrow it across events)."""
    return d.state


def rpdo(d: Drive, cw: int, permille: int = 0, t: float = 0.0, period: float = 0.01) -> None:
    d.on_rpdo(cia402.encode_rpdo(cw, permille))
    d.sync(t, period)


def enable(d: Drive) -> None:
    d.on_nmt(bytes([cia402.NMT_CMD_START, 0]), 0.0)
    for cw in (0x0006, 0x0007, 0x000F):
        rpdo(d, cw)
    assert state(d) is State.OPERATION_ENABLED


def test_boot_up_message_then_pre_operational() -> None:
    d = drive()
    assert d.take_output() == [(0x702, b"\x00")]
    assert d.nmt == cia402.NMT_PRE_OPERATIONAL and state(d) is State.SWITCH_ON_DISABLED


def test_nmt_addressing_and_rpdo_ignored_unless_operational() -> None:
    d = drive()
    d.on_nmt(bytes([cia402.NMT_CMD_START, 3]), 0.0)  # another node
    assert d.nmt == cia402.NMT_PRE_OPERATIONAL
    rpdo(d, 0x0006)
    assert state(d) is State.SWITCH_ON_DISABLED
    d.on_nmt(bytes([cia402.NMT_CMD_START, 2]), 0.0)
    assert d.nmt == cia402.NMT_OPERATIONAL
    rpdo(d, 0x0006)
    assert state(d) is State.READY


def test_enable_sequence_and_statuswords_decode() -> None:
    d = drive()
    d.on_nmt(bytes([cia402.NMT_CMD_START, 0]), 0.0)
    seen = []
    for cw in (0x0000, 0x0006, 0x0007, 0x000F):
        rpdo(d, cw)
        seen.append(cia402.decode_statusword(d.statusword()))
    assert seen == [State.SWITCH_ON_DISABLED, State.READY, State.SWITCHED_ON, State.OPERATION_ENABLED]
    for s in State:
        assert cia402.decode_statusword(cia402.STATUSWORD[s] | cia402.REMOTE_BIT) is s


def test_torque_scaling_limit_and_direction() -> None:
    d = drive(direction=-1, max_torque_nm=4.0)
    enable(d)
    rpdo(d, 0x000F, 250)  # 25 % of 100 * 0.1 N m = 2.5 N m, joint sign reversed
    assert d.torque_cmd == pytest.approx(-2.5)
    rpdo(d, 0x000F, 900)  # 9 N m demanded, the drive limits to 4 N m
    assert d.torque_cmd == pytest.approx(-4.0)
    rpdo(d, 0x0007, 900)  # disable operation: no torque
    assert state(d) is State.SWITCHED_ON and d.torque_cmd == 0.0


def test_quick_stop_ramps_to_zero_then_switch_on_disabled() -> None:
    d = drive(quick_stop_ramp_s=0.02)
    enable(d)
    rpdo(d, 0x000F, 100, t=0.0)
    assert d.torque_cmd == pytest.approx(1.0)
    rpdo(d, 0x0002, 0, t=0.01, period=0.01)
    assert state(d) is State.QUICK_STOP_ACTIVE and 0.0 < d.torque_cmd < 1.0
    rpdo(d, 0x0002, 0, t=0.02, period=0.01)
    assert state(d) is State.SWITCH_ON_DISABLED and d.torque_cmd == 0.0
    rpdo(d, 0x000F, 100)  # option code 2: no way back to Operation enabled without the sequence
    assert state(d) is State.SWITCH_ON_DISABLED and d.torque_cmd == 0.0


def test_injected_fault_emcy_zero_torque_and_reset_edge() -> None:
    d = drive()
    enable(d)
    d.take_output()
    rpdo(d, 0x000F, 300)
    d.raise_fault(cia402.EMCY_OVERCURRENT, cia402.ERROR_REGISTER_CURRENT)
    out = d.take_output()
    assert out[0][0] == 0x082 and out[0][1][:3] == bytes([0x10, 0x23, 0x02])
    assert cia402.decode_statusword(d.statusword()) is State.FAULT_REACTION
    rpdo(d, 0x000F, 300)
    assert state(d) is State.FAULT and d.torque_cmd == 0.0
    rpdo(d, 0x0080)  # a level without an edge first? cw_prev was 0x000F: this is the rising edge
    assert state(d) is State.SWITCH_ON_DISABLED
    assert d.take_output()[-1] == (0x082, cia402.encode_emcy(0, 0))


def test_fault_reset_needs_a_rising_edge() -> None:
    d = drive()
    enable(d)
    d.raise_fault(cia402.EMCY_OVERCURRENT, cia402.ERROR_REGISTER_CURRENT)
    rpdo(d, 0x0080)  # reaction cycle: Fault reaction active -> Fault, bit 7 now high
    assert state(d) is State.FAULT
    rpdo(d, 0x0080)  # still high: no edge
    assert state(d) is State.FAULT
    rpdo(d, 0x0000)
    rpdo(d, 0x0080)
    assert state(d) is State.SWITCH_ON_DISABLED


def test_wrong_rpdo_length_is_a_drive_fault() -> None:
    d = drive()
    enable(d)
    d.take_output()
    d.on_rpdo(b"\x0f\x00\x10")
    assert state(d) is State.FAULT_REACTION
    assert d.take_output()[0][1][:2] == cia402.EMCY_PDO_LENGTH.to_bytes(2, "little")


def test_heartbeat_producer_period_and_consumer_timeout() -> None:
    d = drive()
    d.take_output()
    d.on_nmt(bytes([cia402.NMT_CMD_START, 0]), 0.0)
    sent = []
    for i in range(1, 31):  # 300 ms of 10 ms cycles
        d.tick(i * 0.01)
        sent += [(i, f) for f in d.take_output()]
    assert [i for i, _ in sent] == [10, 20, 30] and all(f == (0x702, b"\x05") for _, f in sent)
    d.on_master_heartbeat(b"\x05", 0.30)
    d.tick(0.55)
    assert state(d) is State.SWITCH_ON_DISABLED  # 250 ms: still fine
    d.tick(0.61)
    assert state(d) is State.FAULT_REACTION
    assert (0x082, cia402.encode_emcy(cia402.EMCY_HEARTBEAT, cia402.ERROR_REGISTER_COMMUNICATION)) in d.out


def test_tpdo_encoder_and_velocity_scaling() -> None:
    p = DriveParams(
        node_id=1,
        rpdo_cob_id=0x201,
        tpdo_cob_id=0x181,
        counts_per_rev=524288.0,
        offset_counts=1000.0,
        direction=-1,
        gear_ratio=100.0,
        velocity_lsb_rpm=1.0,
    )
    d = Drive(p)
    d.power_on(0.0)
    cob, data = d.tpdo(0.5, 0.2)
    sw, pos, v = cia402.decode_tpdo(data)
    assert cob == 0x181 and cia402.decode_statusword(sw) is State.SWITCH_ON_DISABLED
    # docs/can.md: theta = d * 2 pi (pos - offset) / cpr, dtheta = d * v * lsb * 2 pi / 60 / G
    assert -2 * math.pi * (pos - 1000) / 524288 == pytest.approx(0.5, abs=2 * math.pi / 524288)
    assert -v * 2 * math.pi / 60 / 100 == pytest.approx(0.2, abs=1.1e-3)
    _, data = d.tpdo(0.0, 100.0)  # far beyond the 16-bit range: saturates
    assert cia402.decode_tpdo(data)[2] == -32767


@pytest.mark.parametrize(
    ("state", "cw", "expect"),
    [
        (State.OPERATION_ENABLED, 0x0000, State.SWITCH_ON_DISABLED),
        (State.OPERATION_ENABLED, 0x0006, State.READY),
        (State.READY, 0x0002, State.SWITCH_ON_DISABLED),
        (State.SWITCHED_ON, 0x0002, State.SWITCH_ON_DISABLED),
        (State.QUICK_STOP_ACTIVE, 0x000F, State.QUICK_STOP_ACTIVE),
        (State.QUICK_STOP_ACTIVE, 0x0000, State.SWITCH_ON_DISABLED),
        (State.SWITCH_ON_DISABLED, 0x000F, State.SWITCH_ON_DISABLED),
        (State.FAULT, 0x000F, State.FAULT),
    ],
)
def test_transition_table(state: State, cw: int, expect: State) -> None:
    assert cia402.next_state(state, cw, cw) is expect
