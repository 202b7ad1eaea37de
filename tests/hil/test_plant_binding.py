"""The C plant core through cffi agrees with the rig's Python plant and drives (skipped until bound)."""

from __future__ import annotations

import math
from typing import Any

import pytest

try:
    from host._shared import ffi, lib
except ImportError:  # the extension is not built
    ffi = lib = None

pytestmark = pytest.mark.skipif(
    lib is None or not hasattr(lib, "hilp_bus_rx"),
    reason="host._shared does not bind hil/plant/plant.h (add it to host/_ffi_build.py)",
)

D2R = math.pi / 180.0
Q0 = [0.2, 0.7, 0.0, 80.50 * D2R, -119.51 * D2R, -51.00 * D2R]


def _dist(d: Any, name: str) -> Any:
    """A field of hil.disturb.Disturbances, whatever its capitalisation (torque_limit_Nm / _nm)."""
    for f in dir(d):
        if f.lower() == name.lower():
            return getattr(d, f)
    raise AttributeError(name)


def _plant(effects: int | None = None) -> tuple[Any, Any]:
    cfg = ffi.new("hilp_config *")
    lib.hilp_config_default(cfg)
    if effects is not None:
        cfg.effects = effects
    st = ffi.new("hilp_state *")
    assert lib.hilp_init(st, cfg, Q0) == lib.FFD_OK
    return cfg, st


def test_defaults_agree_with_hil_disturb() -> None:
    disturb = pytest.importorskip("hil.disturb")
    d = disturb.Disturbances()
    cfg, _ = _plant()
    assert cfg.effects == lib.HILP_ALL_EFFECTS
    assert cfg.current_lag_s == _dist(d, "current_lag_s")
    assert cfg.torque_limit_Nm == _dist(d, "torque_limit_nm")
    assert cfg.coulomb_Nm == _dist(d, "coulomb_nm")
    assert cfg.viscous_Nm_s == (
        _dist(d, "viscous_nms") if hasattr(d, "viscous_nms") else _dist(d, "viscous_nm_s")
    )
    assert cfg.friction_vel_rad_s == _dist(d, "friction_vel_rad_s")
    assert cfg.encoder_step_counts == _dist(d, "encoder_step_counts")
    assert cfg.tilt_force_N == _dist(d, "tilt_force_n")
    assert cfg.tilt_direction_rad == pytest.approx(math.radians(_dist(d, "tilt_direction_deg")))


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


def test_c_plant_converges_and_matches_the_python_plant() -> None:
    """4 s of a manoeuvre-like torque profile with every effect on.

    The C core evaluates friction and the lagged torque at every RK4 stage: at 2 ms sub-steps it is
    within 2.2e-7 rad of a 62.5 us reference. hil.physics.Plant holds them constant over each
    2 ms sub-step (first order): 3.1e-4 rad off the same reference (7.8e-5 at 0.5 ms, 2e-5 at
    0.125 ms). They must agree to that first-order error.
    """
    ref = _run_c(0.0000625)
    c = _run_c(0.002)
    assert max(abs(a - b) for a, b in zip(c, ref, strict=True)) < 1e-6
    physics = pytest.importorskip("hil.physics")
    disturb = pytest.importorskip("hil.disturb")
    py = physics.Plant(list(Q0), disturb.Disturbances())
    for k in range(2000):
        py.step(_torques(0.002 * k), 0.002)
    worst = max(abs(float(py.q[i]) - ref[i]) for i in range(6))
    assert worst < 1e-3, worst


def test_drive_sequence_through_cffi() -> None:
    cfg, st = _plant()
    bus = ffi.new("hilp_bus *")
    lib.hilp_bus_default(bus)
    out = ffi.new("hilp_frame[32]")
    status = ffi.new("ffd_status *")
    assert lib.hilp_bus_power_on(bus, 0.0, out, 32) == 3
    inp = ffi.new("hilp_frame[4]")
    inp[0].id, inp[0].dlc, inp[0].data[0], inp[0].data[1] = 0x000, 2, 0x01, 0
    lib.hilp_bus_rx(bus, st, cfg, inp, 1, 0.0, 0.002, out, 32, status)
    seen = []
    for k, cw in enumerate([0x06, 0x07, 0x0F, 0x0F]):
        for j in range(3):
            f = inp[j]
            f.id, f.dlc = 0x201 + j, 5
            f.data[0:5] = [cw, 0, 100, 0, 10]  # 100 per mille = 1 N m
        inp[3].id, inp[3].dlc = 0x080, 0
        n = lib.hilp_bus_rx(bus, st, cfg, inp, 4, 0.002 * (k + 1), 0.002, out, 32, status)
        assert status[0] == lib.FFD_OK
        tpdo = [out[i] for i in range(n) if out[i].id == 0x181]
        assert len(tpdo) == 1 and tpdo[0].dlc == 8
        seen.append(tpdo[0].data[0] | tpdo[0].data[1] << 8)
    assert seen == [0x0221, 0x0223, 0x0227, 0x0227]
    assert list(st.tau_cmd) == [1.0, 1.0, 1.0]


def test_frame_is_a_struct_can_frame_and_pump_over_socketpair() -> None:
    """hilp_frame has struct can_frame's layout; hilp_bus_pump runs a cycle on a datagram socket."""
    import socket
    import struct

    assert ffi.sizeof("hilp_frame") == 16
    assert ffi.offsetof("hilp_frame", "data") == 8
    cfg, st = _plant()
    bus = ffi.new("hilp_bus *")
    lib.hilp_bus_default(bus)
    out = ffi.new("hilp_frame[8]")
    status = ffi.new("ffd_status *")
    rng = ffi.new("uint64_t *", 1)
    lib.hilp_bus_power_on(bus, 0.0, out, 8)
    fw, pl = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    with fw, pl:

        def frame(cob: int, data: bytes) -> bytes:
            return struct.pack("=IB3x8s", cob, len(data), data)

        fw.send(frame(0x000, bytes([0x01, 0])))
        assert lib.hilp_bus_pump(pl.fileno(), bus, st, cfg, 0.0, 0.002, 20, 0.0, rng, status) == 0
        for k, cw in enumerate([0x06, 0x07, 0x0F]):
            for j in range(3):
                fw.send(frame(0x201 + j, bytes([cw, 0, 100, 0, 10])))
            fw.send(frame(0x080, b""))
            t = 0.002 * (k + 1)
            assert lib.hilp_bus_pump(pl.fileno(), bus, st, cfg, t, 0.002, 1000, 0.0, rng, status) == 1
        got = []
        fw.setblocking(False)
        try:
            while True:
                got.append(fw.recv(16))
        except BlockingIOError:
            pass
    last = [g for g in got if struct.unpack_from("=I", g)[0] == 0x181][-1]
    assert struct.unpack_from("<H", last, 8)[0] == 0x0227
    assert list(st.tau_cmd) == [1.0, 1.0, 1.0]


def test_cplant_is_a_drop_in_for_hil_physics_plant() -> None:
    from hil import plant as cplant

    disturb = pytest.importorskip("hil.disturb")
    physics = pytest.importorskip("hil.physics")
    d = disturb.Disturbances()
    assert cplant.config(d).effects == lib.HILP_ALL_EFFECTS
    off = cplant.config(d.without(*disturb.SWITCHES))
    assert off.effects == 0
    a, b = cplant.CPlant(list(Q0), d), physics.Plant(list(Q0), d)
    for k in range(500):
        a.step(_torques(0.002 * k), 0.002)
        b.step(_torques(0.002 * k), 0.002)
    assert a.t == pytest.approx(b.t)
    assert all(abs(x - y) < 1e-3 for x, y in zip(a.gripper_pose(), b.gripper_pose(), strict=True))
    assert len(a.state()) == 12 and a.theta(0) == a.state()[3]
