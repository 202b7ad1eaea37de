"""Argument types shared by the `host` subcommands: a parsed value, or an error that says what is expected."""

from __future__ import annotations

import argparse
from collections.abc import Callable


def whole_number(low: int, *, inclusive: bool = True) -> Callable[[str], int]:
    """An argparse type: a whole number >= low (inclusive) or > low."""
    bound = f"{'>=' if inclusive else '>'} {low}"

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
        if v < low or (v == low and not inclusive):
            raise argparse.ArgumentTypeError(f"expected a number {bound}, got {v}")
        return v

    return parse
