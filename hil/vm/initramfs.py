"""Builds (and caches) the run-on-vcan guest initramfs: static busybox, CAN/9p/virtio modules, init.sh."""

from __future__ import annotations

import argparse
import gzip
import hashlib
import json
import lzma
import os
import re
import stat
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

HERE = Path(__file__).resolve().parent
INIT_SCRIPT = HERE / "init.sh"

# What the guest needs; their dependencies come from modules.dep.
# can/can-raw: AF_CAN sockets; vcan: the virtual bus; 9p/9pnet_virtio/virtio_pci: the host file shares.
WANTED_MODULES = ("can", "can_raw", "vcan", "virtio_pci", "9pnet_virtio", "9p")

BUSYBOX_CANDIDATES = ("/bin/busybox", "/usr/bin/busybox")


class BuildError(RuntimeError):
    """The initramfs cannot be built on this machine (no kernel, no module, no static busybox...)."""


@dataclass(frozen=True)
class Kernel:
    """A bootable kernel image and its module tree."""

    version: str
    image: Path
    moddir: Path


def _modname(path: str) -> str:
    """kernel/net/can/can-raw.ko.xz -> can_raw (the kernel treats - and _ alike)."""
    base = path.rsplit("/", 1)[-1]
    base = re.sub(r"\.ko(\.(xz|gz|zst))?$", "", base)
    return base.replace("-", "_")


def find_kernels(boot: Path = Path("/boot"), modroot: Path = Path("/lib/modules")) -> list[Kernel]:
    """All kernels with an image in /boot and a vcan module, newest version first."""
    found: list[Kernel] = []
    for image in boot.glob("vmlinuz-*"):
        version = image.name.removeprefix("vmlinuz-")
        moddir = modroot / version
        dep = moddir / "modules.dep"
        if not dep.is_file():
            continue
        text = dep.read_text()
        if "/vcan.ko" not in text and not _is_builtin(moddir, "vcan"):
            continue
        found.append(Kernel(version, image, moddir))

    def key(k: Kernel) -> list[int]:
        return [int(x) for x in re.findall(r"\d+", k.version)]

    return sorted(found, key=key, reverse=True)


def pick_kernel(explicit: str | None = None) -> Kernel:
    """The kernel to boot: $RUN_ON_VCAN_KERNEL / explicit version, else the newest with vcan."""
    kernels = find_kernels()
    want = explicit or os.environ.get("RUN_ON_VCAN_KERNEL")
    if want:
        for k in kernels:
            if k.version == want or str(k.image) == want:
                return k
        raise BuildError(f"kernel {want!r} not found (with vcan) in /boot + /lib/modules")
    if not kernels:
        raise BuildError(
            "no kernel with vcan.ko found: install Debian's linux-image-amd64 "
            "(/boot/vmlinuz-*, /lib/modules/*)"
        )
    return kernels[0]


def _is_builtin(moddir: Path, name: str) -> bool:
    builtin = moddir / "modules.builtin"
    if not builtin.is_file():
        return False
    return any(_modname(line.strip()) == name for line in builtin.read_text().splitlines() if line.strip())


def parse_modules_dep(text: str) -> dict[str, tuple[str, list[str]]]:
    """modules.dep text -> {modname: (relative path, [relative paths of direct dependencies])}."""
    out: dict[str, tuple[str, list[str]]] = {}
    for line in text.splitlines():
        if ":" not in line:
            continue
        mod, _, deps = line.partition(":")
        mod = mod.strip()
        out[_modname(mod)] = (mod, deps.split())
    return out


def resolve_modules(
    dep: dict[str, tuple[str, list[str]]], wanted: tuple[str, ...], builtin: set[str]
) -> list[str]:
    """Relative module paths to insmod, dependencies before their users, each once.

    Builtin modules are skipped. modules.dep already lists the full transitive closure of
    each module; a depth-first walk over it still gives a valid load order.
    """
    by_path = {path: name for name, (path, _) in dep.items()}
    order: list[str] = []
    seen: set[str] = set()

    def visit(name: str, chain: tuple[str, ...]) -> None:
        if name in seen or name in builtin:
            return
        if name not in dep:
            raise BuildError(f"module {name!r} neither in modules.dep nor builtin (needed by {chain})")
        if name in chain:
            raise BuildError(f"dependency cycle: {(*chain, name)}")
        path, deps = dep[name]
        for d in deps:
            visit(by_path.get(d, _modname(d)), (*chain, name))
        seen.add(name)
        order.append(path)

    for w in wanted:
        visit(w.replace("-", "_"), ())
    return order


def _builtin_names(moddir: Path) -> set[str]:
    builtin = moddir / "modules.builtin"
    if not builtin.is_file():
        return set()
    return {_modname(line.strip()) for line in builtin.read_text().splitlines() if line.strip()}


def _read_module(path: Path) -> bytes:
    data = path.read_bytes()
    if path.name.endswith(".ko.xz"):
        return lzma.decompress(data)
    if path.name.endswith(".ko.gz"):
        return gzip.decompress(data)
    if path.name.endswith(".ko.zst"):
        raise BuildError(f"{path}: zstd-compressed modules are not supported (no zstd in the stdlib)")
    return data


def find_busybox() -> Path:
    """A statically linked busybox (Debian's busybox-static)."""
    for cand in BUSYBOX_CANDIDATES:
        p = Path(cand)
        if p.is_file():
            head = p.read_bytes()[: 4096 * 16]
            # A dynamic executable names its ELF interpreter; a static one does not.
            if b"/ld-linux" in head or b"ld-linux-x86-64" in head:
                continue
            return p
    raise BuildError("no static busybox found: apt-get install busybox-static")


class Cpio:
    """Minimal writer of the 'newc' cpio format the kernel unpacks as initramfs."""

    def __init__(self) -> None:
        self._parts: list[bytes] = []
        self._ino = 1

    def _entry(self, name: str, mode: int, data: bytes = b"", rdev: tuple[int, int] = (0, 0)) -> None:
        self._ino += 1
        fields = [
            self._ino,
            mode,
            0,
            0,
            1,
            0,
            len(data),
            0,
            0,
            rdev[0],
            rdev[1],
            len(name) + 1,
            0,
        ]
        hdr = b"070701" + b"".join(b"%08X" % f for f in fields)
        blob = hdr + name.encode() + b"\0"
        blob += b"\0" * (-len(blob) % 4)
        blob += data
        blob += b"\0" * (-len(blob) % 4)
        self._parts.append(blob)

    def dir(self, name: str) -> None:
        self._entry(name, stat.S_IFDIR | 0o755)

    def file(self, name: str, data: bytes, mode: int = 0o644) -> None:
        self._entry(name, stat.S_IFREG | mode, data)

    def symlink(self, name: str, target: str) -> None:
        self._entry(name, stat.S_IFLNK | 0o777, target.encode())

    def chardev(self, name: str, major: int, minor: int, mode: int = 0o600) -> None:
        self._entry(name, stat.S_IFCHR | mode, rdev=(major, minor))

    def finish(self) -> bytes:
        self._entry("TRAILER!!!", 0)
        return b"".join(self._parts)


def _inputs_digest(kernel: Kernel, busybox: Path, modules: list[str]) -> str:
    h = hashlib.sha256()
    h.update(Path(__file__).read_bytes())
    h.update(INIT_SCRIPT.read_bytes())
    h.update(kernel.version.encode())
    for p in [busybox, kernel.moddir / "modules.dep", *[kernel.moddir / m for m in modules]]:
        st = p.stat()
        h.update(f"{p}:{st.st_size}:{st.st_mtime_ns}\n".encode())
    return h.hexdigest()


def build(
    outdir: Path, kernel: Kernel | None = None, *, force: bool = False, log: bool = True
) -> tuple[Path, Kernel]:
    """Builds outdir/initramfs-<kver>.cpio unless an up-to-date one is there; returns (path, kernel)."""
    kernel = kernel or pick_kernel()
    busybox = find_busybox()
    dep = parse_modules_dep((kernel.moddir / "modules.dep").read_text())
    modules = resolve_modules(dep, WANTED_MODULES, _builtin_names(kernel.moddir))
    digest = _inputs_digest(kernel, busybox, modules)

    outdir.mkdir(parents=True, exist_ok=True)
    out = outdir / f"initramfs-{kernel.version}.cpio"
    stamp = out.with_suffix(".json")
    if not force and out.is_file() and stamp.is_file():
        try:
            if json.loads(stamp.read_text()).get("digest") == digest:
                return out, kernel
        except (ValueError, OSError):
            pass

    cp = Cpio()
    for d in (
        "bin",
        "sbin",
        "usr",
        "usr/bin",
        "usr/sbin",
        "dev",
        "proc",
        "sys",
        "host",
        "job",
        "tmp",
        "run",
        "etc",
        "lib",
        "lib/modules",
    ):
        cp.dir(d)
    cp.chardev("dev/console", 5, 1)
    cp.chardev("dev/null", 1, 3, 0o666)
    cp.file("bin/busybox", busybox.read_bytes(), 0o755)
    cp.symlink("bin/sh", "busybox")
    cp.file("init", INIT_SCRIPT.read_bytes(), 0o755)
    names = []
    for rel in modules:
        name = _modname(rel) + ".ko"
        names.append(name)
        cp.file(f"lib/modules/{name}", _read_module(kernel.moddir / rel))
    cp.file("etc/modules.load", ("\n".join(names) + "\n").encode())
    cp.file("etc/kernel-version", (kernel.version + "\n").encode())

    fd, tmp = tempfile.mkstemp(dir=outdir, prefix=".initramfs-")
    with os.fdopen(fd, "wb") as f:
        f.write(cp.finish())
    os.chmod(tmp, 0o644)
    os.replace(tmp, out)
    stamp.write_text(json.dumps({"digest": digest, "kernel": kernel.version, "modules": modules}, indent=1))
    if log:
        print(
            f"run-on-vcan: built {out} (kernel {kernel.version}, modules: {' '.join(names)})", file=sys.stderr
        )
    return out, kernel


def extract_vmlinux(kernel: Kernel, outdir: Path) -> Path | None:
    """The uncompressed ELF vmlinux inside a bzImage, cached in outdir; None if not possible.

    qemu boots it through its PVH entry point (CONFIG_PVH), which skips the bzImage's
    self-decompression: xz under TCG costs about 2 s of every boot, the stdlib does it once.
    """
    out = outdir / f"vmlinux-{kernel.version}"
    stamp = out.with_suffix(".stamp")
    st = kernel.image.stat()
    key = f"{kernel.image}:{st.st_size}:{st.st_mtime_ns}"
    if out.is_file() and stamp.is_file() and stamp.read_text() == key:
        return out
    data = kernel.image.read_bytes()
    raw: bytes | None = None
    for magic, decomp in ((b"\xfd7zXZ\x00", "xz"), (b"\x1f\x8b\x08", "gz")):
        i = data.find(magic)
        if i < 0:
            continue
        try:
            if decomp == "xz":
                raw = lzma.LZMADecompressor().decompress(data[i:])
            else:
                raw = gzip.GzipFile(fileobj=__import__("io").BytesIO(data[i:])).read()
        except (lzma.LZMAError, OSError, EOFError):
            raw = None
        if raw and raw[:4] == b"\x7fELF":
            break
        raw = None
    if raw is None or b"Xen\x00" not in raw:  # the PVH entry is a Xen ELF note
        return None
    outdir.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=outdir, prefix=".vmlinux-")
    with os.fdopen(fd, "wb") as f:
        f.write(raw)
    os.chmod(tmp, 0o644)
    os.replace(tmp, out)
    stamp.write_text(key)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument(
        "--out",
        type=Path,
        default=HERE.parent.parent / "build" / "hil" / "vm",
        help="output directory (default: build/hil/vm of the repo)",
    )
    ap.add_argument("--kernel", help="kernel version to use (default: newest with vcan)")
    ap.add_argument("--force", action="store_true", help="rebuild even if up to date")
    args = ap.parse_args(argv)
    try:
        path, kernel = build(args.out, pick_kernel(args.kernel), force=args.force)
    except BuildError as e:
        print(f"initramfs: {e}", file=sys.stderr)
        return 2
    print(f"{path} {kernel.image}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
