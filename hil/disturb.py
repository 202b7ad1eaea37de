"""The HIL rig's disturbance models: documented defaults, one switch each (docs/hil.md, "Disturbances")."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Disturbances:
    """Every effect that made the paper's experiments differ from its simulation; 0 switches one off.

    Defaults are deliberately of the size of a well-kept lab set-up, not worst cases.
    """

    # Drives: first-order lag of the current (torque) loop and the drive's own torque limit, joint side.
    current_lag_s: float = 0.002
    torque_limit_nm: float = 4.0
    # Harmonic-drive friction at the joint: Coulomb (smoothed over friction_vel_rad_s) plus viscous.
    coulomb_nm: float = 0.08
    viscous_nms: float = 0.05
    friction_vel_rad_s: float = 0.01
    # Encoder: effective resolution in increments of the position object (1 = the 19-bit format only).
    encoder_step_counts: int = 4
    # Vision: Gaussian noise (1 sigma), latency exposure -> datagram, frame rate.
    vision_noise_m: float = 0.0003
    vision_noise_rad: float = 0.0005
    vision_latency_s: float = 0.015
    vision_rate_hz: float = 50.0
    # Imperfectly levelled table: constant force on the chaser CoM, direction in the inertial frame.
    tilt_force_n: float = 0.003
    tilt_direction_deg: float = 30.0
    # CAN: probability that a frame (either direction, drive side) is lost.
    frame_loss: float = 0.0005

    def replace(self, **kw: Any) -> Disturbances:
        return dataclasses.replace(self, **kw)

    def without(self, *names: str) -> Disturbances:
        """Switch the named groups off (see SWITCHES)."""
        kw: dict[str, Any] = {}
        for n in names:
            if n not in SWITCHES:
                raise ValueError(f"unknown disturbance {n!r}; known: {', '.join(SWITCHES)}")
            kw.update(SWITCHES[n])
        return self.replace(**kw)

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


# Switch name -> the field values that turn that disturbance off.
SWITCHES: dict[str, dict[str, Any]] = {
    "lag": {"current_lag_s": 0.0},
    "torque-limit": {"torque_limit_nm": 1e9},
    "friction": {"coulomb_nm": 0.0, "viscous_nms": 0.0},
    "encoder": {"encoder_step_counts": 1},
    "vision-noise": {"vision_noise_m": 0.0, "vision_noise_rad": 0.0},
    "vision-latency": {"vision_latency_s": 0.0},
    "tilt": {"tilt_force_n": 0.0},
    "frame-loss": {"frame_loss": 0.0},
}

NONE = Disturbances().without(*SWITCHES)
