"""The python-canopen LocalNode CiA 402 drive (hil/thirdparty): power state machine, modes, PDOs, heartbeat
consumer, EMCY, NMT resets, the CiA 301 remapping rules; on a python-can virtual bus with a fake clock."""

from __future__ import annotations

from collections.abc import Iterator

import canopen
import pytest
from canopen.sdo.exceptions import SdoAbortedError
from thirdparty_bus import Rig, close, make_rig, wait_until

from hil.thirdparty import drive as dv


@pytest.fixture
def rig() -> Iterator[Rig]:
    r = make_rig(nodes=(1,))
    yield r
    close(r)


@pytest.fixture
def sdo(rig: Rig) -> Iterator[canopen.RemoteNode]:
    net = canopen.Network()
    net.connect(interface="virtual", channel=rig.channel)
    node = canopen.RemoteNode(1, canopen.ObjectDictionary())  # type: ignore[no-untyped-call]
    node.sdo.RESPONSE_TIMEOUT = 5.0
    net.add_node(node)
    yield node
    net.disconnect()


def write(node: canopen.RemoteNode, index: int, sub: int, value: int, size: int) -> None:
    node.sdo.download(index, sub, value.to_bytes(size, "little", signed=value < 0))


def read(node: canopen.RemoteNode, index: int, sub: int = 0) -> int:
    return int.from_bytes(node.sdo.upload(index, sub)[:4], "little")


def cycle(rig: Rig, cw: int, torque: int = 0, mode: int = 10, dt: float = 0.002) -> int:
    """One control cycle as the firmware runs it: RPDO1, SYNC; the statusword of the TPDO1 that answers."""
    d = rig.drives[1]
    rig.clock.t += dt
    rig.send(0x201, cw.to_bytes(2, "little") + torque.to_bytes(2, "little", signed=True) + bytes([mode]))
    n0 = d.sync_count
    rig.send(0x080, b"")
    assert wait_until(lambda: d.sync_count > n0)
    frames = [f for f in rig.frames(0.3) if f[0] == 0x181]
    assert frames
    return int.from_bytes(frames[-1][1][0:2], "little")


def start(rig: Rig) -> None:
    rig.send(0x000, bytes([0x01, 1]))
    assert wait_until(lambda: rig.drives[1].nmt_state == dv.NMT_OPERATIONAL)


def test_power_on_boot_up_and_not_ready_phase(rig: Rig) -> None:
    d = rig.drives[1]
    assert (0x701, b"\x00") in rig.frames(0.5)  # boot-up message
    assert d.state == dv.NOT_READY and d.get(0x6041) & 0x4F == 0x00
    rig.clock.t += 0.019
    d.tick()
    assert d.state == dv.NOT_READY
    rig.clock.t += 0.002  # 0x2104 = 20 ms
    d.tick()
    assert d.state == dv.SWITCH_ON_DISABLED and d.get(0x6041) == 0x0240


def test_enable_in_cst_with_delays_follows_torque(rig: Rig, sdo: canopen.RemoteNode) -> None:
    d, j = rig.drives[1], rig.joints[1]
    rig.clock.t += 0.05
    d.tick()
    write(sdo, 0x2100, 0, 5, 2)  # switch-on delay 5 ms
    write(sdo, 0x2101, 0, 20, 2)  # enable delay 20 ms
    write(sdo, 0x6060, 0, 10, 1)
    assert read(sdo, 0x6061) == 10
    start(rig)
    assert cycle(rig, 0x0006) & 0x6F == 0x21  # ready to switch on
    sw = cycle(rig, 0x000F)  # from Ready: through Switched on (after 5 ms) to Operation enabled (20 ms later)
    assert sw & 0x6F == 0x21
    seen = []
    for _ in range(20):
        seen.append(cycle(rig, 0x000F) & 0x6F)
    assert 0x23 in seen and seen[-1] == 0x27 and seen.index(0x27) > seen.index(0x23)
    sw = cycle(rig, 0x000F, 500)
    assert sw & 0x1000 and sw & 0x0010  # following the torque target, voltage enabled
    assert d.torque_nm == pytest.approx(0.5 * 0.1 * 100)
    for _ in range(5):
        j.step(0.002)
        cycle(rig, 0x000F, 500)
    assert j.rate_rad_s > 0.5 and j.angle_rad > 0


def test_csp_is_accepted_but_torque_is_not_followed(rig: Rig, sdo: canopen.RemoteNode) -> None:
    d = rig.drives[1]
    rig.clock.t += 0.05
    d.tick()
    with pytest.raises(SdoAbortedError) as e:
        write(sdo, 0x6060, 0, 3, 1)  # profile velocity: not supported
    assert e.value.code == 0x06090030
    write(sdo, 0x6060, 0, 8, 1)
    start(rig)
    cycle(rig, 0x0006, mode=8)
    for _ in range(3):
        sw = cycle(rig, 0x000F, 800, mode=8)
    assert sw & 0x6F == 0x27 and not sw & 0x1000  # Operation enabled, target torque ignored
    assert d.torque_nm == 0.0 and rig.joints[1].torque == 0.0
    assert read(sdo, 0x6061) == 8
    sw = cycle(rig, 0x000F, 800, mode=3)  # an unsupported mode in the RPDO is not taken
    assert read(sdo, 0x6061) == 8 and not sw & 0x1000


def test_heartbeat_loss_faults_and_reset_needs_the_cause_gone(rig: Rig) -> None:
    d = rig.drives[1]
    rig.clock.t += 0.05
    d.tick()
    start(rig)
    rig.send(0x77F, b"\x05")
    assert wait_until(lambda: d.consumers[127][1] is not None)
    cycle(rig, 0x0006)
    cycle(rig, 0x000F)
    assert cycle(rig, 0x000F) & 0x6F == 0x27
    rig.clock.t += 0.301  # 0x1016: node 127, 300 ms
    d.tick()
    assert d.state == dv.FAULT_REACTION
    emcy = [f for f in rig.frames(0.3) if f[0] == 0x081]
    assert emcy and emcy[0][1][0:2] == (0x8130).to_bytes(2, "little")
    rig.clock.t += 0.011
    d.tick()
    assert d.state == dv.FAULT and d.get(0x6041) & 0x4F == 0x08 and d.get(0x603F) == 0x8130
    cycle(rig, 0x0000)
    assert cycle(rig, 0x0080) & 0x4F == 0x08  # the edge, with the master still silent: stays in Fault
    cycle(rig, 0x0000)
    rig.send(0x77F, b"\x05")
    assert wait_until(lambda: d.fault_cause is None)
    assert cycle(rig, 0x0080) & 0x4F == 0x40  # now Switch on disabled
    rig.frames(0.1)
    assert (0x081, bytes(8)) in rig.log  # EMCY 0x0000: error reset


def test_quick_stop_option_codes(rig: Rig, sdo: canopen.RemoteNode) -> None:
    d = rig.drives[1]
    rig.clock.t += 0.05
    d.tick()
    start(rig)
    for code, after_ramp in ((2, 0x40), (6, 0x07)):
        write(sdo, 0x605A, 0, code, 2)
        cycle(rig, 0x0006)
        cycle(rig, 0x000F)
        assert cycle(rig, 0x000F) & 0x6F == 0x27
        assert cycle(rig, 0x0002) & 0x6F == 0x07  # quick stop active during the 10 ms ramp
        if code == 2:
            cycle(rig, 0x0000, dt=0.004)  # disable voltage does not cut a code-2 ramp short
            assert d.state == dv.QUICK_STOP
        for _ in range(6):
            sw = cycle(rig, 0x0002)
        assert sw & (0x6F if after_ramp == 0x07 else 0x4F) == after_ramp
        if code == 6:
            assert sw & 0x0400  # standing still in Quick stop active
            assert cycle(rig, 0x0000) & 0x4F == 0x40


def test_remapping_follows_cia301(rig: Rig, sdo: canopen.RemoteNode) -> None:
    with pytest.raises(SdoAbortedError) as e:
        write(sdo, 0x1A00, 1, 0x60410010, 4)  # PDO valid
    assert e.value.code == 0x06010000
    write(sdo, 0x1800, 1, 0x80000181, 4)
    with pytest.raises(SdoAbortedError) as e:
        write(sdo, 0x1A00, 1, 0x60410010, 4)  # sub 0 still 3
    assert e.value.code == 0x06010000
    write(sdo, 0x1A00, 0, 0, 1)
    write(sdo, 0x1A00, 1, 0x60760020, 4)  # 0x6076 is not mappable
    with pytest.raises(SdoAbortedError) as e:
        write(sdo, 0x1A00, 0, 1, 1)
    assert e.value.code == 0x06040041
    for s, entry in enumerate((0x60640020, 0x606C0020, 0x60410010), start=1):
        write(sdo, 0x1A00, s, entry, 4)
    with pytest.raises(SdoAbortedError) as e:
        write(sdo, 0x1A00, 0, 3, 1)  # 80 bits
    assert e.value.code == 0x06040042
    write(sdo, 0x1A00, 0, 2, 1)
    with pytest.raises(SdoAbortedError) as e:
        write(sdo, 0x1800, 1, 0x190, 4)  # valid, other COB-ID than the one it had: fine (was invalid)
        write(sdo, 0x1800, 1, 0x191, 4)  # a valid PDO's COB-ID cannot change
    assert e.value.code == 0x06090030
    assert read(sdo, 0x1800, 1) == 0x190


def test_reset_communication_restores_comm_objects_and_keeps_the_power_state(
    rig: Rig, sdo: canopen.RemoteNode
) -> None:
    d = rig.drives[1]
    rig.clock.t += 0.05
    d.tick()
    write(sdo, 0x1017, 0, 50, 2)
    write(sdo, 0x6060, 0, 10, 1)
    start(rig)
    cycle(rig, 0x0006)
    assert d.state == dv.READY
    rig.frames(0.05)
    rig.send(0x000, bytes([0x82, 1]))
    assert wait_until(lambda: d.nmt_state == dv.NMT_PREOP)
    assert (0x701, b"\x00") in rig.frames(0.3)
    assert read(sdo, 0x1017) == 100 and read(sdo, 0x6061) == 10  # comm area back, application kept
    assert d.state == dv.READY
    rig.send(0x000, bytes([0x81, 1]))  # reset node: the application too
    assert wait_until(lambda: d.state == dv.NOT_READY)
    assert read(sdo, 0x6061) == 0
