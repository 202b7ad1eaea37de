"""Reads and writes the firmware's "key = value" configuration (firmware/ovf-fw.conf) for the HIL rig."""

from __future__ import annotations

from pathlib import Path

# The firmware's defaults (firmware/config.c fw_config_defaults) for the keys the rig itself needs.
# The rig always writes these keys into the configuration it hands to the firmware, so a changed
# default in the firmware cannot make the two sides disagree silently.
DEFAULTS: dict[str, str] = {
    "rate_hz": "500",
    "time_dilation": "1.0",
    "can_interface": "can0",
    "master_node_id": "127",
    "sync_cob_id": "0x080",
    "master_heartbeat_ms": "100",
    "heartbeat_timeout_ms": "300",
    "tpdo_max_missed_cycles": "3",
    "vision_udp_port": "5005",
    "vision_timeout_ms": "200",
    "vision_stale_ms": "50",
    "tracking_pos_max_m": "0.10",
    "feedforward": "1",
}
JOINT_DEFAULTS: dict[str, str] = {
    "node_id": "{n}",
    "rpdo_cob_id": "{rpdo}",
    "tpdo_cob_id": "{tpdo}",
    "encoder_counts_per_rev": "524288",
    "encoder_offset_counts": "0",
    "direction": "1",
    "gear_ratio": "100",
    "rated_torque_mNm": "100",
    "velocity_lsb_rpm": "1",
}


def parse(text: str) -> dict[str, str]:
    """key -> value (strings) of a config text; '#' starts a comment; later keys win."""
    out: dict[str, str] = {}
    for n, line in enumerate(text.splitlines(), 1):
        s = line.split("#", 1)[0].strip()
        if not s:
            continue
        key, eq, val = s.partition("=")
        if not eq:
            raise ValueError(f"line {n}: expected key = value")
        out[key.strip()] = val.strip()
    return out


def load(path: Path) -> dict[str, str]:
    return parse(path.read_text())


def render(values: dict[str, str], header: str) -> str:
    lines = [f"# {ln}" for ln in header.splitlines()]
    lines += [f"{k} = {v}" for k, v in values.items()]
    return "\n".join(lines) + "\n"


def get(cfg: dict[str, str], key: str) -> str:
    if key in cfg:
        return cfg[key]
    if key in DEFAULTS:
        return DEFAULTS[key]
    if key.startswith("joint") and key[5:6].isdigit() and key[6:7] == "_":
        n = int(key[5])
        node = int(cfg.get(f"joint{n}_node_id", str(n)), 0)
        tmpl = JOINT_DEFAULTS[key[7:]]
        return tmpl.format(n=n, rpdo=hex(0x200 + node), tpdo=hex(0x180 + node))
    raise KeyError(key)


def num(cfg: dict[str, str], key: str) -> float:
    v = get(cfg, key)
    return float(int(v, 0)) if v.lower().startswith("0x") else float(v)


def integer(cfg: dict[str, str], key: str) -> int:
    return int(get(cfg, key), 0)
