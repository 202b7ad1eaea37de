"""What the runs share: the planned trajectory image, the firmware config of the robot, target, obstacles."""

from __future__ import annotations

import contextlib
import io
import math
from dataclasses import dataclass
from pathlib import Path

from hil import disturb, fwconf
from host.errors import UsageError
from host.link import trajcsv
from host.plan import scenario as scenario_mod

REPO = Path(__file__).resolve().parent.parent
DRIVER = REPO / "build" / "native" / "campaign" / "campaign-run"
BASE_CONFIG = REPO / "firmware" / "ovf-fw.conf"


@dataclass(frozen=True)
class Prepared:
    """The inputs of campaign-run shared by every seed."""

    scenario: Path
    traj: Path  # trajectory image (firmware/traj.h)
    config: Path  # firmware configuration with the scenario's robot as its nominal model
    target: tuple[float, float, float]
    obstacles: tuple[tuple[float, float, float, float, float], ...]

    def driver_args(self) -> list[str]:
        """campaign-run's options for these inputs and today's disturbances (hil/disturb.py's defaults)."""
        args = ["--traj", str(self.traj), "--config", str(self.config)]
        args += ["--target", ",".join(f"{v:.12g}" for v in self.target)]
        for o in self.obstacles:
            args += ["--obstacle", ",".join(f"{v:.12g}" for v in o)]
        for key, value in disturbance_keys(disturb.Disturbances()).items():
            args += ["--set", f"{key}={value:.12g}"]
        return args


def disturbance_keys(d: disturb.Disturbances) -> dict[str, float]:
    """The driver's keys for the rig's disturbance set (one set of defaults for the rig and the campaign)."""
    return {
        "current_lag_s": d.current_lag_s,
        "torque_limit_Nm": d.torque_limit_nm,
        "coulomb_Nm": d.coulomb_nm,
        "viscous_Nm_s": d.viscous_nms,
        "friction_vel_rad_s": d.friction_vel_rad_s,
        "encoder_step_counts": d.encoder_step_counts,
        "tilt_force_N": d.tilt_force_n,
        "tilt_direction_rad": math.radians(d.tilt_direction_deg),
        "vision_rate_hz": d.vision_rate_hz,
        "vision_latency_s": d.vision_latency_s,
        "vision_noise_m": d.vision_noise_m,
        "vision_noise_rad": d.vision_noise_rad,
        "frame_loss": d.frame_loss,
    }


def robot_config(sc: scenario_mod.Scenario, base: str) -> str:
    """The board's firmware configuration (firmware/ovf-fw.conf) with the scenario's robot as its model."""
    # The board's own robot_* keys give way to the scenario's (a key may be set only once).
    kept = [ln for ln in base.splitlines() if not ln.split("#", 1)[0].strip().startswith("robot_")]
    lines = [
        "\n".join(kept).rstrip(),
        "# nominal model of the scenario (the campaign's plant draws its truth around it)",
    ]
    lines += [
        f"robot_chaser_mass_kg = {sc.chaser_mass!r}",
        f"robot_chaser_inertia_kgm2 = {sc.chaser_inertia!r}",
        f"robot_mount_x_m = {sc.mount[0]!r}",
        f"robot_mount_y_m = {sc.mount[1]!r}",
    ]
    for n, link in enumerate(sc.links, 1):
        lines += [
            f"robot_link{n}_length_m = {link.length!r}",
            f"robot_link{n}_mass_kg = {link.mass!r}",
            f"robot_link{n}_com_x_m = {link.com[0]!r}",
            f"robot_link{n}_com_y_m = {link.com[1]!r}",
            f"robot_link{n}_inertia_kgm2 = {link.inertia!r}",
        ]
    return "\n".join(lines) + "\n"


def firmware_config(overrides: dict[str, str] | None = None) -> str:
    """The board's configuration text (firmware/ovf-fw.conf) with the keys of overrides set instead.

    A key may be set only once: the board's line of an overridden key gives way. The firmware's
    parser checks the result (a bad key or value is a UsageError naming it).
    """
    base = BASE_CONFIG.read_text() if BASE_CONFIG.is_file() else ""
    over = dict(overrides or {})
    kept = [ln for ln in base.splitlines() if ln.split("#", 1)[0].split("=", 1)[0].strip() not in over]
    text = "\n".join(kept).rstrip() + "\n"
    if over:
        text += "# set by the campaign (--fw)\n" + "".join(f"{k} = {v}\n" for k, v in over.items())
    try:
        fwconf.parse(text)
    except ValueError as e:
        raise UsageError(f"campaign: firmware configuration refused: {e}") from None
    return text


def control_rate(config_text: str) -> int:
    """The firmware's control rate in that configuration (its default if unset): the trajectory's rate."""
    return int(fwconf.num(fwconf.parse(config_text), "rate_hz"))


def prepare(scenario: Path, out: Path, fw: dict[str, str] | None = None) -> Prepared:
    """Plans the scenario once (host plan) at the firmware's rate; writes the image and the config into out.

    fw: firmware configuration keys set over the board's (e.g. the HIL rig's rate and gains).
    """
    from host import cli

    base = firmware_config(fw)
    rate_hz = control_rate(base)

    sc = scenario_mod.load(scenario)
    out.mkdir(parents=True, exist_ok=True)
    csv = out / "traj.csv"
    log = io.StringIO()
    with contextlib.redirect_stderr(log), contextlib.redirect_stdout(log):
        rc = cli.main(["plan", str(scenario), "-o", str(csv), "--rate", str(rate_hz)])
    if rc != 0:
        raise UsageError(f"campaign: host plan {scenario} failed ({rc}): {log.getvalue().strip()[-300:]}")
    table = trajcsv.read_csv(csv)
    image = out / "traj.ovft"
    image.write_bytes(trajcsv.encode_image(table, trajcsv.sample_rate(table, csv)))
    config = out / "fw.conf"
    config.write_text(robot_config(sc, base))
    obstacles = tuple((o.center[0], o.center[1], o.width, o.height, o.angle) for o in sc.obstacles)
    target = (sc.target_position[0], sc.target_position[1], sc.target_orientation)
    return Prepared(scenario, image, config, target, obstacles)
