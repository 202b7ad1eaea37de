"""bench-fw: cost of one firmware control cycle without I/O: native time, callgrind, qemu-arm insn count."""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

TARGET_INSNS = 10000
_TIME = re.compile(r"best ([0-9.]+) us/cycle")
_TB_INSN = re.compile(r"^0x([0-9a-f]+):")
_TRACE = re.compile(r"^Trace \d+: \S+ \[[0-9a-f]+/([0-9a-f]+)/[0-9a-f]+/[0-9a-f]+\] ?(\S*)")


def native_time(binary: str, cycles: int) -> float:
    out = subprocess.run([binary, str(cycles), "20"], check=True, capture_output=True, text=True).stdout
    m = _TIME.search(out)
    if not m:
        raise SystemExit(f"bench-fw: unexpected output from {binary}: {out!r}")
    return float(m.group(1))


def callgrind_insns(binary: str, cycles: int) -> float | None:
    if not shutil.which("valgrind"):
        return None
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "callgrind.out"
        subprocess.run(
            [
                "valgrind",
                "--tool=callgrind",
                "--toggle-collect=replay",
                f"--callgrind-out-file={out}",
                binary,
                str(cycles),
                "0",
            ],
            check=True,
            capture_output=True,
            text=True,
        )
        for line in out.read_text().splitlines():
            if line.startswith("summary:"):
                return int(line.split()[1]) / cycles
    return None


def _entry_pc(binary: str, symbol: str) -> int | None:
    """Address of symbol in the ARM binary (Thumb bit cleared), from nm."""
    nm = shutil.which("arm-linux-gnueabihf-nm") or shutil.which("nm")
    if not nm:
        return None
    out = subprocess.run([nm, binary], check=True, capture_output=True, text=True).stdout
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[2] == symbol:
            return int(parts[0], 16) & ~1
    return None


def qemu_insns(qemu: str, binary: str, cycles: int) -> tuple[float, int] | None:
    """Guest instructions executed inside replay() (mean per cycle) and the largest single
    fw_core_step: qemu's translation log gives each block's size, -d exec,nochain every block run."""
    if not shutil.which(qemu):
        return None
    step_pc = _entry_pc(binary, "fw_core_step")
    proc = subprocess.Popen(
        [qemu, "-d", "in_asm,exec,nochain", binary, str(cycles), "0"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        bufsize=1 << 20,
    )
    assert proc.stderr is not None
    tb_size: dict[int, int] = {}
    cur_pc = -1
    counting = False
    done = False
    total = 0
    per_step: list[int] = []
    for line in proc.stderr:
        if line.startswith("IN:"):
            cur_pc = -1
            continue
        m = _TB_INSN.match(line)
        if m:
            pc = int(m.group(1), 16)
            if cur_pc < 0:
                cur_pc = pc
                tb_size[cur_pc] = 0
            tb_size[cur_pc] += 1
            continue
        t = _TRACE.match(line)
        if t and not done:
            pc, name = int(t.group(1), 16), t.group(2)
            if not counting and name == "replay":
                counting = True
            elif counting and name == "main":
                done = True
            if counting and not done:
                n = tb_size.get(pc, 0)
                total += n
                if pc == step_pc:
                    per_step.append(0)
                if per_step:
                    per_step[-1] += n
    if proc.wait() != 0 or not done:
        return None
    return total / cycles, max(per_step) if per_step else 0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--native", required=True)
    ap.add_argument("--arm")
    ap.add_argument("--qemu", default="qemu-arm-static")
    ap.add_argument("--cycles", type=int, default=2000)
    ap.add_argument("--qemu-cycles", type=int, default=100)
    a = ap.parse_args()
    t_us = native_time(a.native, a.cycles)
    print(f"bench-fw: native time {t_us:.2f} us/cycle ({a.cycles} RUNNING cycles, best of 20)")
    worst = 0.0
    cg = callgrind_insns(a.native, min(a.cycles, 1000))
    if cg is not None:
        print(f"bench-fw: callgrind (x86-64 native build) {cg:,.0f} instructions/cycle")
        worst = max(worst, cg)
    if a.arm:
        q = qemu_insns(a.qemu, a.arm, a.qemu_cycles)
        if q is not None:
            qi, qmax = q
            print(
                f"bench-fw: qemu-arm (Cortex-A5 build, Thumb-2/VFPv4) {qi:,.0f} instructions/cycle "
                f"(mean of {a.qemu_cycles}), worst cycle {qmax:,}"
            )
            worst = max(worst, qi)
            print(
                f"bench-fw: at 536 MHz and ~1 instruction/cycle: {qi / 536e6 * 1e6:.0f} us/cycle, "
                f"{qi / 536e6 * 500 * 100:.1f} % CPU at 500 Hz, {qi / 536e6 * 1000 * 100:.1f} % at 1 kHz"
            )
        else:
            print("bench-fw: qemu instruction count unavailable")
    if worst:
        verdict = "OK" if worst < TARGET_INSNS else "ABOVE TARGET"
        print(f"bench-fw: target < {TARGET_INSNS:,} instructions/cycle: {verdict}")
        if worst >= TARGET_INSNS:
            sys.exit(1)


if __name__ == "__main__":
    main()
