"""`host upload traj.csv`: check the CSV against the robot, send it, and verify what the firmware stored."""

from __future__ import annotations

import argparse
import hashlib
import sys
from pathlib import Path
from typing import Any

from host import fwconfig
from host._shared import ffi, lib
from host.link import ops, provenance, robotcheck, trajcsv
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
    p.add_argument(
        "--scenario",
        type=Path,
        default=None,
        help=(
            "scenario TOML the trajectory was planned from, whose robot model must be the firmware's "
            "(default: the scenario_file its provenance (CSV.meta) names, if it is still unchanged)"
        ),
    )
    p.add_argument("--quiet", action="store_true", help="no progress display")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    table = trajcsv.read_csv(args.csv)
    rate = trajcsv.sample_rate(table, args.csv)
    limits = trajcsv.load_limits(args.config)
    prov, prov_source = provenance.of_csv(args.csv)
    scenario_path, why = scenario_for(args.csv, prov, args.scenario)
    with ops.session_from(args) as c:
        info = c.info
        robot_note = check_robot_model(info, scenario_path, why)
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
        print(f"upload: {describe(prov, prov_source)}; {robot_note}", file=sys.stderr)
        prog = Progress("upload", quiet=args.quiet)
        res = ops.upload(c, image, prog, prov.upload_fields(), prog.working)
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


def describe(prov: provenance.Provenance, source: str) -> str:
    if not prov.known:
        return f"no provenance: {source}: stored with empty metadata"
    sha = prov.scenario_sha[:16]
    return f"scenario {prov.scenario} (sha256 {sha}...), planned by {prov.planner} (from {source})"


def scenario_for(csv: Path, prov: provenance.Provenance, given: Path | None) -> tuple[Path | None, str]:
    """The scenario file whose robot model is checked (None and why not): --scenario, which must be
    the file the CSV was planned from when its provenance names one, else that unchanged scenario_file."""
    if given is not None:
        try:
            sha = hashlib.sha256(given.read_bytes()).hexdigest()
        except OSError as exc:
            raise TrajectoryError(f"--scenario {given}: {exc.strerror or exc}") from None
        if prov.scenario_sha and sha != prov.scenario_sha:
            raise TrajectoryError(
                f"--scenario {given} (sha256 {sha[:16]}...) is not the file {csv} was planned from "
                f"({prov.scenario}, sha256 {prov.scenario_sha[:16]}...): give that file, or plan again"
            )
        return given, ""
    if not prov.scenario_file:
        return None, "robot model not checked: its provenance names no scenario file (give --scenario)"
    path = Path(prov.scenario_file)
    try:
        sha = hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError:
        return None, f"robot model not checked: {path} is not readable here (give --scenario)"
    if sha != prov.scenario_sha:
        return None, f"robot model not checked: {path} changed since planning (give --scenario)"
    return path, ""


def check_robot_model(info: dict[str, Any], scenario_path: Path | None, why: str) -> str:
    """Refuses (exit 2) a scenario whose robot differs from the firmware's, naming both values."""
    if scenario_path is None:
        return why
    from host.plan import scenario

    fw = robotcheck.firmware_params(info["robot"])
    if fw is None:
        return "robot model not checked: the firmware reports none configured"
    sc = scenario.load(scenario_path).params().c
    bad = robotcheck.mismatches(fw, sc)
    if bad:
        lines = ", ".join(f"{k}: firmware {a:.9g}, scenario {b:.9g}" for k, a, b in bad)
        raise TrajectoryError(
            f"{scenario_path}: its robot is not the firmware's ({lines}; tolerance {robotcheck.REL_TOL:g} "
            "relative): plan with the firmware's robot, or correct robot_* in the firmware's configuration"
        )
    return f"robot model of {scenario_path} matches the firmware's"
