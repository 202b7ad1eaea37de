"""Output files of the host commands: a destination in a missing folder is refused, not created."""

from __future__ import annotations

from pathlib import Path

from host.errors import UsageError


def check_folder(path: str | Path, what: str = "output") -> Path:
    """path as a Path once its folder exists; a UsageError naming the folder otherwise (exit 2)."""
    p = Path(path)
    folder = p.parent
    if not folder.is_dir():
        raise UsageError(f"cannot write {what} {p}: folder {folder} does not exist (create it first)")
    return p
