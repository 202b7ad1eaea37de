"""Runs the ARM firmware on an armhf kernel (qemu-system-arm -M virt) or the same job on the x86 guest."""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))
from hil.vm import initramfs  # noqa: E402

HERE = Path(__file__).resolve().parent
PARTS = REPO / "build" / "hil" / "armvm" / "parts"  # tools/setup.sh --armvm puts the armhf parts here
SETUP_HINT = "bash tools/setup.sh --armvm"
EDS = REPO / "drives" / "ovf-drive.eds"
QEMU_SYSTEM_ARM = "qemu-system-arm"
# The guest's kernel modules: AF_CAN sockets and the virtual bus (dependencies from modules.dep).
WANTED_MODULES = ("can", "can_raw", "vcan")
MARK = "ARMVM-"
STOP_LINE = (
    r"ovf-fw: stopping \((\w+)\), (\d+) cycles, (\d+) overruns, faults (0x[0-9a-f]+) \(first ([^,\s]+)"
)
FW_FAULT_CAN_BUS = 1 << 2  # firmware/faults.h
BUSOFF_AFTER_S = 3.0  # the drill's error frame, wall seconds after all drives went operational
CLOCKSOURCE = "/sys/devices/system/clocksource/clocksource0/current_clocksource"


class SetupError(RuntimeError):
    """A part is missing: the message says what to run."""


@dataclass(frozen=True)
class Workload:
    """What both paths run: the same rate, dilation and duration."""

    rate_hz: int
    dilation: float
    seconds: float
    bench_iters: int
    drill_seconds: float


def fw_conf(iface: str, w: Workload, eds: str, tmp: str) -> str:
    """The firmware's configuration for the run: IDLE after the boot-up, the drives from eds."""
    return (
        f"rate_hz = {w.rate_hz}\ntime_dilation = {w.dilation}\ncan_interface = {iface}\n"
        f"traj_path = {tmp}/none.bin\nlog_dir = {tmp}/runs\nvision_udp_port = 15005\n"
        "vision_bind_address = 127.0.0.1\n"
        # Both paths are emulated on a shared host: a late wake-up is measured, not a fault.
        "tpdo_max_missed_cycles = 20\noverrun_max_consecutive = 200\n"
        f"joint1_dcf = {eds}\njoint2_dcf = {eds}\njoint3_dcf = {eds}\n"
        "joint1_vendor_id = 0x004F5646\njoint2_product_code = 0x402\njoint3_device_type = 0x00020192\n"
    )


def job_script(cansmoke: str, drives: str, firmware: str, conf: str, eds: str, tmp: str, w: Workload) -> str:
    """The job both guests run (sh): CAN round trip, RK4 bench, the firmware against the drives, the drill."""
    return (
        "set -u\n"
        f"echo {MARK}CLOCKSOURCE: $(cat {CLOCKSOURCE})\n"
        f"mkdir -p {tmp}/runs\n"
        f'echo "{MARK}STEP: cansmoke $(cut -d" " -f1 /proc/uptime)"\n'
        f"{cansmoke} vcan0 || exit 3\n"
        f'echo "{MARK}STEP: bench $(cut -d" " -f1 /proc/uptime)"\n'
        f"{cansmoke} --bench {w.bench_iters} || exit 4\n"
        f'echo "{MARK}STEP: firmware $(cut -d" " -f1 /proc/uptime) load $(cat /proc/loadavg)"\n'
        f"{drives} vcan0 {conf} {eds} {w.seconds} -- {firmware}\n"
        "rc=$?\n"
        # The bus-off drill: a controller error frame the firmware must answer with FW_FAULT_CAN_BUS.
        f'echo "{MARK}STEP: drill $(cut -d" " -f1 /proc/uptime)"\n'
        f"{drives} vcan0 {conf} {eds} {w.drill_seconds} --busoff-after {BUSOFF_AFTER_S} -- {firmware}\n"
        f'echo "{MARK}STEP: done $(cut -d" " -f1 /proc/uptime) load $(cat /proc/loadavg)"\n'
        "exit $rc\n"
    )


def _kernel() -> initramfs.Kernel:
    boot = PARTS / "kernel" / "boot"
    images = sorted(boot.glob("vmlinuz-*-armmp")) if boot.is_dir() else []
    if not images:
        raise SetupError(f"no armhf kernel in {boot}: run `{SETUP_HINT}`")
    version = images[-1].name.removeprefix("vmlinuz-")
    moddir = PARTS / "kernel" / "lib" / "modules" / version
    if not (moddir / "modules.dep").is_file():
        raise SetupError(f"{moddir}/modules.dep missing: run `{SETUP_HINT}`")
    return initramfs.Kernel(version, images[-1], moddir)


def _busybox() -> Path:
    bb = PARTS / "busybox" / "bin" / "busybox"
    if not bb.is_file():
        raise SetupError(f"no armhf busybox at {bb}: run `{SETUP_HINT}`")
    return bb


def build_arm_initramfs(out: Path, w: Workload) -> tuple[Path, initramfs.Kernel]:
    """out/initramfs-arm.cpio: busybox, the CAN modules, init.sh, the static ARM programs, the job."""
    kernel, busybox = _kernel(), _busybox()
    progs = {
        "ovf-fw": REPO / "build" / "arm" / "firmware" / "ovf-fw",
        "armvm-drives": REPO / "build" / "arm" / "hil" / "armvm" / "armvm-drives",
        "cansmoke": REPO / "build" / "arm" / "hil" / "vm" / "cansmoke",
    }
    for name, p in progs.items():
        if not p.is_file():
            raise SetupError(f"{p} missing ({name}): run `make hil-armvm`, it builds it")
    dep = initramfs.parse_modules_dep((kernel.moddir / "modules.dep").read_text())
    modules = initramfs.resolve_modules(dep, WANTED_MODULES, initramfs._builtin_names(kernel.moddir))
    cp = initramfs.Cpio()
    for d in ("bin", "sbin", "usr", "usr/bin", "usr/sbin", "dev", "proc", "sys", "tmp", "etc", "lib"):
        cp.dir(d)
    cp.dir("lib/modules")
    cp.dir("armvm")
    cp.chardev("dev/console", 5, 1)
    cp.chardev("dev/null", 1, 3, 0o666)
    cp.file("bin/busybox", busybox.read_bytes(), 0o755)
    cp.symlink("bin/sh", "busybox")
    cp.file("init", (HERE / "init.sh").read_bytes(), 0o755)
    names = []
    for rel in modules:
        name = initramfs._modname(rel) + ".ko"
        names.append(name)
        cp.file(f"lib/modules/{name}", initramfs._read_module(kernel.moddir / rel))
    cp.file("etc/modules.load", ("\n".join(names) + "\n").encode())
    for name, p in progs.items():
        cp.file(f"armvm/{name}", p.read_bytes(), 0o755)
    cp.file("armvm/ovf-drive.eds", EDS.read_bytes())
    cp.file("armvm/ovf-fw.conf", fw_conf("vcan0", w, "/armvm/ovf-drive.eds", "/tmp/armvm").encode())
    job = job_script(
        "./cansmoke",
        "./armvm-drives",
        "./ovf-fw",
        "/armvm/ovf-fw.conf",
        "/armvm/ovf-drive.eds",
        "/tmp/armvm",
        w,
    )
    cp.file("armvm/job.sh", job.encode(), 0o755)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "initramfs-arm.cpio"
    path.write_bytes(cp.finish())
    return path, kernel


def parse_console(text: str) -> dict[str, Any]:
    """The facts the job printed: boot, cansmoke, the bench, the drives' JSON, the firmware's stop line."""
    res: dict[str, Any] = {}
    m = re.search(r"ARMVM-BOOTED: ([0-9.]+) (\S+) (\S+)", text)
    if m:
        res["guest_uptime_at_boot_s"] = float(m.group(1))
        res["kernel"], res["machine"] = m.group(2), m.group(3)
    m = re.search(r"run-on-vcan-guest: booted in ([0-9.]+) s \(kernel (\S+)", text)
    if m:
        res["guest_uptime_at_boot_s"], res["kernel"] = float(m.group(1)), m.group(2)
    m = re.search(r"cansmoke: OK \S+ .* round trip ([0-9]+) us", text)
    res["cansmoke_ok"] = m is not None
    if m:
        res["cansmoke_roundtrip_us"] = int(m.group(1))
    m = re.search(r"cansmoke: bench \d+ iterations ([0-9.]+) us/iter", text)
    if m:
        res["rk4_us_per_iter"] = float(m.group(1))
    run, _, drill = text.partition(f"{MARK}STEP: drill")
    for key, part in (("", run), ("drill_", drill)):
        m = re.search(STOP_LINE, part)
        if m:
            res[key + "fw_stop"] = {
                "why": m.group(1),
                "cycles": int(m.group(2)),
                "overruns": int(m.group(3)),
                "faults": m.group(4),
                "first_fault": m.group(5),
            }
        for line in part.splitlines():
            if "ARMVM-JSON: " in line:
                res[key + "drives"] = json.loads(line.split("ARMVM-JSON: ", 1)[1])
        res[key + "can_error_frames_unavailable"] = "CAN error frames unavailable" in part
    for line in text.splitlines():
        if line.startswith("ARMVM-STEP: "):
            res.setdefault("steps", []).append(line.removeprefix("ARMVM-STEP: ").strip())
        elif line.startswith("ARMVM-CLOCKSOURCE: "):
            res["guest_clocksource"] = line.split(": ", 1)[1].strip()
        elif line.startswith("ARMVM-FATAL: "):
            res["fatal"] = line.removeprefix("ARMVM-FATAL: ")
    m = re.search(r"ARMVM-RC: (\d+)", text)
    if m:
        res["job_rc"] = int(m.group(1))
    return res


def _tree_cpu_s(root: int) -> float:
    """Host CPU time (user + system) of process root and all its descendants now, s."""
    parent: dict[int, int] = {}
    cpu: dict[int, float] = {}
    tick = os.sysconf("SC_CLK_TCK")
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            text = (d / "stat").read_text()
        except OSError:
            continue
        f = text[text.rindex(")") + 2 :].split()
        parent[int(d.name)] = int(f[1])
        cpu[int(d.name)] = (int(f[11]) + int(f[12])) / tick
    total, todo = 0.0, [root]
    while todo:
        pid = todo.pop()
        total += cpu.get(pid, 0.0)
        todo.extend(c for c, pp in parent.items() if pp == pid)
    return total


def _children_cpu_s() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def _launch(
    cmd: list[str], console: Path, timeout_s: float, tag: str
) -> tuple[str, dict[str, list[float]], int]:
    """Runs cmd (a guest), copies its output to console and, for the marker lines, to stderr.

    Returns the output, {mark: [wall s since start, host CPU s of the guest's processes]} at the
    boot line and at each job step, and the exit status (-9 after the timeout)."""
    t0, cpu0 = time.monotonic(), _children_cpu_s()
    marks: dict[str, list[float]] = {}
    lines: list[str] = []
    with (
        console.open("w") as log,
        subprocess.Popen(
            cmd,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            errors="replace",
        ) as proc,
    ):
        assert proc.stdout is not None
        for line in proc.stdout:
            log.write(line)
            log.flush()
            lines.append(line)
            key = None
            if line.startswith("ARMVM-BOOTED") or "run-on-vcan: guest booted in" in line:
                key = "booted"
            elif line.startswith("ARMVM-STEP: "):
                key = "step " + line.split()[1]
            if key and key not in marks:
                marks[key] = [round(time.monotonic() - t0, 2), round(_tree_cpu_s(proc.pid), 2)]
            if key or "ARMVM-" in line or "ovf-fw:" in line or "cansmoke:" in line:
                print(f"[{tag}] {line.rstrip()[:300]}", file=sys.stderr, flush=True)
            if time.monotonic() - t0 > timeout_s:
                proc.kill()
                break
        rc = proc.wait()
    marks["end"] = [round(time.monotonic() - t0, 2), round(_children_cpu_s() - cpu0, 2)]
    return "".join(lines), marks, rc


def _costs(res: dict[str, Any], marks: dict[str, list[float]]) -> None:
    """Wall and host CPU of the boot and of the firmware run (per SYNC: firmware, drives, kernel, qemu)."""
    res["marks_wall_cpu_s"] = marks
    if "booted" in marks:
        res["boot_wall_s"], res["boot_host_cpu_s"] = marks["booted"]
    bench, fw, done = marks.get("step bench"), marks.get("step firmware"), marks.get("step done")
    if bench and fw:
        res["bench_host_cpu_s"] = round(fw[1] - bench[1], 2)
    syncs = (res.get("drives") or {}).get("syncs", 0)
    if fw and done and syncs:
        res["run_host_cpu_s"] = round(done[1] - fw[1], 2)
        res["host_cpu_ms_per_sync"] = round((done[1] - fw[1]) * 1e3 / syncs, 3)
        res["host_cpu_share_during_run"] = round((done[1] - fw[1]) / (done[0] - fw[0]), 3)
    up = {s.split()[0]: float(s.split()[1]) for s in res.get("steps", []) if len(s.split()) > 1}
    if fw and done and "firmware" in up and "done" in up:
        # The guest's clock against the host's over the run: < 1 when the guest loses time.
        res["guest_clock_per_host_s"] = round((up["done"] - up["firmware"]) / (done[0] - fw[0]), 3)
    res["total_wall_s"], res["total_host_cpu_s"] = marks["end"]


def run_arm(out: Path, w: Workload, timeout_s: float) -> dict[str, Any]:
    qemu = shutil.which(QEMU_SYSTEM_ARM)
    if qemu is None:
        raise SetupError(f"{QEMU_SYSTEM_ARM} not installed: run `{SETUP_HINT}`")
    cpio, kernel = build_arm_initramfs(out, w)
    cmd = [
        qemu,
        *("-M", "virt", "-cpu", "cortex-a15", "-smp", "1", "-m", "256"),
        *("-nodefaults", "-nographic", "-no-reboot", "-serial", "stdio", "-monitor", "none"),
        *("-kernel", str(kernel.image), "-initrd", str(cpio)),
        *("-append", "console=ttyAMA0 panic=-1 quiet loglevel=3"),
    ]
    text, marks, rc = _launch(cmd, out / "console-arm.log", timeout_s, "arm")
    res = parse_console(text)
    res.update(path="qemu-system-arm -M virt -cpu cortex-a15, armhf kernel", qemu_rc=rc)
    res["initramfs_bytes"] = cpio.stat().st_size
    _costs(res, marks)
    return res


def run_x86(out: Path, w: Workload, timeout_s: float) -> dict[str, Any]:
    qemu_arm = shutil.which("qemu-arm-static") or "qemu-arm-static"
    build = REPO / "build"
    cansmoke = f"{qemu_arm} {build}/arm/hil/vm/cansmoke"
    drives = str(build / "native" / "hil" / "armvm" / "armvm-drives")
    fw = f"{qemu_arm} {build}/arm/firmware/ovf-fw"
    out.mkdir(parents=True, exist_ok=True)
    conf = out / "ovf-fw-x86.conf"
    conf.write_text(fw_conf("vcan0", w, str(EDS), "/tmp/armvm"))
    job = out / "job-x86.sh"
    job.write_text(job_script(cansmoke, drives, fw, str(conf), str(EDS), "/tmp/armvm", w))
    launcher = REPO / "hil" / "vm" / "run-on-vcan"
    cmd = [sys.executable, str(launcher), "--guest", "--timeout", str(timeout_s), "--", "sh", str(job)]
    text, marks, rc = _launch(cmd, out / "console-x86.log", timeout_s + 60.0, "x86")
    res = parse_console(text)
    res.update(path="qemu-arm (user mode) in the x86 run-on-vcan guest", run_on_vcan_rc=rc)
    _costs(res, marks)
    return res


def verdict(res: dict[str, Any], arm_kernel: bool) -> list[str]:
    """What is wrong with a run ([] = it proved the exchange and, on an ARM kernel, the drill)."""
    bad = []
    drill = res.get("drill_fw_stop") or {}
    res["drill_busoff_detected"] = bool(int(drill.get("faults", "0x0"), 16) & FW_FAULT_CAN_BUS)
    # On the ARM kernel the firmware must latch the bus-off; under qemu-user it cannot (reported).
    if arm_kernel and not res["drill_busoff_detected"]:
        bad.append("bus-off drill: the firmware did not latch FW_FAULT_CAN_BUS")
    if not (res.get("drill_drives") or {}).get("ok"):
        bad.append("bus-off drill: no exchange, no error frame sent or no clean stop")
    if not res.get("cansmoke_ok"):
        bad.append("cansmoke round trip missing")
    d = res.get("drives")
    if not isinstance(d, dict):
        bad.append("no ARMVM-JSON line from the drives")
    elif not d.get("ok"):
        bad.append("the drives saw no complete SYNC/RPDO/TPDO exchange or the firmware did not stop cleanly")
    if res.get("fatal"):
        bad.append(f"guest: {res['fatal']}")
    return bad


def degraded(res: dict[str, Any]) -> list[str]:
    """What the host's load did to a run that still proved the exchange (reported, not failed)."""
    out = []
    stop = res.get("fw_stop") or {}
    if stop.get("overruns"):
        out.append(f"{stop['overruns']} firmware overruns in {stop.get('cycles')} cycles")
    if stop.get("first_fault") not in (None, "signal"):
        out.append(f"firmware latched {stop['first_fault']} (faults {stop.get('faults')})")
    d = res.get("drives") or {}
    gap = (d.get("sync_interval_periods") or {}).get("max", 0.0)
    if gap > 2.0:
        out.append(f"longest SYNC gap {gap:.1f} periods")
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("path", choices=("arm", "x86"), help="arm: qemu-system-arm guest; x86: today's path")
    ap.add_argument("--out", type=Path, default=REPO / "build" / "hil" / "armvm")
    ap.add_argument("--rate", type=int, default=500, help="firmware rate_hz")
    ap.add_argument("--dilation", type=float, default=20.0, help="firmware time_dilation")
    ap.add_argument("--seconds", type=float, default=60.0, help="wall seconds the firmware runs")
    ap.add_argument("--bench", type=int, default=200000, help="RK4 iterations of the cansmoke bench")
    ap.add_argument("--drill-seconds", type=float, default=30.0, help="wall seconds of the bus-off drill")
    ap.add_argument("--timeout", type=float, default=30 * 60.0, help="wall seconds for the whole boot")
    a = ap.parse_args(argv)
    w = Workload(a.rate, a.dilation, a.seconds, a.bench, a.drill_seconds)
    load0 = os.getloadavg()
    try:
        res = run_arm(a.out, w, a.timeout) if a.path == "arm" else run_x86(a.out, w, a.timeout)
    except SetupError as e:
        print(f"armvm: {e}", file=sys.stderr)
        return 2
    res["workload"] = w.__dict__
    res["host_load_before"], res["host_load_after"] = load0, os.getloadavg()
    res["problems"] = verdict(res, a.path == "arm")
    res["degraded"] = degraded(res)
    path = a.out / f"result-{a.path}.json"
    path.write_text(json.dumps(res, indent=1))
    print(json.dumps(res, indent=1))
    print(f"armvm: {path}: {'OK' if not res['problems'] else 'FAILED: ' + '; '.join(res['problems'])}")
    if res["degraded"]:
        print(f"armvm: degraded by the host's load: {'; '.join(res['degraded'])}")
    return 0 if not res["problems"] else 1


if __name__ == "__main__":
    sys.exit(main())
