"""Reads and writes the firmware's "key = value" configuration for the HIL rig, by the firmware's parser."""

from __future__ import annotations

from functools import cache
from pathlib import Path

from host import fwconfig

# Keys the rig always writes into the configuration it hands to the firmware
# (values from the firmware's defaults unless the user's file sets them), so
# that the rig's plant and the firmware read the same numbers.
RIG_KEYS: tuple[str, ...] = (
    "rate_hz",
    "time_dilation",
    "can_interface",
    "master_node_id",
    "sync_cob_id",
    "master_heartbeat_ms",
    "heartbeat_timeout_ms",
    "tpdo_max_missed_cycles",
    "vision_udp_port",
    "vision_timeout_ms",
    "vision_stale_ms",
    "tracking_pos_max_m",
    "feedforward",
)
RIG_JOINT_KEYS: tuple[str, ...] = (
    "node_id",
    "rpdo_cob_id",
    "tpdo_cob_id",
    "tpdo2_cob_id",
    "encoder_counts_per_rev",
    "encoder_offset_counts",
    "direction",
    "gear_ratio",
    "rated_torque_mNm",
    "velocity_lsb_rpm",
)


@cache
def defaults() -> dict[str, str]:
    """Every key with the firmware's default (firmware/config.c fw_config_defaults)."""
    return fwconfig.values(fwconfig.defaults())


def parse(text: str) -> dict[str, str]:
    """Every key -> its value (text) as the firmware reads the text; ValueError where the firmware refuses."""
    return fwconfig.values(fwconfig.parse(text))


def load(path: Path) -> dict[str, str]:
    return fwconfig.values(fwconfig.load(path))


def render(values: dict[str, str], header: str) -> str:
    lines = [f"# {ln}" for ln in header.splitlines()]
    lines += [f"{k} = {v}" for k, v in values.items()]
    return "\n".join(lines) + "\n"


def get(cfg: dict[str, str], key: str) -> str:
    if key in cfg:
        return cfg[key]
    return defaults()[key]


def integer(cfg: dict[str, str], key: str) -> int:
    v = get(cfg, key).strip()
    return int(v, 16) if v.lower().startswith("0x") else int(v, 10)


def num(cfg: dict[str, str], key: str) -> float:
    v = get(cfg, key).strip()
    return float(int(v, 16)) if v.lower().startswith("0x") else float(v)
