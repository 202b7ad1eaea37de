"""Writes the trajectory CSV and its provenance sidecar atomically (temporary file, then rename)."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
import numpy.typing as npt

from host.errors import HostError
from host.link.columns import CSV_HEADER
from host.link.provenance import Provenance, sidecar

Array = npt.NDArray[np.float64]

HEADER = CSV_HEADER  # column order: firmware/traj.h


def rows(t: Array, reference: Array, q: Array) -> Array:
    """CSV columns: t, x, y, psi (reference), theta1..3, x_ch, y_ch, psi_ch (simulation); unwrapped."""
    return np.column_stack((t, reference[:, :3], q[:, 3:6], q[:, 0:3]))


def format_rows(table: Array) -> str:
    """Fixed formatting (t to 1 ns, the rest to 12 significant digits), so equal plans give equal bytes."""
    fmt = "%.9f" + ",%.12g" * (table.shape[1] - 1)
    lines = [HEADER]
    lines.extend(fmt % tuple(r) for r in table.tolist())
    return "\n".join(lines) + "\n"


def write(path: str | Path, table: Array, provenance: Provenance | None = None) -> None:
    """Writes the CSV, then its provenance sidecar (host/link/provenance.py) bound to the CSV's bytes:
    a crash between the two leaves a sidecar that names other bytes, which `host upload` ignores."""
    dest = Path(path)
    text = format_rows(table)
    _write_atomic(dest, text)
    if provenance is not None:
        _write_atomic(sidecar(dest), provenance.sidecar_text(text.encode("utf-8")))


def _write_atomic(dest: Path, text: str) -> None:
    """text into dest: a temporary file beside it, then a rename."""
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
