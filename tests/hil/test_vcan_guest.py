"""run-on-vcan: fast unit tests of the launcher and initramfs builder; one `hil` run: CAN frames on vcan0."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from hil.vm import guestjob, initramfs, launcher
from hil.vm.guestjob import RUN_ON_VCAN

REPO = Path(__file__).resolve().parent.parent.parent
BUILD = REPO / "build"
ARM_SMOKE = BUILD / "arm" / "hil" / "vm" / "cansmoke"
NATIVE_SMOKE = BUILD / "native" / "hil" / "vm" / "cansmoke"
EXIT_CODE = 7  # the smoke run exits with this on success, to prove the status comes back


# ----------------------------------------------------------------------------------------- fast

DEP_TEXT = """\
kernel/net/can/can.ko:
kernel/net/can/can-raw.ko: kernel/net/can/can.ko
kernel/drivers/net/can/dev/can-dev.ko:
kernel/drivers/net/can/vcan.ko.xz: kernel/drivers/net/can/dev/can-dev.ko
kernel/fs/netfs/netfs.ko:
kernel/fs/fscache/fscache.ko: kernel/fs/netfs/netfs.ko
kernel/fs/9p/9p.ko: kernel/net/9p/9pnet.ko kernel/fs/fscache/fscache.ko kernel/fs/netfs/netfs.ko
kernel/net/9p/9pnet.ko:
"""


def test_resolve_modules_orders_dependencies_first() -> None:
    dep = initramfs.parse_modules_dep(DEP_TEXT)
    order = initramfs.resolve_modules(dep, ("can_raw", "vcan", "9p"), builtin=set())
    names = [initramfs._modname(p) for p in order]
    assert names.index("can") < names.index("can_raw")
    assert names.index("can_dev") < names.index("vcan")
    assert names.index("netfs") < names.index("fscache") < names.index("9p")
    assert names.index("9pnet") < names.index("9p")
    assert len(names) == len(set(names))


def test_resolve_modules_skips_builtin_and_rejects_unknown() -> None:
    dep = initramfs.parse_modules_dep(DEP_TEXT)
    order = initramfs.resolve_modules(dep, ("can_raw",), builtin={"can"})
    assert order == ["kernel/net/can/can-raw.ko"]
    with pytest.raises(initramfs.BuildError):
        initramfs.resolve_modules(dep, ("nosuchmod",), builtin=set())


def test_cpio_is_readable_by_cpio(tmp_path: Path) -> None:
    if shutil.which("cpio") is None:
        pytest.skip("no cpio tool")
    cp = initramfs.Cpio()
    cp.dir("etc")
    cp.file("etc/hello", b"hello\n")
    cp.symlink("etc/link", "hello")
    archive = tmp_path / "a.cpio"
    archive.write_bytes(cp.finish())
    listing = subprocess.run(
        ["cpio", "-it"], stdin=archive.open("rb"), capture_output=True, text=True, check=True
    ).stdout.split()
    assert listing == ["etc", "etc/hello", "etc/link"]


def test_guest_script_quotes_and_sets_exact_environment(tmp_path: Path) -> None:
    weird = "a b'c\"$HOME;\n`x`"
    opts = launcher.Options(
        cmd=[
            sys.executable,
            "-c",
            "import os, sys; print(repr(sys.argv[1])); print(os.getcwd());print(sorted(os.environ))",
            weird,
        ],
        cwd=tmp_path,
    )
    env = {"PATH": os.environ["PATH"], "LC_ALL": "C.UTF-8", "X_WEIRD": weird}  # C.UTF-8: no coercion
    r = subprocess.run(
        ["/bin/sh", "-c", launcher.guest_script(opts, env)], capture_output=True, text=True, check=True
    )
    argv1, cwd, names = r.stdout.splitlines()
    assert argv1 == repr(weird)
    assert Path(cwd) == tmp_path
    assert names == repr(["LC_ALL", "PATH", "X_WEIRD"])


def test_child_env_has_venv_and_mode(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("HIL_SEED", "3")
    monkeypatch.setenv("UNRELATED_SECRET", "x")
    env = launcher.child_env(launcher.Options(cmd=["true"], env={"EXTRA": "1"}), "guest")
    assert env["RUN_ON_VCAN"] == "guest" and env["RUN_ON_VCAN_IFACE"] == "vcan0"
    assert env["HIL_SEED"] == "3" and env["EXTRA"] == "1" and "UNRELATED_SECRET" not in env
    if (REPO / ".venv" / "bin").is_dir():
        assert str(REPO / ".venv" / "bin") in env["PATH"].split(":")
    assert env["TMPDIR"] == "/tmp"


def test_auto_mode_picks_direct_when_host_has_vcan(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(launcher, "af_can_available", lambda: (True, "ok"))
    monkeypatch.setattr(launcher, "ensure_host_vcan", lambda iface: (True, f"{iface} up"))
    assert launcher.choose_mode(launcher.Options(cmd=["true"]))[0] == "direct"
    monkeypatch.setattr(launcher, "af_can_available", lambda: (False, "EAFNOSUPPORT"))
    assert launcher.choose_mode(launcher.Options(cmd=["true"]))[0] == "guest"
    assert launcher.choose_mode(launcher.Options(cmd=["true"], mode="direct"))[0] == "direct"


def test_direct_path_status_cwd_env_and_timeout(tmp_path: Path) -> None:
    script = "import os, sys; open('seen', 'w').write(os.environ['RUN_ON_VCAN']); sys.exit(5)"
    opts = launcher.Options(cmd=[sys.executable, "-c", script], cwd=tmp_path, timeout_s=60)
    assert launcher.run_direct(opts) == 5
    assert (tmp_path / "seen").read_text() == "direct"
    t0 = time.monotonic()
    slow = launcher.Options(cmd=["sleep", "30"], cwd=tmp_path, timeout_s=0.5)
    assert launcher.run_direct(slow) == launcher.RC_TIMEOUT
    assert time.monotonic() - t0 < 10


def test_real_kernel_modules_resolve() -> None:
    try:
        kernel = initramfs.pick_kernel()
    except initramfs.BuildError as e:
        pytest.skip(str(e))
    dep = initramfs.parse_modules_dep((kernel.moddir / "modules.dep").read_text())
    order = initramfs.resolve_modules(dep, initramfs.WANTED_MODULES, initramfs._builtin_names(kernel.moddir))
    for p in order:
        assert (kernel.moddir / p).is_file()


# ------------------------------------------------------------------------------------------ hil


def _bench_us(cmd: list[str]) -> float | None:
    """us per iteration printed by `cansmoke --bench`, run here on the host (None if it cannot run)."""
    try:
        out = subprocess.run(cmd, capture_output=True, text=True, timeout=60, check=False).stdout
    except (OSError, subprocess.TimeoutExpired):
        return None
    m = re.search(r"([0-9.]+) us/iter", out)
    return float(m.group(1)) if m else None


@pytest.fixture(scope="module")
def smoke(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """One run-on-vcan invocation (one guest boot at most) doing every check; its parsed result."""
    mk = subprocess.run(
        [
            "make",
            "--no-print-directory",
            "-s",
            str(ARM_SMOKE.relative_to(REPO)),
            str(NATIVE_SMOKE.relative_to(REPO)),
        ],
        cwd=REPO,
        capture_output=True,
        text=True,
        check=False,
    )
    assert mk.returncode == 0, f"building cansmoke failed:\n{mk.stdout}\n{mk.stderr}"
    out_json = BUILD / "hil" / "vm" / "smoke-result.json"
    out_json.unlink(missing_ok=True)
    # Run from a directory under /tmp: the guest has its own tmpfs there, so run-on-vcan must
    # share the cwd by itself; the result written there must come back.
    cwd = tmp_path_factory.mktemp("vcan-smoke")
    job = ["-m", "hil.vm.smoke_guest", "--arm", str(ARM_SMOKE), "--native", str(NATIVE_SMOKE)]
    job += ["--out", str(out_json), "--out", "smoke-result.json", "--exit-code", str(EXIT_CODE)]
    t0 = time.monotonic()
    timeout = os.environ.get("HIL_VM_SMOKE_TIMEOUT", "300")
    res, r = guestjob.run_json(job, "SMOKE-JSON: ", timeout, cwd=cwd, options=("-e", f"PYTHONPATH={REPO}"))
    wall = time.monotonic() - t0
    res["rc"] = r.returncode
    res["wall_s"] = round(wall, 2)
    res["out_json_exists"] = out_json.is_file()
    res["tmp_json_exists"] = (cwd / "smoke-result.json").is_file()
    res["expected_cwd"] = str(cwd)
    for ln in r.stderr.splitlines():
        if "guest booted in" in ln:
            res["boot_line"] = ln
    host_bench = {
        "host_native_us": _bench_us([str(NATIVE_SMOKE), "--bench", "2000000"]),
        "host_qemu_arm_us": _bench_us(["qemu-arm-static", str(ARM_SMOKE), "--bench", "200000"]),
    }
    timings = {
        "mode": res["mode"],
        "total_wall_s": res["wall_s"],
        "boot": res.get("boot_line"),
        "bench_us_per_iter": {
            **host_bench,
            "vcan_side_native_us": res["bench"]["native_us"],
            "vcan_side_qemu_arm_us": res["bench"]["qemu_arm_us"],
        },
        "python_can_import_s": res["python_can"].get("import_s"),
        "arm_c_wall_s": res["arm_c"]["wall_s"],
        "native_c_wall_s": res["native_c"]["wall_s"],
    }
    (BUILD / "hil" / "vm" / "smoke-timings.json").write_text(json.dumps(timings, indent=1))
    print("\nrun-on-vcan smoke timings:", json.dumps(timings, indent=1))
    return res


@pytest.mark.hil
def test_exit_status_propagates(smoke: dict[str, Any]) -> None:
    assert smoke["rc"] == EXIT_CODE, smoke


@pytest.mark.hil
def test_arm_c_frame_round_trip_under_qemu_arm(smoke: dict[str, Any]) -> None:
    arm = smoke["arm_c"]
    assert arm["rc"] == 0, arm
    assert f"cansmoke: OK {smoke['iface']} 123#DEADBEEF01020304" in arm["out"]


@pytest.mark.hil
def test_native_c_frame_round_trip(smoke: dict[str, Any]) -> None:
    assert smoke["native_c"]["rc"] == 0, smoke["native_c"]


@pytest.mark.hil
def test_python_can_frame_round_trip(smoke: dict[str, Any]) -> None:
    pc = smoke["python_can"]
    assert pc.get("ok"), pc
    assert pc["received"] == "321#cafe0042"


@pytest.mark.hil
def test_same_cwd_venv_and_writable_build_and_tmp_dirs(smoke: dict[str, Any]) -> None:
    assert smoke["cwd"] == smoke["expected_cwd"]
    assert smoke["tmp_json_exists"], smoke["wrote"]
    assert smoke["path_has_venv"]
    assert smoke["out_json_exists"], smoke["wrote"]


@pytest.mark.hil
def test_loop_timings_reported(smoke: dict[str, Any]) -> None:
    b = smoke["bench"]
    assert b["native_us"] is not None and b["qemu_arm_us"] is not None, b
    assert b["qemu_arm_us"] > b["native_us"] > 0


@pytest.mark.hil
def test_direct_path_inside_the_guest_creates_vcan1(smoke: dict[str, Any]) -> None:
    """The guest's kernel has SocketCAN: a nested run-on-vcan takes the direct path and creates vcan1."""
    if smoke["mode"] != "guest":
        pytest.skip("the host ran the smoke directly")
    n = smoke["nested_direct"]
    assert n["rc"] == 0, n
    assert "direct path" in n["err"] and n["vcan1_exists"], n
    assert "cansmoke: OK vcan1" in n["out"], n


@pytest.mark.hil
def test_guest_timeout_kills_qemu(tmp_path: Path) -> None:
    """A command that outlives --timeout: status 124, quickly, and no qemu left behind."""
    t0 = time.monotonic()
    r = subprocess.run(
        [str(RUN_ON_VCAN), "--guest", "--timeout", "8", "--", "sleep", "300"],
        cwd=REPO,
        capture_output=True,
        text=True,
        check=False,
        timeout=120,
    )
    assert r.returncode == launcher.RC_TIMEOUT, r.stderr
    assert time.monotonic() - t0 < 40
    m = re.search(r"job (\S+)", r.stderr)
    assert m, r.stderr
    job = m.group(1)
    left = []
    for p in Path("/proc").iterdir():
        if p.name.isdigit():
            try:
                if job in (p / "cmdline").read_bytes().decode(errors="replace"):
                    left.append(p.name)
            except OSError:
                continue
    assert not left, f"qemu still running: {left}"
