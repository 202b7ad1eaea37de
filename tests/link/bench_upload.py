"""`make bench` upload and log download throughput through a relay paced at 115200 / 921600 baud."""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from host._shared import lib  # noqa: E402
from host.link import ops, trajcsv  # noqa: E402
from link import trajgen  # noqa: E402
from link.relay import Relay  # noqa: E402


def measure(
    harness: list[str], baud: int, image: bytes, turnaround: float, work: Path
) -> tuple[float, int, int, float, int]:
    """(seconds, image bytes, retransmissions) of one upload from UPLOAD_BEGIN to the verified read-back,
    then (seconds, bytes) of downloading the log of flying it, from LOG_INFO to the file in place."""
    with Relay(baud=baud, turnaround=turnaround) as relay:
        cmd = [*harness, f"{relay.fw_path}@{baud}", str(work / "traj.bin"), str(work)]
        fw = subprocess.Popen(cmd, stderr=subprocess.DEVNULL)
        try:
            time.sleep(0.5)
            with ops.session(relay.host_path, baud) as c:
                t0 = time.monotonic()
                res = ops.upload(c, image)
                dt = time.monotonic() - t0
                ops.command(c, lib.LINK_T_START, "START")
                while not ops.log_info(c)[2]:
                    time.sleep(0.05)
                t0 = time.monotonic()
                _, log_n, _, _ = ops.download_log(c, work / "log.csv")
                log_dt = time.monotonic() - t0
        finally:
            fw.terminate()
            fw.wait(timeout=5)
    return dt, res.bytes, res.retransmissions, log_dt, log_n


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--harness", type=Path, default=ROOT / "build/native/link/fw_harness")
    ap.add_argument("--arm", type=Path, help="also the ARM build of the harness, run under qemu-arm")
    ap.add_argument("--seconds", type=float, default=2.0, help="trajectory duration at 500 Hz (default 2 s)")
    ap.add_argument(
        "--csv", type=Path, help="upload this trajectory CSV of `host plan` instead (e.g. the paper's)"
    )
    ap.add_argument("--turnaround", type=float, default=0.001, help="adapter latency each way (default 1 ms)")
    ap.add_argument("--target", type=float, default=0.85)
    args = ap.parse_args()
    runs: list[tuple[str, list[str]]] = [("native", [str(args.harness)])]
    qemu = shutil.which("qemu-arm-static") or shutil.which("qemu-arm")
    if args.arm and qemu:
        runs.append(("arm/qemu", [qemu, str(args.arm)]))
    if args.csv:
        table = trajcsv.read_csv(args.csv)
        image = trajcsv.encode_image(table, trajcsv.sample_rate(table, args.csv))
    else:
        image = trajcsv.encode_image(trajgen.table(args.seconds), 500)
    ok = True
    with tempfile.TemporaryDirectory() as tmp:
        for name, harness in runs:
            for baud in (115200, 921600):
                dt, n, retx, log_dt, log_n = measure(harness, baud, image, args.turnaround, Path(tmp))
                line = baud / 10.0
                ratio = n / dt / line
                ok &= ratio >= args.target
                print(
                    f"bench-upload: {name:>8} {baud:>6} baud: {n} B in {dt:.3f} s = {n / dt:,.0f} B/s, "
                    f"line {line:,.0f} B/s, ratio {ratio * 100:.1f} % (target {args.target * 100:.0f} %), "
                    f"{retx} retransmissions"
                )
                print(
                    f"bench-log:    {name:>8} {baud:>6} baud: {log_n} B in {log_dt:.3f} s = "
                    f"{log_n / log_dt:,.0f} B/s, ratio {log_n / log_dt / line * 100:.1f} %"
                )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
