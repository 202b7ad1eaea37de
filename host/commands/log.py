"""`host log -o run.csv`: fetch the telemetry CSV of the last run from the firmware."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from host.link import ops
from host.link.progress import Progress
from host.outputs import check_folder


def register(sub: Any) -> None:
    p = sub.add_parser("log", help="fetch the telemetry of the last run to a CSV")
    ops.add_link_args(p)
    p.add_argument(
        "-o", "--output", type=Path, default=Path("run.csv"), help="CSV to write (default run.csv)"
    )
    p.add_argument("--quiet", action="store_true", help="no progress display")
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue a download that broke off from the bytes it kept (beside the output)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    check_folder(args.output, "the log")
    prog = Progress("log", quiet=args.quiet)
    with ops.session_from(args) as c:
        run_id, size, complete, start = ops.download_log(c, args.output, args.resume, prog)
    prog.finish()
    resumed = f" (resumed at byte {start})" if start else ""
    print(f"run #{run_id}: {size} bytes written to {args.output}{resumed}", file=sys.stderr)
    if not complete:
        print(
            f"host log: warning: run #{run_id} is still in progress: the log is partial; fetch it again "
            "after the run ends",
            file=sys.stderr,
        )
    return 0
