"""`host upload traj.csv`: check the CSV against the robot, send it, and verify what the firmware stored."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from host import fwconfig
from host._shared import ffi, lib
from host.link import ops, trajcsv
from host.link.errors import RejectedError, TrajectoryError
from host.link.progress import Progress


def register(sub: Any) -> None:
    p = sub.add_parser("upload", help="validate a trajectory CSV and store it on the firmware")
    p.add_argument(
        "csv", type=Path, help="trajectory CSV of `host plan` (t,x,y,psi,theta1..3,x_ch,y_ch,psi_ch)"
    )
    ops.add_link_args(p)
    p.add_argument(
        "--config",
        type=Path,
        default=None,
        help="firmware configuration with the joint limits (default firmware/ovf-fw.conf if present)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress display")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    table = trajcsv.read_csv(args.csv)
    rate = trajcsv.sample_rate(table, args.csv)
    limits = trajcsv.load_limits(args.config)
    with ops.session_from(args) as c:
        info = c.info
        if info["limits_known"]:
            limits = trajcsv.Limits(
                rate_hz=info["rate_hz"],
                joint_min=tuple(info["joint_min"]),
                joint_max=tuple(info["joint_max"]),
                joint_vmax=tuple(info["joint_vmax"]),
                start_pos_max_m=limits.start_pos_max_m,
                start_psi_max_rad=limits.start_psi_max_rad,
                source=f"firmware {info['fw_version']}",
            )
        trajcsv.check_robot(table, rate, int(info["rate_hz"]), limits, args.csv)
        check_meaning(table, rate, args.config, args.csv)
        image = trajcsv.encode_image(table, rate)
        st = ops.status(c)
        if st["state"] in (lib.FW_STATE_RUNNING, lib.FW_STATE_ENABLING, lib.FW_STATE_HOLDING):
            raise RejectedError(
                "a trajectory is executing: it cannot be replaced; abort it with `host stop` first",
                lib.LINK_E_BUSY,
                "executing",
            )
        print(
            f"upload: {args.csv}: {table.shape[0]} samples at {rate} Hz, {len(image)} bytes, "
            f"limits from {limits.source}; firmware {info['fw_version']} on {args.port}",
            file=sys.stderr,
        )
        prog = Progress("upload", quiet=args.quiet)
        res = ops.upload(c, image, prog)
        prog.finish()
    if res.pending:
        print(
            f"stored trajectory {res.id:016x} ({res.bytes} bytes, hash {res.image_hash.hex()}), confirmed by "
            "the firmware; its control loop is still booting and takes it over once the drives are up "
            "(check with `host status`)"
        )
        return 0
    print(
        f"stored trajectory {res.id:016x} ({res.bytes} bytes, hash {res.image_hash.hex()}) "
        f"verified by read-back; {res.retransmissions} retransmissions"
    )
    return 0


def check_meaning(table: Any, rate: int, config: Path | None, csv: Path) -> None:
    """The firmware's own COMMIT check (traj_check_meaning) offline, against the configuration's limits."""
    if config is None and trajcsv.DEFAULT_CONFIG.exists():
        config = trajcsv.DEFAULT_CONFIG
    try:
        cfg = fwconfig.defaults() if config is None else fwconfig.load(config)
    except fwconfig.ConfigError as exc:
        raise TrajectoryError(f"robot configuration: {exc}") from None
    lim = ffi.new("traj_limits *")
    lib.fw_config_traj_limits(cfg, lim)
    image = trajcsv.encode_image(table, rate)
    why = ffi.new("traj_refusal *")
    if lib.traj_check_meaning(image, lim, why) != lib.TRAJ_OK:
        msg = ffi.new("char[]", 200)
        lib.traj_refusal_str(why, msg, 200)
        raise TrajectoryError(
            f"{csv}:{why.sample + 2}: {ffi.string(msg).decode()}: the firmware would refuse it at COMMIT"
        )
