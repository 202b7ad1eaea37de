"""`host start`: begin executing the stored trajectory (the firmware checks the start pose and faults)."""

from __future__ import annotations

import argparse
from typing import Any

from host._shared import lib
from host.link import framing, ops
from host.link.errors import LinkError, RejectedError


def register(sub: Any) -> None:
    p = sub.add_parser("start", help="begin executing the stored trajectory")
    ops.add_link_args(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    with ops.session_from(args) as c:
        try:
            ops.command(c, lib.LINK_T_START, "START")
        except RejectedError as exc:
            if exc.code != lib.LINK_E_STATE:
                raise
            # Name the state the firmware is in (and its faults) so the user knows what to do first.
            st = ops.status(c)
            state = framing.state_name(st["state"])
            faults = ", ".join(framing.fault_names(st["faults"]))
            hint = (
                f"faults latched: {faults}; clear them with `host stop --reset-faults`"
                if st["faults"]
                else "wait for idle, or `host stop` a run in progress"
            )
            raise LinkError(f"firmware refused START in state {state} ({exc.reason}): {hint}") from None
        st = ops.status(c)
    print(f"started trajectory {st['traj_id']:016x} (run #{st['run_id']}); abort with `host stop`")
    return 0
