"""The C drives and plant (hil/plant/plant.h) from Python: configured from the rig's inputs; the drawn truth
(hil/plant/mismatch.h); state names."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from hil import fwconf
from hil.disturb import Disturbances
from host._shared import ffi, lib


def config(dist: Disturbances | None = None, fw: dict[str, str] | None = None) -> Any:
    """A hilp_config: the documented defaults, with the effects of dist and the drives' units of fw.

    Disturbances switches an effect off with a zero value; the C core with a cleared bit.
    fw is a firmware configuration (hil.fwconf.load): gear ratio, rated torque, direction, encoder.
    """
    c = ffi.new("hilp_config *")
    lib.hilp_config_default(c)
    for j in range(3):
        if fw is None:
            break
        k, dr = f"joint{j + 1}_", c.drive[j]
        dr.gear_ratio = fwconf.num(fw, k + "gear_ratio")
        dr.rated_torque_mNm = fwconf.num(fw, k + "rated_torque_mNm")
        dr.direction = fwconf.integer(fw, k + "direction")
        dr.counts_per_rev = fwconf.num(fw, k + "encoder_counts_per_rev")
        dr.offset_counts = fwconf.num(fw, k + "encoder_offset_counts")
        dr.velocity_lsb_rpm = fwconf.num(fw, k + "velocity_lsb_rpm")
    if dist is not None:
        effects = 0
        if dist.current_lag_s > 0:
            effects |= lib.HILP_CURRENT_LAG
            c.current_lag_s = dist.current_lag_s
        if dist.torque_limit_nm < 1e8:
            effects |= lib.HILP_TORQUE_LIMIT
            c.torque_limit_Nm = dist.torque_limit_nm
        if dist.coulomb_nm > 0 or dist.viscous_nms > 0:
            effects |= lib.HILP_FRICTION
            c.coulomb_Nm, c.viscous_Nm_s = dist.coulomb_nm, dist.viscous_nms
            c.friction_vel_rad_s = dist.friction_vel_rad_s
        if dist.encoder_step_counts > 1:
            effects |= lib.HILP_ENCODER_STEP
            c.encoder_step_counts = dist.encoder_step_counts
        if dist.tilt_force_n != 0:
            effects |= lib.HILP_TILT
            c.tilt_force_N = dist.tilt_force_n
            c.tilt_direction_rad = math.radians(dist.tilt_direction_deg)
        c.effects = effects
    if lib.hilp_config_check(c) != lib.FFD_OK:
        raise ValueError("hil/plant rejected the plant configuration (hilp_config_check)")
    return c


def truth(seed: int, nominal: Any) -> Any:
    """The truth hilp_truth_draw draws from seed around the nominal body (an ffd_params), every effect
    at its documented bound (hilp_uncertainty_default, docs/campaign.md): the campaign's draw of seed."""
    u = ffi.new("hilp_uncertainty *")
    lib.hilp_uncertainty_default(u)
    t = ffi.new("hilp_truth *")
    if lib.hilp_truth_draw(u, nominal, seed, t) != lib.FFD_OK:
        raise ValueError(f"hil/plant: no truth can be drawn around this nominal body (seed {seed})")
    return t


def apply_truth(t: Any, c: Any) -> None:
    """The plant config c integrates truth t: true body, drag, encoder zero errors (hilp_truth_apply)."""
    lib.hilp_truth_apply(t, c)


def drawn(t: Any) -> dict[str, float]:
    """Every drawn value minus its nominal (SI) by its name (hilp_truth_name)."""
    return {ffi.string(lib.hilp_truth_name(i)).decode(): float(t.drawn[i]) for i in range(lib.HILP_MM_NDRAWN)}


def true_params(t: Any) -> dict[str, Any]:
    """The true body of truth t as host.dynamics.Params keyword values (sim.json; Params(**v))."""
    b = t.body
    return {
        "mass": float(b.mass),
        "inertia": float(b.inertia),
        "mount": [float(b.mount[0]), float(b.mount[1])],
        "links": [
            {"length": float(k.length), "mass": float(k.mass), "com": [float(k.com[0]), float(k.com[1])],
             "inertia": float(k.inertia)}
            for k in b.link
        ],
    }  # fmt: skip


def true_body(values: dict[str, Any]) -> Any:
    """host.dynamics.Params of true_params' values."""
    from host import dynamics

    links = tuple(
        dynamics.Link(float(k["length"]), float(k["mass"]), (float(k["com"][0]), float(k["com"][1])),
                      float(k["inertia"]))
        for k in values["links"]
    )  # fmt: skip
    mount = (float(values["mount"][0]), float(values["mount"][1]))
    return dynamics.Params(float(values["mass"]), float(values["inertia"]), mount, links)  # type: ignore[arg-type]


class Camera:
    """The camera's view of the truth t: every pose through its bias, centred on centre (hilp_camera_bias)."""

    def __init__(self, t: Any, centre: tuple[float, float]) -> None:
        self.t, self.centre = t, ffi.new("double[2]", list(centre))
        self.pose, self.seen = ffi.new("double[3]"), ffi.new("double[3]")

    def __call__(self, pose: tuple[float, float, float]) -> tuple[float, float, float]:
        self.pose[0:3] = pose
        lib.hilp_camera_bias(self.t, self.centre, self.pose, self.seen)
        return self.seen[0], self.seen[1], self.seen[2]


EDS = Path(__file__).resolve().parents[2] / "drives" / "ovf-drive.eds"


def _configure(d: Any, index: int, sub: int, value: int) -> None:
    abort = lib.hilp_drive_configure(d, index, sub, value)
    if abort:
        raise ValueError(
            f"drive {d.node_id}: 0x{index:04X} sub {sub} = {value:#x} refused (SDO abort 0x{abort:08X})"
        )


def bus(fw: dict[str, str], eds: Path = EDS) -> Any:
    """A hilp_bus: three powered-off drives with the object dictionary of the EDS (or DCF) file eds,
    commissioned with the node and COB-ids of the firmware configuration fw."""
    b = ffi.new("hilp_bus *")
    lib.hilp_bus_default(b)
    text = eds.read_bytes()
    err = ffi.new("char[200]")
    for j in range(3):
        k, d = f"joint{j + 1}_", ffi.addressof(b.drive[j])
        lib.hilp_drive_init(d, fwconf.integer(fw, k + "node_id"))
        if lib.hilp_drive_load_dcf(d, text, 1, err, 200) < 0:
            raise ValueError(f"{eds}: {ffi.string(err).decode()}")
        _configure(d, 0x1005, 0, fwconf.integer(fw, "sync_cob_id"))
        _configure(d, 0x1019, 0, fwconf.integer(fw, "sync_counter_overflow"))  # reads the counter
        _configure(d, 0x1400, 1, fwconf.integer(fw, k + "rpdo_cob_id"))
        _configure(d, 0x1800, 1, fwconf.integer(fw, k + "tpdo_cob_id"))
        _configure(d, 0x1801, 1, fwconf.integer(fw, k + "tpdo2_cob_id"))
        consumer = int(d.od[lib.hilp_od_slot(0x1016, 1)]) & 0xFFFF  # the drive's own time, 300 ms
        _configure(d, 0x1016, 1, fwconf.integer(fw, "master_node_id") << 16 | consumer)
    return b


def state_name(code: int) -> str:
    """The CiA 402 name of a hilp_cia402 state code ("operation enabled"), from the C model."""
    return str(ffi.string(lib.hilp_state_name(code)).decode())
