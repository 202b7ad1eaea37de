"""The trajectory CSV columns in order, from the firmware's TRAJ_COLUMN_LIST (firmware/traj.h)."""

from __future__ import annotations

from host._shared import ffi, lib

COLUMNS: tuple[str, ...] = tuple(
    ffi.string(lib.traj_column_name(i)).decode() for i in range(lib.TRAJ_COLUMNS)
)
CSV_HEADER: str = ",".join(COLUMNS)
