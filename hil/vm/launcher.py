"""run-on-vcan: runs a command where a SocketCAN vcan interface exists: on the host, or in a qemu guest."""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import errno
import os
import re
import shlex
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import IO

from hil.vm import initramfs

REPO = Path(__file__).resolve().parent.parent.parent
DEFAULT_TIMEOUT_S = 20 * 60
DEFAULT_MEM_MB = 1536
DEFAULT_SMP = 1  # see docs/hil-vm.md: boots in half the CPU time; the rig's two sides take turns anyway
QEMU = "qemu-system-x86_64"

# Directories the guest mounts fresh tmpfs on (init.sh).
TMPFS_DIRS = (Path("/tmp"), Path("/run"), Path("/var/tmp"), Path("/dev/shm"))

# Exit statuses of run-on-vcan itself (the command's own status is passed through otherwise).
RC_TIMEOUT = 124
RC_GUEST_FAILED = 125

# Host environment variables the guest gets when set, besides -e NAME and these prefixes.
PASS_ENV = (
    "PATH",
    "HOME",
    "USER",
    "LOGNAME",
    "LANG",
    "LC_ALL",
    "LC_CTYPE",
    "TERM",
    "TZ",
    "VIRTUAL_ENV",
    "PYTHONPATH",
    "PYTHONHASHSEED",
    "PYTHONUNBUFFERED",
    "PYTEST_ADDOPTS",
    "CI",
    "BUILD",
    "SOURCE_DATE_EPOCH",
)
PASS_ENV_PREFIXES = ("HIL_", "OVF_", "RUN_ON_VCAN_")
# Set in the guest only: its root file system is the host's, read-only, with tmpfs on /tmp.
GUEST_ENV = {
    "PYTHONDONTWRITEBYTECODE": "1",
    "PYTHONUNBUFFERED": "1",  # stdout is a file on the 9p share there: no block buffering of progress
    "TMPDIR": "/tmp",
    "XDG_CACHE_HOME": "/tmp/.cache",
    "MPLCONFIGDIR": "/tmp/.mplconfig",
}


def log(msg: str) -> None:
    with contextlib.suppress(OSError):  # a closed stderr must not stop the clean-up
        print(f"run-on-vcan: {msg}", file=sys.stderr, flush=True)


@dataclass
class Options:
    """What to run and how."""

    cmd: list[str]
    mode: str = "auto"  # auto | direct | guest
    iface: str = "vcan0"
    cwd: Path = field(default_factory=Path.cwd)
    timeout_s: float = DEFAULT_TIMEOUT_S
    env: dict[str, str] = field(default_factory=dict)
    rw: list[Path] = field(default_factory=list)
    build_dir: Path = REPO / "build"
    mem_mb: int = DEFAULT_MEM_MB
    smp: int = DEFAULT_SMP
    verbose: bool = False
    keep: bool = False
    host_cache: str = "loose"
    machine: str = "pc"  # pc | qboot (pc with the small qboot firmware instead of SeaBIOS)
    pvh: bool = True  # boot the extracted ELF vmlinux (PVH) instead of the bzImage
    tcg_thread: str = "multi"  # multi | single (with smp > 1)


# ---------------------------------------------------------------------------------------------
# Direct path
# ---------------------------------------------------------------------------------------------


def af_can_available() -> tuple[bool, str]:
    """Whether this kernel lets us open a raw CAN socket (loading can-raw if we may)."""
    for attempt in (0, 1):
        try:
            s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
        except OSError as e:
            if (
                attempt == 0
                and e.errno in (errno.EAFNOSUPPORT, errno.EPROTONOSUPPORT)
                and os.geteuid() == 0
                and shutil.which("modprobe")
            ):
                subprocess.run(
                    ["modprobe", "-q", "can-raw"],
                    check=False,
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                )
                continue
            return False, f"socket(AF_CAN) failed: {os.strerror(e.errno or 0)}"
        except AttributeError:
            return False, "this Python has no AF_CAN"
        s.close()
        return True, "AF_CAN ok"
    return False, "socket(AF_CAN) failed"


def _iface_up(iface: str) -> bool:
    try:
        flags = int(Path(f"/sys/class/net/{iface}/flags").read_text(), 16)
    except (OSError, ValueError):
        return False
    return bool(flags & 0x1)  # IFF_UP


def ensure_host_vcan(iface: str) -> tuple[bool, str]:
    """Makes iface exist and be up on the host if we can; (ok, why not)."""
    ip = shutil.which("ip") or "/sbin/ip"
    if not Path(f"/sys/class/net/{iface}").exists():
        if os.geteuid() != 0:
            return False, (
                f"{iface} does not exist and we are not root; to use the direct path run: "
                f"sudo modprobe vcan && sudo ip link add dev {iface} type vcan && "
                f"sudo ip link set up {iface}"
            )
        if shutil.which("modprobe"):
            subprocess.run(
                ["modprobe", "-q", "vcan"], check=False, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
            )
        r = subprocess.run(
            [ip, "link", "add", "dev", iface, "type", "vcan"], check=False, capture_output=True, text=True
        )
        if r.returncode != 0:
            return False, f"cannot create {iface}: {r.stderr.strip() or r.returncode}"
    if not _iface_up(iface):
        r = subprocess.run([ip, "link", "set", "up", iface], check=False, capture_output=True, text=True)
        if r.returncode != 0 or not _iface_up(iface):
            return False, f"{iface} is down and cannot be brought up: {r.stderr.strip()}"
    return True, f"{iface} up"


def child_env(opts: Options, mode: str) -> dict[str, str]:
    """The environment the command gets, on either path."""
    env: dict[str, str] = {}
    for k, v in os.environ.items():
        if k in PASS_ENV or k.startswith(PASS_ENV_PREFIXES):
            env[k] = v
    venv_bin = str(REPO / ".venv" / "bin")
    path = env.get("PATH", "/usr/local/bin:/usr/bin:/bin:/usr/local/sbin:/usr/sbin:/sbin")
    if Path(venv_bin).is_dir() and venv_bin not in path.split(":"):
        path = f"{venv_bin}:{path}"
    env["PATH"] = path
    if mode == "guest":
        env.update(GUEST_ENV)
        env.setdefault("HOME", "/root")
    env.update(opts.env)
    env["RUN_ON_VCAN"] = mode
    env["RUN_ON_VCAN_IFACE"] = opts.iface
    return env


class _TerminatedError(Exception):
    """SIGTERM/SIGHUP arrived: clean up and exit."""


def _raise_terminated(signum: int, _frame: FrameType | None) -> None:
    raise _TerminatedError(signum)


def _kill_group(proc: subprocess.Popen[bytes], grace_s: float = 3.0) -> None:
    if proc.poll() is not None:
        return
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGTERM)
    try:
        proc.wait(grace_s)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()


def _die_with_parent() -> None:
    """preexec_fn: the child gets SIGKILL when run-on-vcan dies, however it dies (Linux prctl)."""
    with contextlib.suppress(OSError, AttributeError):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG


def run_direct(opts: Options) -> int:
    env = child_env(opts, "direct")
    t0 = time.monotonic()
    proc = subprocess.Popen(
        opts.cmd, cwd=opts.cwd, env=env, start_new_session=True, preexec_fn=_die_with_parent
    )
    try:
        rc = proc.wait(opts.timeout_s)
    except subprocess.TimeoutExpired:
        log(f"timeout after {opts.timeout_s:.0f} s, killing the command")
        _kill_group(proc)
        return RC_TIMEOUT
    except (KeyboardInterrupt, _TerminatedError):
        _kill_group(proc)
        return 130
    finally:
        _kill_group(proc)
    if opts.verbose:
        log(f"command exited with {rc} after {time.monotonic() - t0:.1f} s")
    return rc if rc >= 0 else 128 - rc


# ---------------------------------------------------------------------------------------------
# Guest path
# ---------------------------------------------------------------------------------------------


def guest_script(opts: Options, env: dict[str, str]) -> str:
    """The job as the chroot's /bin/sh runs it: cd to the cwd, then exec CMD with exactly env."""
    assigns = " ".join(shlex.quote(f"{k}={v}") for k, v in sorted(env.items()))
    return (
        f"cd {shlex.quote(str(opts.cwd))} || exit {RC_GUEST_FAILED}\n"
        f"exec /usr/bin/env -i {assigns} " + " ".join(shlex.quote(a) for a in opts.cmd) + "\n"
    )


def qemu_command(opts: Options, kernel: Path, initrd: Path, jobdir: Path, rw: list[Path]) -> list[str]:
    smp = max(1, opts.smp)
    accel = f"tcg,thread={opts.tcg_thread}" if smp > 1 else "tcg"
    append = " ".join(
        [
            "console=ttyS0",
            "quiet",
            "loglevel=3",
            "panic=-1",
            "rdinit=/init",
            "i8042.noaux",
            "i8042.nokbd",
            "i8042.nopnp",
            "no_timer_check",
            "tsc=reliable",
            "mitigations=off",
            "random.trust_cpu=on",
            # The crypto self-tests and the W+X check cost ~1 s of CPU under TCG.
            "cryptomgr.notests",
            "rodata=off",
        ]
    )
    if smp == 1:
        # ACPI (interpreter, PCI link IRQs) is another ~1.5 s; without it the kernel takes the
        # CPUs from SeaBIOS's MP table, which lists one, so only for one vCPU. There is no S5
        # power-off then: init ends with reboot -f, which -no-reboot turns into qemu's exit.
        append += " acpi=off"
    extra = os.environ.get("RUN_ON_VCAN_APPEND", "")  # for debugging, e.g. "loglevel=7 initcall_debug"
    if extra:
        append += " " + extra
    machine: list[str] = []
    if opts.machine == "qboot":
        machine = ["-M", "pc", "-bios", "qboot.rom"]
    cmd = [
        QEMU,
        *machine,
        "-accel",
        accel,
        "-cpu",
        "max",
        "-m",
        str(opts.mem_mb),
        "-smp",
        str(smp),
        "-nodefaults",
        "-no-user-config",
        "-display",
        "none",
        "-no-reboot",
        "-serial",
        "stdio",
        "-nic",
        "none",
        "-kernel",
        str(kernel),
        "-initrd",
        str(initrd),
        "-append",
        append,
    ]
    shares = [("host", Path("/"), "passthrough,readonly=on"), ("job", jobdir, "none")]
    shares += [(f"rw{i}", p, "none") for i, p in enumerate(rw)]
    for tag, path, model in shares:
        cmd += ["-virtfs", f"local,path={path},mount_tag={tag},security_model={model},multidevs=remap"]
    return cmd


class _Tail:
    """Copies what the guest appends to a file on a 9p share to one of our streams."""

    def __init__(self, path: Path, out: IO[bytes]) -> None:
        self.path = path
        self.out = out
        self.pos = 0
        self.dead = False

    def pump(self) -> None:
        if self.dead:
            return
        try:
            with self.path.open("rb") as f:
                f.seek(self.pos)
                data = f.read()
        except FileNotFoundError:
            return
        if data:
            self.pos += len(data)
            try:
                self.out.write(data)
                self.out.flush()
            except (BrokenPipeError, ValueError):  # reader went away (`| head`): keep running, stop copying
                self.dead = True


def _console_reader(
    stream: IO[bytes], logf: IO[bytes], verbose: bool, booted: threading.Event, t0: float
) -> None:
    for raw in iter(stream.readline, b""):
        with contextlib.suppress(ValueError, OSError):  # the log is closed once qemu is gone
            logf.write(raw)
            logf.flush()
        line = raw.decode(errors="replace").rstrip("\r\n")
        m = re.match(r"run-on-vcan-guest: booted in ([0-9.]+) s", line)
        if m:
            booted.set()
            log(
                f"guest booted in {time.monotonic() - t0:.1f} s (wall, qemu start to job start; "
                f"guest kernel uptime {float(m.group(1)):.1f} s)"
            )
        elif verbose or "FATAL" in line or "Kernel panic" in line:
            print(f"[guest] {line}", file=sys.stderr, flush=True)


def _gc_jobs(jobs: Path, max_age_s: float = 3600.0) -> None:
    """Removes job directories of runs that died (their pid is gone) over an hour ago."""
    now = time.time()
    for d in jobs.iterdir():
        try:
            pid = int(d.name.rsplit("-", 1)[-1])
            if now - d.stat().st_mtime < max_age_s:
                continue
            os.kill(pid, 0)
        except ProcessLookupError:
            shutil.rmtree(d, ignore_errors=True)
        except (ValueError, OSError):
            continue


def guest_inputs(opts: Options, vmdir: Path) -> tuple[Path, initramfs.Kernel] | None:
    """The initramfs and kernel to boot, or None (logged) if they cannot be had."""
    if shutil.which(QEMU) is None:
        log(f"{QEMU} not found: apt-get install qemu-system-x86")
        return None
    try:
        initrd, kernel = initramfs.build(vmdir)
    except (initramfs.BuildError, OSError) as e:
        log(f"cannot build the guest initramfs: {e}")
        return None
    if not os.access(kernel.image, os.R_OK):
        log(f"{kernel.image} is not readable by this user (Debian makes it 0600); run as root or chmod it")
        return None
    return initrd, kernel


def shared_dirs(opts: Options) -> list[Path]:
    """The host directories the guest mounts writable (created if missing)."""
    rw = [p.resolve() for p in (opts.rw or [opts.build_dir])]
    # The guest mounts fresh tmpfs on TMPFS_DIRS. A checkout under one of them
    # (CI may clone into /tmp) is not seen through the read-only root share:
    # share the whole checkout (its venv, sources, build dir) instead.
    repo = REPO.resolve()
    if any(repo.is_relative_to(d) for d in TMPFS_DIRS):
        rw = [p for p in rw if not p.is_relative_to(repo)] + [repo]
    # Likewise a cwd there must be shared (writable) to exist at all.
    if any(opts.cwd.is_relative_to(d) for d in TMPFS_DIRS):
        if not any(opts.cwd.is_relative_to(p) for p in rw):
            rw.append(opts.cwd)
    for p in rw:
        p.mkdir(parents=True, exist_ok=True)
    return rw


def make_job(opts: Options, vmdir: Path, rw: list[Path]) -> Path:
    """A fresh job directory: the guest's script, environment, shares and output files."""
    jobs = vmdir / "jobs"
    jobs.mkdir(parents=True, exist_ok=True)
    _gc_jobs(jobs)
    jobdir = jobs / f"{time.strftime('%Y%m%d-%H%M%S')}-{os.getpid()}"
    jobdir.mkdir()
    env = child_env(opts, "guest")
    (jobdir / "cmd.sh").write_text(guest_script(opts, env))
    (jobdir / "guest.env").write_text(
        f"ROV_IFACE={shlex.quote(opts.iface)}\nROV_HOST_CACHE={shlex.quote(opts.host_cache)}\n"
    )
    (jobdir / "rw.list").write_text("".join(f"rw{i} {p}\n" for i, p in enumerate(rw)))
    for name in ("stdout", "stderr"):
        (jobdir / name).touch()
    return jobdir


def boot_image(opts: Options, kernel: initramfs.Kernel, vmdir: Path) -> Path:
    """The kernel image to boot: the extracted vmlinux with --pvh (if it can be had), else the bzImage."""
    if opts.pvh:
        try:
            return initramfs.extract_vmlinux(kernel, vmdir) or kernel.image
        except OSError as e:
            log(f"cannot extract vmlinux ({e}), booting the bzImage")
    return kernel.image


@dataclass
class GuestEnd:
    """How the guest ended: the command's exit status (from the job's rc file), a timeout, qemu's own."""

    rc: int | None = None
    timed_out: bool = False
    qemu_rc: int | None = None


def supervise(opts: Options, cmd: list[str], jobdir: Path, vmdir: Path, t0: float) -> GuestEnd:
    """qemu until it stops or the timeout passes, the job's output copied through meanwhile."""
    console_path = jobdir / "console.log"
    tails = [_Tail(jobdir / "stdout", sys.stdout.buffer), _Tail(jobdir / "stderr", sys.stderr.buffer)]
    booted = threading.Event()
    end = GuestEnd()
    proc: subprocess.Popen[bytes] | None = None
    old_handlers = {s: signal.signal(s, _raise_terminated) for s in (signal.SIGTERM, signal.SIGHUP)}
    try:
        with console_path.open("wb") as logf:
            proc = subprocess.Popen(
                cmd,
                stdin=subprocess.DEVNULL,
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                start_new_session=True,
                preexec_fn=_die_with_parent,
            )
            assert proc.stdout is not None
            reader = threading.Thread(
                target=_console_reader, args=(proc.stdout, logf, opts.verbose, booted, t0), daemon=True
            )
            reader.start()
            end.timed_out = pump_until_exit(proc, tails, t0 + opts.timeout_s, opts.timeout_s)
            _kill_group(proc)
            reader.join(5)
        for t in tails:
            t.pump()
        rcfile = jobdir / "rc"
        if rcfile.is_file():
            with contextlib.suppress(ValueError):
                end.rc = int(rcfile.read_text().strip())
    except (KeyboardInterrupt, _TerminatedError):
        log("interrupted, killing the guest")
        end.rc = 130
    finally:
        if proc is not None:
            _kill_group(proc)
            end.qemu_rc = proc.returncode
        for s, h in old_handlers.items():
            signal.signal(s, h)
        with contextlib.suppress(OSError):
            shutil.copyfile(console_path, vmdir / "last-console.log")
    return end


def pump_until_exit(
    proc: subprocess.Popen[bytes], tails: list[_Tail], deadline: float, timeout_s: float
) -> bool:
    """Copies the job's output until qemu exits; True if the deadline passed first."""
    while proc.poll() is None:
        for t in tails:
            t.pump()
        if time.monotonic() > deadline:
            log(f"timeout after {timeout_s:.0f} s, killing the guest")
            return True
        time.sleep(0.05)
    return False


def guest_status(end: GuestEnd, vmdir: Path, jobdir: Path, t0: float) -> int:
    """The exit status of run-on-vcan for how the guest ended (logged)."""
    if end.timed_out:
        return RC_TIMEOUT
    if end.rc is None:
        qemu = "?" if end.qemu_rc is None else end.qemu_rc
        log(f"the guest stopped without an exit status (qemu {qemu}); console: {vmdir / 'last-console.log'}")
        with contextlib.suppress(OSError):
            text = (jobdir / "console.log").read_text(errors="replace")
            sys.stderr.write("".join(text.splitlines(True)[-20:]))
        return RC_GUEST_FAILED
    log(f"command exited with {end.rc}; total {time.monotonic() - t0:.1f} s wall")
    return end.rc


def run_guest(opts: Options) -> int:
    """CMD inside a qemu TCG guest with vcan: boot, supervise, the command's exit status."""
    t0 = time.monotonic()
    vmdir = opts.build_dir / "hil" / "vm"
    inputs = guest_inputs(opts, vmdir)
    if inputs is None:
        return RC_GUEST_FAILED
    initrd, kernel = inputs
    rw = shared_dirs(opts)
    jobdir = make_job(opts, vmdir, rw)
    cmd = qemu_command(opts, boot_image(opts, kernel, vmdir), initrd, jobdir, rw)
    if opts.verbose:
        log("qemu: " + " ".join(shlex.quote(c) for c in cmd))
    log(
        f"booting guest (kernel {kernel.version}, {opts.smp} vCPU TCG, {opts.mem_mb} MiB), "
        f"job {jobdir.relative_to(opts.build_dir) if jobdir.is_relative_to(opts.build_dir) else jobdir}"
    )
    rc = guest_status(supervise(opts, cmd, jobdir, vmdir, t0), vmdir, jobdir, t0)
    if not opts.keep and rc != RC_GUEST_FAILED:
        shutil.rmtree(jobdir, ignore_errors=True)
    return rc


# ---------------------------------------------------------------------------------------------


def choose_mode(opts: Options) -> tuple[str, str]:
    """(direct|guest, why)."""
    if opts.mode in ("direct", "guest"):
        return opts.mode, "requested"
    ok, why = af_can_available()
    if not ok:
        return "guest", why
    ok, why2 = ensure_host_vcan(opts.iface)
    if not ok:
        return "guest", why2
    return "direct", f"{why}, {why2}"


def argument_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="run-on-vcan",
        description="Run CMD where a SocketCAN vcan interface is up: directly if this kernel has "
        "SocketCAN and vcan, otherwise inside a qemu TCG guest with the host's root "
        "file system (read-only) and the build directory (writable).",
        epilog="Environment: RUN_ON_VCAN_MODE, RUN_ON_VCAN_TIMEOUT, RUN_ON_VCAN_SMP, RUN_ON_VCAN_MEM, "
        "RUN_ON_VCAN_KERNEL. Exit status: CMD's, or 124 on timeout, 125 if the guest failed.",
    )
    g = ap.add_mutually_exclusive_group()
    g.add_argument(
        "--direct",
        dest="mode",
        action="store_const",
        const="direct",
        help="run on the host (fails if it has no usable vcan)",
    )
    g.add_argument("--guest", dest="mode", action="store_const", const="guest", help="always boot the guest")
    ap.add_argument("--iface", default=os.environ.get("RUN_ON_VCAN_IFACE_NAME", "vcan0"))
    ap.add_argument("-C", "--cwd", type=Path, default=Path.cwd(), help="working directory (default: cwd)")
    ap.add_argument(
        "--timeout",
        type=float,
        default=float(os.environ.get("RUN_ON_VCAN_TIMEOUT", DEFAULT_TIMEOUT_S)),
        help=f"seconds, boot included (default {DEFAULT_TIMEOUT_S})",
    )
    ap.add_argument(
        "-e",
        "--env",
        action="append",
        default=[],
        metavar="NAME[=VALUE]",
        help="pass NAME (from our environment) or set NAME=VALUE for the command",
    )
    ap.add_argument(
        "--rw",
        action="append",
        type=Path,
        default=[],
        metavar="DIR",
        help="guest: share DIR writable at the same path (default: the build dir)",
    )
    ap.add_argument("--build-dir", type=Path, default=REPO / "build")
    ap.add_argument(
        "--mem",
        type=int,
        default=int(os.environ.get("RUN_ON_VCAN_MEM", DEFAULT_MEM_MB)),
        help="guest memory, MiB",
    )
    ap.add_argument(
        "--smp",
        type=int,
        default=int(os.environ.get("RUN_ON_VCAN_SMP", DEFAULT_SMP)),
        help="guest vCPUs (>1: multi-threaded TCG)",
    )
    ap.add_argument(
        "--host-cache",
        default="loose",
        choices=("none", "loose", "mmap"),
        help="9p cache mode of the read-only host root in the guest",
    )
    ap.add_argument(
        "--machine",
        default=os.environ.get("RUN_ON_VCAN_MACHINE", "pc"),
        choices=("pc", "qboot"),
        help="qemu machine / firmware",
    )
    ap.add_argument(
        "--tcg-thread",
        default=os.environ.get("RUN_ON_VCAN_TCG_THREAD", "multi"),
        choices=("multi", "single"),
        help="TCG: one host thread per vCPU, or one for all",
    )
    ap.add_argument(
        "--no-pvh",
        dest="pvh",
        action="store_false",
        help="boot the compressed bzImage instead of the extracted vmlinux",
    )
    ap.add_argument("-v", "--verbose", action="store_true", help="show the guest console")
    ap.add_argument("--keep", action="store_true", help="keep the job directory")
    ap.add_argument("cmd", nargs=argparse.REMAINDER, help="-- CMD ARGS...")
    return ap


def parse_args(argv: list[str]) -> Options:
    ap = argument_parser()
    a = ap.parse_args(argv)
    cmd = list(a.cmd)
    if cmd and cmd[0] == "--":
        cmd = cmd[1:]
    if not cmd:
        ap.error("no command given (run-on-vcan [options] -- CMD ARGS...)")
    env: dict[str, str] = {}
    for item in a.env:
        name, eq, value = item.partition("=")
        if eq:
            env[name] = value
        elif name in os.environ:
            env[name] = os.environ[name]
    mode = a.mode or os.environ.get("RUN_ON_VCAN_MODE", "auto")
    if mode not in ("auto", "direct", "guest"):
        ap.error(f"RUN_ON_VCAN_MODE={mode!r}: expected auto, direct or guest")
    return Options(
        cmd=cmd,
        mode=mode,
        iface=a.iface,
        cwd=a.cwd.resolve(),
        timeout_s=a.timeout,
        env=env,
        rw=list(a.rw),
        build_dir=a.build_dir.resolve(),
        mem_mb=a.mem,
        smp=a.smp,
        verbose=a.verbose,
        keep=a.keep,
        host_cache=a.host_cache,
        machine=a.machine,
        pvh=a.pvh,
        tcg_thread=a.tcg_thread,
    )


def main(argv: list[str] | None = None) -> int:
    opts = parse_args(sys.argv[1:] if argv is None else argv)
    mode, why = choose_mode(opts)
    log(f"{mode} path ({why})")
    if mode == "direct":
        if opts.mode == "direct":
            ok, why = af_can_available()
            if ok:
                ok, why = ensure_host_vcan(opts.iface)
            if not ok:
                log(f"--direct impossible: {why}")
                return RC_GUEST_FAILED
        return run_direct(opts)
    return run_guest(opts)


if __name__ == "__main__":
    sys.exit(main())
