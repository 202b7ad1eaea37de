"""The C drives and plant (hil/plant/plant.h) from Python: configured from the rig's inputs; the drawn truth
(hil/plant/mismatch.h); state names."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from hil import fwconf
from hil.disturb import Disturbances
from host import fwconfig
from host._shared import ffi, lib


def config(dist: Disturbances | None = None, fw: dict[str, str] | None = None) -> Any:
    """A hilp_config: the documented defaults, with the effects of dist and the drives' units of fw.

    Disturbances switches an effect off with a zero value; the C core with a cleared bit.
    fw is a firmware configuration (hil.fwconf.load): gear ratio, rated torque, direction, encoder.
    """
    c = ffi.new("hilp_config *")
    lib.hilp_config_default(c)
    if fw is not None:
        lib.hilp_scale_from_fw(c, _fw_config(fw))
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


def _fw_config(fw: dict[str, str]) -> Any:
    """The struct fw_config of fw (text values, as hil.fwconf reads them) by the firmware's parser."""
    return fwconfig.parse(fwconf.render(fw, "rig"), "firmware configuration")


def bus(fw: dict[str, str], eds: Path = EDS) -> Any:
    """A hilp_bus: three powered-off drives with the object dictionary of the EDS (or DCF) file eds,
    commissioned as the firmware configuration fw describes the bus (hil/plant/commission.h)."""
    b = ffi.new("hilp_bus *")
    err = ffi.new("char[300]")
    if lib.hilp_commission_from_fw(b, _fw_config(fw), ffi.new("char[]", eds.read_bytes()), err, 300) != 0:
        raise ValueError(f"{eds}: {ffi.string(err).decode()}")
    return b


def state_name(code: int) -> str:
    """The CiA 402 name of a hilp_cia402 state code ("operation enabled"), from the C model."""
    return str(ffi.string(lib.hilp_state_name(code)).decode())
