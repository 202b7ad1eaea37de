"""Writes the trajectory CSV atomically (temporary file, then rename): gripper reference, simulated state."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
import numpy.typing as npt

from host.errors import HostError
from host.link.columns import CSV_HEADER
from host.link.provenance import Provenance

Array = npt.NDArray[np.float64]

HEADER = CSV_HEADER  # column order: firmware/traj.h


def rows(t: Array, reference: Array, q: Array) -> Array:
    """CSV columns: t, x, y, psi (reference), theta1..3, x_ch, y_ch, psi_ch (simulation); unwrapped."""
    return np.column_stack((t, reference[:, :3], q[:, 3:6], q[:, 0:3]))


def format_rows(table: Array, provenance: Provenance | None = None) -> str:
    """Fixed formatting (t to 1 ns, the rest to 12 significant digits), so equal plans give equal bytes;
    the provenance lines ("# key: value", host/link/provenance.py) right below the column line."""
    fmt = "%.9f" + ",%.12g" * (table.shape[1] - 1)
    lines = [HEADER]
    if provenance is not None:
        lines.extend(provenance.lines())
    lines.extend(fmt % tuple(r) for r in table.tolist())
    return "\n".join(lines) + "\n"


def write(path: str | Path, table: Array, provenance: Provenance | None = None) -> None:
    """Writes the CSV next to its destination, then renames it into place."""
    dest = Path(path)
    text = format_rows(table, provenance)
    directory = dest.parent if str(dest.parent) else Path(".")
    try:
        directory.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{dest.name}.", suffix=".tmp", dir=directory)
    except OSError as exc:
        raise HostError(f"cannot write {dest}: {exc.strerror or exc}") from None
    try:
        # mkstemp creates the file 0600; the CSV gets what any file the user writes gets (0666 & ~umask).
        umask = os.umask(0)
        os.umask(umask)
        os.fchmod(fd, 0o666 & ~umask)
        with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as f:
            f.write(text)
        os.replace(tmp, dest)
    except OSError as exc:
        Path(tmp).unlink(missing_ok=True)
        raise HostError(f"cannot write {dest}: {exc.strerror or exc}") from None
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
