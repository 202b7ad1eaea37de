"""The C plant core through cffi: defaults, convergence, the drives' frames, the rig's configuration."""

from __future__ import annotations

import math
from typing import Any

import pytest

from hil import disturb, fwconf, plant
from hil.paths import SCENARIO
from host._shared import ffi, lib
from host.plan import scenario

Q0 = list(scenario.load(SCENARIO).q0)


def _plant(effects: int | None = None) -> tuple[Any, Any]:
    cfg = ffi.new("hilp_config *")
    lib.hilp_config_default(cfg)
    if effects is not None:
        cfg.effects = effects
    st = ffi.new("hilp_state *")
    assert lib.hilp_init(st, cfg, Q0) == lib.FFD_OK
    return cfg, st


def test_defaults_agree_with_hil_disturb() -> None:
    d = disturb.Disturbances()
    cfg, _ = _plant()
    assert cfg.effects == lib.HILP_ALL_EFFECTS
    assert cfg.current_lag_s == d.current_lag_s
    assert cfg.torque_limit_Nm == d.torque_limit_nm
    assert cfg.coulomb_Nm == d.coulomb_nm
    assert cfg.viscous_Nm_s == d.viscous_nms
    assert cfg.friction_vel_rad_s == d.friction_vel_rad_s
    assert cfg.encoder_step_counts == d.encoder_step_counts
    assert cfg.tilt_force_N == d.tilt_force_n
    assert cfg.tilt_direction_rad == pytest.approx(math.radians(d.tilt_direction_deg))


def _run_c(substep_s: float) -> list[float]:
    cfg, st = _plant()
    cfg.substep_s = substep_s
    tau = ffi.new("double[3]")
    for k in range(2000):
        tau[0:3] = _torques(0.002 * k)
        assert lib.hilp_step(st, cfg, tau, 0.002) == lib.FFD_OK
    return [float(st.q[i]) for i in range(6)]


def _torques(t: float) -> list[float]:
    return [0.3 * math.sin(1.5 * t), -0.2 * math.sin(0.9 * t), 0.1 * math.cos(0.7 * t)]


def test_c_plant_converges() -> None:
    """4 s of a manoeuvre-like torque profile with every effect on.

    The C core evaluates friction and the lagged torque at every RK4 stage: at 2 ms sub-steps it is
    within 2.2e-7 rad of a 62.5 us reference (fourth order; a first-order scheme is 3.1e-4 off).
    """
    ref = _run_c(0.0000625)
    c = _run_c(0.002)
    assert max(abs(a - b) for a, b in zip(c, ref, strict=True)) < 1e-6


def _cst_bus() -> Any:
    """The plant's bus, every drive in cyclic synchronous torque (the firmware's boot-up writes it by SDO)."""
    bus = ffi.new("hilp_bus *")
    lib.hilp_bus_default(bus)
    for j in range(3):
        assert lib.hilp_drive_configure(ffi.addressof(bus.drive[j]), 0x6060, 0, 10) == 0
    return bus


def test_drive_sequence_through_cffi() -> None:
    cfg, st = _plant()
    bus = _cst_bus()
    out = ffi.new("hilp_frame[32]")
    status = ffi.new("ffd_status *")
    assert lib.hilp_bus_power_on(bus, 0.0, out, 32) == 3
    inp = ffi.new("hilp_frame[4]")
    inp[0].id, inp[0].dlc, inp[0].data[0], inp[0].data[1] = 0x000, 2, 0x01, 0
    lib.hilp_bus_rx(bus, st, cfg, inp, 1, 0.02, 0.002, out, 32, status)  # past the 20 ms initialisation
    seen = []
    for k, cw in enumerate([0x06, 0x07, 0x0F, 0x0F]):
        for j in range(3):
            f = inp[j]
            f.id, f.dlc = 0x201 + j, 4
            f.data[0:4] = [cw, 0, 100, 0]  # 100 per mille = 1 N m
        inp[3].id, inp[3].dlc = 0x080, 0
        n = lib.hilp_bus_rx(bus, st, cfg, inp, 4, 0.02 + 0.002 * (k + 1), 0.002, out, 32, status)
        assert status[0] == lib.FFD_OK
        tpdo = [out[i] for i in range(n) if out[i].id == 0x181]
        assert len(tpdo) == 1 and tpdo[0].dlc == 6  # TPDO1: statusword, position
        assert [out[i].dlc for i in range(n) if out[i].id == 0x281] == [4]  # TPDO2: velocity 0x606C
        seen.append(tpdo[0].data[0] | tpdo[0].data[1] << 8)
    assert seen == [0x0231, 0x0233, 0x1237, 0x1237]  # bit 4 voltage enabled, 9 remote, 12 follows target
    assert list(st.tau_cmd) == [1.0, 1.0, 1.0]


def test_frame_is_a_struct_can_frame_and_pump_over_socketpair() -> None:
    """hilp_frame has struct can_frame's layout; hilp_bus_pump runs a cycle on a datagram socket."""
    import socket
    import struct

    assert ffi.sizeof("hilp_frame") == 16
    assert ffi.offsetof("hilp_frame", "data") == 8
    cfg, st = _plant()
    bus = _cst_bus()
    out = ffi.new("hilp_frame[8]")
    status = ffi.new("ffd_status *")
    rng = ffi.new("uint64_t *", 1)
    lib.hilp_bus_power_on(bus, 0.0, out, 8)
    fw, pl = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    with fw, pl:

        def frame(cob: int, data: bytes) -> bytes:
            return struct.pack("=IB3x8s", cob, len(data), data)

        fw.send(frame(0x000, bytes([0x01, 0])))
        assert lib.hilp_bus_pump(pl.fileno(), bus, st, cfg, 0.02, 0.002, 20, 0.0, rng, status) == 0
        for k, cw in enumerate([0x06, 0x07, 0x0F]):
            for j in range(3):
                fw.send(frame(0x201 + j, bytes([cw, 0, 100, 0])))
            fw.send(frame(0x080, b""))
            t = 0.02 + 0.002 * (k + 1)
            assert lib.hilp_bus_pump(pl.fileno(), bus, st, cfg, t, 0.002, 1000, 0.0, rng, status) == 1
        got = []
        fw.setblocking(False)
        try:
            while True:
                got.append(fw.recv(16))
        except BlockingIOError:
            pass
    last = [g for g in got if struct.unpack_from("=I", g)[0] == 0x181][-1]
    assert struct.unpack_from("<H", last, 8)[0] == 0x1237
    assert list(st.tau_cmd) == [1.0, 1.0, 1.0]


def test_rig_configuration_mapping(tmp_path: Any) -> None:
    """hil.plant maps Disturbances (0 = off) onto effect bits and the firmware config onto the drives."""
    d = disturb.Disturbances()
    assert plant.config(d).effects == lib.HILP_ALL_EFFECTS
    assert plant.config(d.without(*disturb.SWITCHES)).effects == 0
    assert plant.config(d.without("friction")).effects == lib.HILP_ALL_EFFECTS & ~lib.HILP_FRICTION
    fw = fwconf.parse(
        "joint2_gear_ratio = 50\njoint3_direction = -1\njoint1_node_id = 9\nsync_cob_id = 0x081\n"
    )
    c = plant.config(d, fw)
    assert (c.drive[1].gear_ratio, c.drive[2].direction, c.drive[0].gear_ratio) == (50.0, -1, 100.0)
    b = plant.bus(fw)
    od = b.drive[0].od
    assert (b.drive[0].node_id, od[lib.hilp_od_slot(0x1400, 1)], od[lib.hilp_od_slot(0x1800, 1)]) == (
        9,
        0x209,
        0x189,
    )
    assert od[lib.hilp_od_slot(0x1005, 0)] == 0x081 and od[lib.hilp_od_slot(0x1016, 1)] == 0x007F012C
    assert od[lib.hilp_od_slot(0x1014, 0)] == 0x89  # $NODEID of the EDS with the configured node
    assert od[lib.hilp_od_slot(0x1019, 0)] == 0  # no SYNC counter unless the firmware sends one
    counted = plant.bus(fwconf.parse("sync_counter_overflow = 16\n"))
    assert counted.drive[1].od[lib.hilp_od_slot(0x1019, 0)] == 16
    with pytest.raises(ValueError, match="hilp_config_check"):
        plant.config(d.replace(friction_vel_rad_s=0.0))
    assert plant.state_name(lib.HILP_OPERATION_ENABLED) == "operation enabled"
    assert plant.state_name(lib.HILP_FAULT) == "fault"


def test_eds_is_generated_from_the_drive() -> None:
    """drives/ovf-drive.eds is what hil.plant.eds makes of the C object dictionary (regenerate if not)."""
    from hil.plant import eds

    assert eds.EDS.read_text() == eds.render(), "run python -m hil.plant.eds"


def test_python_canopen_reads_the_eds_and_talks_to_the_sdo_server() -> None:
    """A third-party CANopen stack (python-canopen) parses the EDS and runs SDO transfers against the
    C drive: expedited and segmented uploads, a download, an abort, over python-can's virtual bus."""
    import threading

    import can
    import canopen

    from hil.plant import eds

    od: Any = canopen.import_od(str(eds.EDS), node_id=2)
    assert od[0x1017].default == 100 and od[0x1800][1].default == 0x182 and od[0x6041].pdo_mappable
    cfg, st = _plant()
    bus = ffi.new("hilp_bus *")
    lib.hilp_bus_default(bus)
    out = ffi.new("hilp_frame[32]")
    inb = ffi.new("hilp_frame[1]")
    status = ffi.new("ffd_status *")
    lib.hilp_bus_power_on(bus, 0.0, out, 32)
    channel = f"hilp-{id(bus)}"
    side = can.Bus(interface="virtual", channel=channel)
    stop = threading.Event()

    def serve() -> None:
        t = 0.02
        while not stop.is_set():
            m = side.recv(0.05)
            if m is None:
                continue
            inb[0].id, inb[0].dlc = m.arbitration_id, m.dlc
            inb[0].data[0 : m.dlc] = list(m.data)
            n = lib.hilp_bus_rx(bus, st, cfg, inb, 1, t, 0.002, out, 32, status)
            for i in range(n):
                f = out[i]
                side.send(
                    can.Message(arbitration_id=f.id, data=bytes(f.data[0 : f.dlc]), is_extended_id=False)
                )

    th = threading.Thread(target=serve, daemon=True)
    th.start()
    net = canopen.Network()
    net.connect(interface="virtual", channel=channel)
    try:
        node = net.add_node(2, od)
        assert node.sdo[0x1018][1].raw == 0x004F5646
        assert node.sdo[0x1008].raw == "OVF joint drive"  # segmented upload
        node.sdo[0x1017].raw = 250
        assert node.sdo[0x1017].raw == 250
        node.sdo.download(0x1017, 0, b"\x2c\x01", force_segment=True)  # segmented download
        assert node.sdo[0x1017].raw == 300
        assert node.sdo[0x6041].raw == 0x0250  # Switch on disabled, voltage enabled, remote
        with pytest.raises(canopen.SdoAbortedError) as e:
            node.sdo[0x1000].raw = 1
        assert e.value.code == 0x06010002
    finally:
        stop.set()
        th.join()
        net.disconnect()
        side.shutdown()


def test_plant_scaling_defaults_are_the_eds() -> None:
    """hilp_config_default's drive scaling is the one of drives/ovf-drive.eds (read here as plain INI)."""
    import configparser

    ini = configparser.ConfigParser()
    ini.optionxform = str  # type: ignore[assignment,method-assign]
    ini.read(plant.EDS)

    def default(section: str) -> float:
        return float(int(ini[section]["DefaultValue"], 0))

    c = ffi.new("hilp_config *")
    lib.hilp_config_default(c)
    gear = default("6091sub1") / default("6091sub2")
    for j in range(3):
        d = c.drive[j]
        assert d.gear_ratio == gear and d.rated_torque_mNm == default("6076")
        assert d.counts_per_rev == default("608Fsub1") / default("608Fsub2") * gear
        assert d.direction == (-1 if int(default("607E")) & 0xC0 else 1)
    assert c.torque_limit_Nm == pytest.approx(default("6072") * gear * default("6076") * 1e-6, rel=1e-12)
