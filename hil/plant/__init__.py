"""The C plant core (hil/plant/plant.h) from Python: config() from Disturbances, CPlant like physics.Plant."""

from __future__ import annotations

import math
from typing import Any

try:
    from host._shared import ffi, lib
except ImportError:  # extension not built
    ffi = lib = None


def available() -> bool:
    """Whether host._shared binds the plant core (host/_ffi_build.py lists hil/plant/plant.h)."""
    return lib is not None and hasattr(lib, "hilp_bus_pump")


def _field(obj: Any, name: str) -> Any:
    """obj.name, whatever its capitalisation (hil.disturb spells units _nm, the C header _Nm)."""
    for f in dir(obj):
        if f.lower() == name.lower():
            return getattr(obj, f)
    raise AttributeError(name)


def config(dist: Any = None) -> Any:
    """A hilp_config: the documented defaults, or the values of a hil.disturb.Disturbances.

    Disturbances switches an effect off with a zero value; the C core with a cleared bit.
    """
    if not available():
        raise RuntimeError("host._shared does not bind hil/plant/plant.h")
    c = ffi.new("hilp_config *")
    lib.hilp_config_default(c)
    if dist is None:
        return c
    effects = 0
    lag = float(_field(dist, "current_lag_s"))
    if lag > 0:
        effects |= lib.HILP_CURRENT_LAG
        c.current_lag_s = lag
    limit = float(_field(dist, "torque_limit_nm"))
    if limit < 1e8:
        effects |= lib.HILP_TORQUE_LIMIT
        c.torque_limit_Nm = limit
    coulomb, viscous = float(_field(dist, "coulomb_nm")), float(_field(dist, "viscous_nms"))
    if coulomb > 0 or viscous > 0:
        effects |= lib.HILP_FRICTION
        c.coulomb_Nm, c.viscous_Nm_s = coulomb, viscous
        c.friction_vel_rad_s = float(_field(dist, "friction_vel_rad_s"))
    step = int(_field(dist, "encoder_step_counts"))
    if step > 1:
        effects |= lib.HILP_ENCODER_STEP
        c.encoder_step_counts = step
    tilt = float(_field(dist, "tilt_force_n"))
    if tilt != 0:
        effects |= lib.HILP_TILT
        c.tilt_force_N = tilt
        c.tilt_direction_rad = math.radians(float(_field(dist, "tilt_direction_deg")))
    c.effects = effects
    return c


class CPlant:
    """hil.physics.Plant's interface on the C core: state advanced only by step(), in nominal time."""

    def __init__(self, q0: list[float], dist: Any = None, cfg: Any = None) -> None:
        self.cfg = cfg if cfg is not None else config(dist)
        self.s = ffi.new("hilp_state *")
        st = lib.hilp_init(self.s, self.cfg, list(q0))
        if st != lib.FFD_OK:
            raise ValueError(f"hilp_init failed with status {st}")
        self._tau = ffi.new("double[3]")
        self._pose = ffi.new("double[3]")

    @property
    def q(self) -> Any:
        return self.s.q

    @property
    def qd(self) -> Any:
        return self.s.qd

    @property
    def t(self) -> float:
        return float(self.s.t)

    def step(self, tau_cmd: list[float], h: float) -> None:
        """Advance by h seconds with the joint torque commands (N m, before the drive limit) held."""
        self._tau[0:3] = tau_cmd
        st = lib.hilp_step(self.s, self.cfg, self._tau, h)
        if st != lib.FFD_OK:
            raise FloatingPointError(f"plant: hilp_step failed with status {st} at t={self.t:.4f}")

    def theta(self, j: int) -> float:
        return float(self.s.q[3 + j])

    def dtheta(self, j: int) -> float:
        return float(self.s.qd[3 + j])

    def gripper_pose(self) -> tuple[float, float, float]:
        lib.ffd_gripper_pose(ffi.addressof(self.cfg.body), self.s.q, self._pose)
        return float(self._pose[0]), float(self._pose[1]), float(self._pose[2])

    def chaser_pose(self) -> tuple[float, float, float]:
        return float(self.s.q[0]), float(self.s.q[1]), float(self.s.q[2])

    def state(self) -> list[float]:
        return [float(self.s.q[i]) for i in range(6)] + [float(self.s.qd[i]) for i in range(6)]
