"""Runs on the vcan side of run-on-vcan: CAN round trips (ARM C, native C, python-can) and loop timings."""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

MARK = "SMOKE-JSON: "


def _run(cmd: list[str], timeout: float = 120.0) -> dict[str, Any]:
    t0 = time.monotonic()
    try:
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, check=False)
    except (OSError, subprocess.TimeoutExpired) as e:
        return {"cmd": cmd, "rc": -1, "out": "", "err": str(e), "wall_s": time.monotonic() - t0}
    return {
        "cmd": cmd,
        "rc": r.returncode,
        "out": r.stdout.strip(),
        "err": r.stderr.strip(),
        "wall_s": round(time.monotonic() - t0, 4),
    }


def _us_per_iter(res: dict[str, Any]) -> float | None:
    m = re.search(r"([0-9.]+) us/iter", str(res.get("out", "")))
    return float(m.group(1)) if m else None


def python_can_roundtrip(iface: str) -> dict[str, Any]:
    """Two python-can socketcan buses on iface: one sends, the other must receive the same frame."""
    t0 = time.monotonic()
    import can  # python-can, from the venv

    t_import = time.monotonic() - t0
    payload = bytes([0xCA, 0xFE, 0x00, 0x42])
    t1 = time.monotonic()
    with (
        can.Bus(
            interface="socketcan",
            channel=iface,
            can_filters=[{"can_id": 0x321, "can_mask": 0x7FF, "extended": False}],
        ) as rx,
        can.Bus(interface="socketcan", channel=iface) as tx,
    ):
        tx.send(can.Message(arbitration_id=0x321, data=payload, is_extended_id=False))
        msg = rx.recv(timeout=2.0)
    dt = time.monotonic() - t1
    ok = (
        msg is not None
        and msg.arbitration_id == 0x321
        and bytes(msg.data) == payload
        and not msg.is_extended_id
    )
    got = None if msg is None else f"{msg.arbitration_id:03X}#{bytes(msg.data).hex()}"
    return {
        "ok": ok,
        "received": got,
        "import_s": round(t_import, 3),
        "roundtrip_s": round(dt, 4),
        "version": can.__version__,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--arm", type=Path, required=True, help="ARM static cansmoke")
    ap.add_argument("--native", type=Path, required=True, help="native cansmoke")
    ap.add_argument("--bench-native", type=int, default=2_000_000)
    ap.add_argument("--bench-arm", type=int, default=20_000)
    ap.add_argument("--out", type=Path, action="append", default=[], help="write the result here too")
    ap.add_argument(
        "--exit-code",
        type=int,
        default=0,
        help="exit with this status when all checks pass (to test status propagation)",
    )
    args = ap.parse_args(argv)
    iface = os.environ.get("RUN_ON_VCAN_IFACE", "vcan0")
    qemu_arm = shutil.which("qemu-arm-static") or "qemu-arm-static"

    result: dict[str, Any] = {
        "mode": os.environ.get("RUN_ON_VCAN", "?"),
        "iface": iface,
        "cwd": os.getcwd(),
        "path_has_venv": ".venv/bin" in os.environ.get("PATH", ""),
    }
    result["arm_c"] = _run([qemu_arm, str(args.arm), iface])
    result["native_c"] = _run([str(args.native), iface])
    if result["mode"] == "guest":
        # Inside the guest the kernel has SocketCAN and we are root: run-on-vcan's direct path for
        # real, including creating an interface (vcan1) that does not exist yet.
        launcher = Path(__file__).resolve().parent / "run-on-vcan"
        nested = _run(
            [sys.executable, str(launcher), "--direct", "--iface", "vcan1", "--", str(args.native), "vcan1"]
        )
        nested["vcan1_exists"] = Path("/sys/class/net/vcan1").exists()
        result["nested_direct"] = nested
    try:
        result["python_can"] = python_can_roundtrip(iface)
    except Exception as e:  # reported, asserted by the test
        result["python_can"] = {"ok": False, "error": repr(e)}
    bn = _run([str(args.native), "--bench", str(args.bench_native)])
    ba = _run([qemu_arm, str(args.arm), "--bench", str(args.bench_arm)])
    result["bench"] = {
        "native_us": _us_per_iter(bn),
        "qemu_arm_us": _us_per_iter(ba),
        "native_out": bn["out"],
        "arm_out": ba["out"],
    }
    # Files written back prove the writable shares work (the build dir, a cwd under /tmp).
    result["wrote"] = {}
    for out in args.out:
        try:
            out.parent.mkdir(parents=True, exist_ok=True)
            out.write_text(json.dumps(result, indent=1))
            result["wrote"][str(out)] = "ok"
        except OSError as e:
            result["wrote"][str(out)] = f"failed: {e}"
    print(MARK + json.dumps(result), flush=True)
    ok = result["arm_c"]["rc"] == 0 and result["native_c"]["rc"] == 0 and result["python_can"].get("ok")
    return args.exit_code if ok else 1


if __name__ == "__main__":
    sys.exit(main())
