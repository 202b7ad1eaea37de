"""`host stop`: abort execution (quick stop, drives disabled); --reset-faults also clears latched faults."""

from __future__ import annotations

import argparse
from typing import Any

from host._shared import lib
from host.link import framing, ops


def register(sub: Any) -> None:
    p = sub.add_parser("stop", help="abort execution of the trajectory (motors safe)")
    ops.add_link_args(p)
    p.add_argument(
        "--reset-faults", action="store_true", help="then clear latched faults (after fixing them)"
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    with ops.session_from(args) as c:
        ops.command(c, lib.LINK_T_STOP, "STOP")
        if args.reset_faults:
            ops.command(c, lib.LINK_T_RESET, "RESET")
        st = ops.status(c)
    print(f"stopped; state {framing.state_name(st['state'])}")
    return 0
