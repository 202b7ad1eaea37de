"""The firmware configuration of one HIL run and where a run's files go."""

from __future__ import annotations

import configparser
import os
from pathlib import Path

from hil import fwconf
from hil.paths import REPO
from hil.rig.runs import HIL_RATE_HZ, RunDef

# Joint PID gains for the HIL rate (the firmware's defaults are starting values for 500 Hz; at 100 Hz,
# with one period of measurement and one of command delay, joints 1-2 oscillate at ~8 rad/s and the
# gripper ends 10-25 mm off). Per joint kp = I w^2, kd = 2 zeta I w, ki = 0.3 kp with the effective
# joint inertias I ~ (0.6, 0.3, 0.06) kg m^2 of the paper's arm, w = 10 rad/s, zeta ~ 1.4 (docs/hil.md).
HIL_GAINS = {
    "joint1_kp_Nm_per_rad": "60", "joint1_kd_Nm_s_per_rad": "16", "joint1_ki_Nm_per_rad_s": "18",
    "joint2_kp_Nm_per_rad": "30", "joint2_kd_Nm_s_per_rad": "8", "joint2_ki_Nm_per_rad_s": "9",
    "joint3_kp_Nm_per_rad": "6", "joint3_kd_Nm_s_per_rad": "1.6", "joint3_ki_Nm_per_rad_s": "1.8",
}  # fmt: skip
# The CiA 301 SYNC counter (0x1019) in every run: the firmware's SYNC carries it, the plant's drives
# check it and the plant advances by the periods it counts (CiA 301 allows 2..240; 240 wraps every
# 2.4 s at 100 Hz, several times per flight, and a stall would have to last 240 periods to alias).
SYNC_COUNTER_OVERFLOW = 240
VISION_PORT0 = 5005  # slot s of the parallel flights uses VISION_PORT0 + s
DRIVE_EDS = REPO / "drives" / "ovf-drive.eds"  # the plant's drives (hil/plant), the boot-up's DCF


def drive_identity(eds: Path = DRIVE_EDS) -> dict[str, int]:
    """The identity the EDS's drive reports (DefaultValue of 0x1000, 0x1018 sub 1 / 2), under the
    firmware's configuration key suffixes (jointN_device_type, _vendor_id, _product_code)."""
    ini = configparser.ConfigParser(interpolation=None)
    ini.read(eds)
    sections = {"device_type": "1000", "vendor_id": "1018sub1", "product_code": "1018sub2"}
    return {k: int(ini[s]["DefaultValue"], 0) for k, s in sections.items()}


FW_RUNS = "fw-runs"  # in a run's directory: the firmware's run logs (its log_dir)


def run_dir(out: Path, name: str) -> Path:
    """A run's directory: its config, the plant's truth, the firmware's log, result.json."""
    return out / "runs" / name


def base_config() -> dict[str, str]:
    """The repository's firmware configuration (firmware/ovf-fw.conf), the start of every run's."""
    path = REPO / "firmware" / "ovf-fw.conf"
    return fwconf.load(path) if path.is_file() else {}


def run_config(
    rd: RunDef,
    rdir: Path,
    iface: str,
    slot: int,
    dilation: float,
    lockstep: bool,
    log_dir: Path | None = None,
) -> dict[str, str]:
    """The keys of one run: the rig's rate, bus, port and storage, the HIL gains, and every key the
    plant reads (fwconf.RIG_KEYS) written out, so that the plant and the firmware read the same numbers.
    log_dir: where the firmware writes its run logs (default rdir/fw-runs, where the rig keeps them)."""
    cfg = base_config()
    cfg.update(
        {
            "rate_hz": str(HIL_RATE_HZ),
            "time_dilation": str(dilation),
            "can_interface": iface,
            "vision_bind_address": "127.0.0.1",
            "feedforward": str(rd.feedforward),
            "traj_path": str(rdir / "fw-store" / "trajectory.bin"),
            "vision_udp_port": str(VISION_PORT0 + slot),
            "log_dir": str(rdir / FW_RUNS if log_dir is None else log_dir),
            "serial_device": "",
            "lockstep": "1" if lockstep else "0",
            "sync_counter_overflow": str(SYNC_COUNTER_OVERFLOW),
        }
    )
    if os.environ.get("HIL_FW_GAINS", "hil") == "hil":  # HIL_FW_GAINS=firmware: keep ovf-fw.conf's
        cfg.update(HIL_GAINS)
    ident = drive_identity()  # the boot-up configures the plant's drives from the shipped EDS
    for j in (1, 2, 3):
        if not cfg.get(f"joint{j}_dcf"):
            cfg[f"joint{j}_dcf"] = str(DRIVE_EDS)
        for k, v in ident.items():
            if cfg.get(f"joint{j}_{k}", "0") == "0":
                cfg[f"joint{j}_{k}"] = f"0x{v:08X}"
    for k in list(fwconf.RIG_KEYS) + [f"joint{j}_{k}" for j in (1, 2, 3) for k in fwconf.RIG_JOINT_KEYS]:
        cfg.setdefault(k, fwconf.get(cfg, k))
    return cfg


def write_config(rdir: Path, name: str, cfg: dict[str, str]) -> Path:
    """rdir/ovf-fw.conf holding cfg (run_config) for the run called name, and its empty trajectory store."""
    (rdir / "fw-store").mkdir(parents=True, exist_ok=True)
    path = rdir / "ovf-fw.conf"
    path.write_text(fwconf.render(cfg, f"HIL run {name} (written by hil/rig)"))
    return path
