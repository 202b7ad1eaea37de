"""`host start`: begin executing the stored trajectory (the firmware checks the start pose and faults)."""

from __future__ import annotations

import argparse
from typing import Any

from host._shared import lib
from host.link import ops


def register(sub: Any) -> None:
    p = sub.add_parser("start", help="begin executing the stored trajectory")
    ops.add_link_args(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    with ops.session_from(args) as c:
        ops.command(c, lib.LINK_T_START, "START")
        st = ops.status(c)
    print(f"started trajectory {st['traj_id']:016x} (run #{st['run_id']}); abort with `host stop`")
    return 0
