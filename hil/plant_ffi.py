"""The C plant core (hil/plant/plant.h) from Python: host._shared if it binds it, else hil's own build."""

from __future__ import annotations

import re
import sys
import sysconfig
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parent.parent
OUT = REPO / "build" / "hil" / "cffi"
_SECTION = re.compile(r"/\* cffi:begin \*/(.*?)/\* cffi:end \*/", re.S)


def load() -> tuple[Any, Any]:
    """(ffi, lib) with hilp_* and ffd_*: from host._shared when bound there, else from build/hil/cffi."""
    from host import _shared

    if hasattr(_shared.lib, "hilp_bus_rx"):
        return _shared.ffi, _shared.lib
    if str(OUT) not in sys.path:
        sys.path.insert(0, str(OUT))
    try:
        import _hilplant  # type: ignore[import-not-found]
    except ImportError as e:
        raise ImportError(
            "the C plant core is not built: run `python -m hil.plant_ffi` (make hil does)"
        ) from e
    return _hilplant.ffi, _hilplant.lib


def build() -> Path:
    """Compiles _hilplant (shared/*.c + hil/plant/*.c) into build/hil/cffi."""
    import shutil

    import cffi

    ffi = cffi.FFI()
    for h in ("shared/ffd.h", "hil/plant/plant.h"):
        ffi.cdef("\n".join(_SECTION.findall((REPO / h).read_text())))
    srcs = sorted(str(p) for p in (REPO / "shared").glob("*.c")) + sorted(
        str(p) for p in (REPO / "hil" / "plant").glob("*.c")
    )
    ffi.set_source(
        "_hilplant",
        '#include "ffd.h"\n#include "plant.h"\n',
        sources=srcs,
        include_dirs=[str(REPO / "shared"), str(REPO / "hil" / "plant")],
        extra_compile_args=["-std=c11", "-O2", "-D_POSIX_C_SOURCE=200809L", "-D_DEFAULT_SOURCE"],
        libraries=["m"],
    )
    tmp = OUT / "tmp"
    tmp.mkdir(parents=True, exist_ok=True)
    built = Path(ffi.compile(tmpdir=str(tmp), verbose=False))
    target = OUT / f"_hilplant{sysconfig.get_config_var('EXT_SUFFIX') or '.so'}"
    shutil.copy2(built, target)
    return target


if __name__ == "__main__":
    print(f"built {build()}", file=sys.stderr)
