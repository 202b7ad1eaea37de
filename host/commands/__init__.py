"""Subcommands of the `host` CLI: each module here defines register(subparsers) and is found by host.cli."""
