"""`host status`: firmware version, state, stored trajectory and latched faults."""

from __future__ import annotations

import argparse
import json
import math
from typing import Any

from host.link import framing, ops, provenance


def register(sub: Any) -> None:
    p = sub.add_parser("status", help="show the firmware's state, stored trajectory and faults")
    ops.add_link_args(p)
    p.add_argument("--json", action="store_true", help="print the status as one JSON object (for scripts)")
    p.set_defaults(func=run)


def as_json(port: str, info: dict[str, Any], st: dict[str, Any]) -> str:
    """The status snapshot and the firmware's HELLO answer, names resolved, bytes as hex."""

    def plain(v: Any) -> Any:
        if isinstance(v, bytes):
            return v.hex()
        if isinstance(v, float) and not math.isfinite(v):
            return None  # not configured (NaN): JSON has no NaN
        if isinstance(v, list):
            return [plain(x) for x in v]
        return v

    out = {"port": port, "firmware": {k: plain(v) for k, v in info.items()}}
    out.update({k: plain(v) for k, v in st.items()})
    out["state_name"] = framing.state_name(st["state"])
    out["fault_names"] = framing.fault_names(st["faults"])
    out["first_fault_names"] = framing.fault_names(st["first_fault"])
    return json.dumps(out, sort_keys=True)


def run(args: argparse.Namespace) -> int:
    with ops.session_from(args) as c:
        st = ops.status(c)
        info = c.info
    # Latched faults are a failure for a script checking the robot before a run: exit status 1.
    code = 1 if st["faults"] else 0
    if args.json:
        print(as_json(args.port, info, st))
        return code
    print(f"firmware:    {info['fw_version']} (link protocol {info['version']}) on {args.port}")
    print(
        f"state:       {framing.state_name(st['state'])}, "
        f"control rate {st['rate_hz']} Hz, "
        f"{st['overruns']} overruns (worst {st['max_late_us']} us late)"
    )
    if st["has_traj"]:
        print(
            f"trajectory:  {st['traj_id']:016x}, {st['traj_samples']} samples at {st['traj_rate_hz']} Hz "
            f"({st['traj_samples'] / max(st['traj_rate_hz'], 1):.2f} s), hash {st['traj_sha'].hex()}"
        )
        prov = provenance.of_status(st)
        if prov.known:
            print(
                f"provenance:  scenario {prov.scenario}, sha256 {prov.scenario_sha or '-'}, "
                f"planned by {prov.planner or '-'}"
            )
        else:
            print("provenance:  none (uploaded without scenario metadata)")
    else:
        print("trajectory:  none stored (host upload)")
    if st["faults"]:
        first = ", ".join(framing.fault_names(st["first_fault"])) or "-"
        latched = ", ".join(framing.fault_names(st["faults"]))
        print(
            f"faults:      {latched} latched (first: {first}, "
            f"node {st['fault_node']}, code 0x{st['fault_code']:x}); clear with `host stop --reset-faults`"
        )
        if st["fault_object"] or st["fault_abort"]:  # a drive's boot-up or SDO check (docs/can.md section 6)
            obj = f"0x{st['fault_object'] >> 8:04X} sub {st['fault_object'] & 0xFF}"
            what = (
                f"SDO abort 0x{st['fault_abort']:08X}"
                if st["fault_abort"]
                else f"expected 0x{st['fault_expected']:X}, read 0x{st['fault_code']:X}"
            )
            print(f"drive:       node {st['fault_node']}, object {obj}: {what}")
    else:
        print("faults:      none")
    if st["run_id"]:
        e = st["tracking_error"]
        print(
            f"last run:    #{st['run_id']}, sample {st['sample_index']}, tracking error "
            f"({e[0]:.4f} m, {e[1]:.4f} m, {e[2]:.4f} rad)"
        )
    if st["upload_active"]:
        print(f"upload:      in progress, {st['upload_received']} bytes received")
    return code
