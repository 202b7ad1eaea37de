"""The `host` command: finds every subcommand module in host.commands and dispatches to it."""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
from collections.abc import Sequence

import host
from host import commands, env, helptext
from host.errors import HostError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="host",
        description="Plan, upload and fly OVF trajectories of the free-floating planar manipulator.",
        epilog=helptext.main_epilog(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {host.__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    # Each module in host/commands registers its own subcommand(s) and sets
    # `func` (args -> exit status) on its parser.
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        module = importlib.import_module(f"{commands.__name__}.{info.name}")
        module.register(sub)
    helptext.apply(sub)
    return parser


# Bounds of the serial link options every link command shares (host/link/ops.py add_link_args).
MAX_RETRIES = 100
MAX_BAUD = 4_000_000


def _check_link_args(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """--retries and --baud are usage errors out of range, before anything is opened."""
    retries = getattr(args, "retries", None)
    if retries is not None and not 0 <= retries <= MAX_RETRIES:
        parser.error(f"--retries {retries}: must be 0..{MAX_RETRIES}")
    baud = getattr(args, "baud", None)
    if baud is not None and not 0 < baud <= MAX_BAUD:
        parser.error(f"--baud {baud}: must be 1..{MAX_BAUD} (e.g. 115200)")


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    _check_link_args(parser, args)
    try:
        env.check()
        status: int = args.func(args)
    except HostError as exc:
        print(f"host {args.command}: error: {exc}", file=sys.stderr)
        return exc.exit_status
    except KeyboardInterrupt:
        print(f"host {args.command}: interrupted", file=sys.stderr)
        return 130
    return status


if __name__ == "__main__":
    sys.exit(main())
