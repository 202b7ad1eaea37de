"""The environment variables of the `host` command: declared, documented (--help) and checked in one place."""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass

from host.errors import UsageError

# The line rates the serial transport opens (host/link/transport.py checks the same list).
BAUD_RATES = (9600, 19200, 38400, 57600, 115200, 230400, 460800, 921600)
DEFAULT_PORT = "/dev/ttyUSB0"
DEFAULT_BAUD = 115200


def parse_baud(text: str) -> int:
    """A line rate from the command line or the environment; ValueError names what is accepted."""
    try:
        v = int(text)
    except ValueError:
        v = -1
    if v not in BAUD_RATES:
        raise ValueError(
            f"{text!r} is not a supported baud rate: use one of {', '.join(map(str, BAUD_RATES))}"
        )
    return v


def parse_port(text: str) -> str:
    if not text.strip():
        raise ValueError("empty: give a serial device such as /dev/ttyUSB0")
    return text


@dataclass(frozen=True)
class Variable:
    name: str
    meaning: str
    default: str
    parse: Callable[[str], object]


VARIABLES = (
    Variable(
        "OVF_PORT", "serial device of the firmware's link (--port overrides it)", DEFAULT_PORT, parse_port
    ),
    Variable(
        "OVF_BAUD",
        "line rate in baud (--baud overrides it); 921600 where the serial adapter supports it",
        str(DEFAULT_BAUD),
        parse_baud,
    ),
)


def check() -> None:
    """Every variable that is set must parse: a bad one is a one-line usage error (exit 2)."""
    for v in VARIABLES:
        text = os.environ.get(v.name)
        if text is not None:
            try:
                v.parse(text)
            except ValueError as exc:
                raise UsageError(f"environment variable {v.name}: {exc}") from None


def port() -> str:
    return parse_port(os.environ.get("OVF_PORT", DEFAULT_PORT))


def baud() -> int:
    return parse_baud(os.environ.get("OVF_BAUD", str(DEFAULT_BAUD)))


def help_text() -> str:
    """The `environment:` section of `host --help` and of every link command's help."""
    lines = ["environment:"]
    for v in VARIABLES:
        lines.append(f"  {v.name:<10} {v.meaning} (default {v.default})")
    return "\n".join(lines)
