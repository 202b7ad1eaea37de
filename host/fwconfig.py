"""The firmware's configuration read by the firmware's own parser and defaults (firmware/config.c, bound)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from host._shared import ffi, lib


class ConfigError(ValueError):
    """A configuration the firmware would refuse; the message names the file and line."""


def defaults() -> Any:
    """A `struct fw_config *` holding the firmware's defaults."""
    c = ffi.new("struct fw_config *")
    lib.fw_config_defaults(c)
    return c


def parse(text: str | bytes, source: str = "config") -> Any:
    """Text parsed over the defaults and checked exactly as the firmware does at start-up."""
    data = text.encode("utf-8") if isinstance(text, str) else text
    if b"\0" in data:
        raise ConfigError(f"{source}: contains a NUL byte")
    c = defaults()
    err = ffi.new("char[]", 400)
    if lib.fw_config_parse(c, data, err, 400) != 0:
        raise ConfigError(f"{source}: {_text(err)}")
    return c


def load(path: Path) -> Any:
    """The file at path read and checked by the firmware's loader (size limit, NUL bytes, syntax, ranges)."""
    c = defaults()
    err = ffi.new("char[]", 600)
    if lib.fw_config_load(c, str(path).encode(), err, 600) != 0:
        raise ConfigError(_text(err))
    return c


def keys() -> list[str]:
    """Every key the firmware knows, in its table's order."""
    out: list[str] = []
    buf = ffi.new("char[]", 64)
    while lib.fw_config_key(len(out), buf, 64) == 0:
        out.append(ffi.string(buf).decode())
    return out


def values(c: Any) -> dict[str, str]:
    """key -> value as text that the firmware parses back to the same value."""
    out: dict[str, str] = {}
    buf = ffi.new("char[]", 300)
    for k in keys():
        if lib.fw_config_value(c, k.encode(), buf, 300) != 0:
            raise ConfigError(f"{k}: value not printable")
        out[k] = ffi.string(buf).decode()
    return out


def _text(err: Any) -> str:
    return str(ffi.string(err).decode("utf-8", "replace"))
