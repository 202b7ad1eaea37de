"""Builds the cffi API-mode extension host._shared from the C headers' cffi:begin/end sections."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import cffi

ROOT = Path(__file__).resolve().parent.parent

# Every C module the host binds: (header, its sources' patterns...). The header's text between
# the cffi:begin and cffi:end markers is the one declaration of its API, used
# by the C compiler and by cffi alike, so the two cannot drift apart.
MODULES: list[tuple[str, list[str]]] = [
    (header, sorted(str(p.relative_to(ROOT)) for pattern in patterns for p in ROOT.glob(pattern)))
    for header, *patterns in [
        ("shared/ffd.h", "shared/*.c"),
        ("host/chelper/ovf.h", "host/chelper/*.c"),
        ("shared/link/link.h", "shared/link/*.c"),
        ("firmware/faults.h", "firmware/faults.c"),
        ("firmware/traj.h", "firmware/traj.c"),
        ("firmware/config.h", "firmware/config.c", "firmware/keys.c"),
        ("firmware/control.h", "firmware/control.c"),
        ("hil/plant/plant.h", "hil/plant/*.c"),
        ("hil/plant/mismatch.h",),  # its source is among the plant's
        ("hil/plant/commission.h",),  # so is this one's
    ]
]

_SECTION = re.compile(r"/\* cffi:begin \*/(.*?)/\* cffi:end \*/", re.S)


def cdef_of(header: Path) -> str:
    """The declarations between the cffi markers of one header, macros expanded.

    A section may generate its declarations from X-macro tables (shared/link/link.h):
    the C preprocessor expands them here exactly as the C compiler does.
    """
    text = header.read_text()
    found = _SECTION.findall(text)
    if not found:
        raise SystemExit(f"{header}: no /* cffi:begin */ ... /* cffi:end */ section")
    section = "\n".join(found)
    if "#" not in section:
        return section
    cc = os.environ.get("CC", "cc").split()
    cmd = [*cc, "-E", "-P", "-undef", "-x", "c", "-"]
    run = subprocess.run(cmd, input=section, capture_output=True, text=True)
    if run.returncode != 0:
        raise SystemExit(f"{header}: preprocessing its cffi section failed:\n{run.stderr}")
    return run.stdout


def make_builder(for_setuptools: bool) -> cffi.FFI:
    """The builder of host._shared, for setuptools (setup.py: cffi_modules) or for `make host` (main)."""
    ffi = cffi.FFI()
    includes = []
    sources: list[str] = []

    # setuptools runs this from the project's root and refuses absolute paths; cffi's own compile()
    # (make host) works in its temporary folder and needs them absolute.
    def rel(p: Path) -> str:
        return os.path.relpath(p) if for_setuptools else str(p)

    include_dirs = {rel(ROOT)}
    for header, srcs in MODULES:
        ffi.cdef(cdef_of(ROOT / header))
        includes.append(f'#include "{header}"')
        sources.extend(rel(ROOT / s) for s in srcs)
        include_dirs.add(rel((ROOT / header).parent))
    ffi.set_source(
        "host._shared",
        "\n".join(includes),
        sources=sources,
        include_dirs=sorted(include_dirs),
        extra_compile_args=[
            "-std=c11",
            "-O2",
            "-Wall",
            "-Wextra",
            # A user's compiler may warn where ours does not: a new warning must not make `pip install`
            # fail. The project's own build (make host) keeps warnings fatal.
            *([] if for_setuptools else ["-Werror"]),
            "-D_POSIX_C_SOURCE=200809L",
            "-D_DEFAULT_SOURCE",
            "-Wno-unused-parameter",
        ],
        libraries=["m"],
    )
    return ffi


# What setuptools builds into the wheel (setup.py: cffi_modules).
ffibuilder = make_builder(for_setuptools=True)


def main() -> None:
    tmp = ROOT / "build" / "cffi"
    tmp.mkdir(parents=True, exist_ok=True)
    built = Path(make_builder(for_setuptools=False).compile(tmpdir=str(tmp), verbose=False))
    suffix = sysconfig.get_config_var("EXT_SUFFIX") or ".so"
    target = ROOT / "host" / f"_shared{suffix}"
    # Copy beside the target, then rename over it: a process that has the old
    # module mapped keeps its (unlinked) file instead of seeing it rewritten.
    tmp_target = target.with_name(f".{target.name}.tmp")
    shutil.copy2(built, tmp_target)
    os.replace(tmp_target, target)
    print(f"built {target.relative_to(ROOT)}", file=sys.stderr)


if __name__ == "__main__":
    main()
