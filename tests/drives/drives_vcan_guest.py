"""On a vcan bus (run-on-vcan): `host drives` against the C drive model (hil/plant via hil.sim) and against
python-canopen LocalNode drives (hil/thirdparty); prints one DRIVES-VCAN-JSON line with every result."""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import select
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))
MARK = "DRIVES-VCAN-JSON: "
EDS = REPO / "drives" / "ovf-drive.eds"


def host(*argv: str) -> dict[str, Any]:
    """`host ARGV` in this process: exit status, stdout and stderr lines, wall time."""
    from host.cli import main

    out, err = io.StringIO(), io.StringIO()
    t0 = time.monotonic()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(list(argv))
    return {"rc": rc, "out": out.getvalue().splitlines(), "err": err.getvalue().splitlines(),
            "wall_s": round(time.monotonic() - t0, 2)}  # fmt: skip


def session(iface: str, conf: Path) -> dict[str, Any]:
    """scan, check, configure, check again: what a technician runs at commissioning."""
    common = ["--interface", iface, "--timeout", "3", "--listen", "3"]
    files = ["--eds", str(EDS), "--firmware-config", str(conf)]
    res: dict[str, Any] = {}
    for name, argv in (
        ("scan", ["scan", *common, "--json"]),
        ("check", ["check", *common, *files]),
        ("configure", ["configure", *common, *files]),
        ("check_after", ["check", *common, *files]),
    ):
        res[name] = host("drives", *argv)
        print(
            f"drives-vcan: {name}: exit {res[name]['rc']} in {res[name]['wall_s']} s",
            file=sys.stderr,
            flush=True,
        )
    return res


def c_model(iface: str, tmp: Path, conf: Path) -> dict[str, Any]:
    """The project's C drive model on the bus: the HIL plant process (hil.sim), no firmware."""
    spec = {"fw_config": str(conf), "out_dir": str(tmp / "sim"), "q0": [0.0, 0.0, 0.0, 0.5, -0.8, 0.6],
            "iface": iface, "port_kind": "raw", "max_nominal_s": 1e6}  # fmt: skip
    (tmp / "spec.json").write_text(json.dumps(spec))
    sim = subprocess.Popen(
        [sys.executable, "-m", "hil.sim", str(tmp / "spec.json")],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert sim.stdout is not None
        ready, _, _ = select.select([sim.stdout], [], [], 120)
        line = sim.stdout.readline() if ready else ""
        if "HIL-SIM READY" not in line:
            return {"error": f"plant process did not start: {line!r}"}
        return session(iface, conf)
    finally:
        sim.terminate()
        try:
            sim.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            sim.kill()
            sim.communicate()


def localnode(iface: str, conf: Path) -> dict[str, Any]:
    """Three python-canopen LocalNode drives (hil/thirdparty) on the bus, on their own clocks."""
    from hil.thirdparty.drive import Cia402Drive
    from hil.thirdparty.joint import SimpleJoint, Units
    from hil.thirdparty.network import open_network

    net = open_network(iface)
    drives = [Cia402Drive(net, n, EDS, SimpleJoint(Units()), Units()) for n in (1, 2, 3)]
    try:
        for d in drives:
            d.power_on()
            d.start(0.005)
        res = session(iface, conf)
        res["modes_after"] = [d.get(0x6061) for d in drives]
        return res
    finally:
        for d in drives:
            d.stop()
        net.disconnect()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--iface", default=os.environ.get("RUN_ON_VCAN_IFACE", "vcan0"))
    ap.add_argument("--fw", type=Path, help="the firmware (native build) for the third-party drill")
    ap.add_argument("--drill-out", type=Path, default=REPO / "build" / "hil" / "runs" / "thirdparty-drill")
    ap.add_argument("--only", choices=("tool", "drill"), help="run only that part")
    a = ap.parse_args()
    out: dict[str, Any] = {"iface": a.iface}
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        conf = tmp / "ovf-fw.conf"
        conf.write_text((REPO / "firmware" / "ovf-fw.conf").read_text() + f"\ncan_interface = {a.iface}\n")
        conf.write_text(conf.read_text().replace("can_interface = can0\n", ""))
        if a.only != "drill":
            t0 = time.monotonic()
            out["c_model"] = c_model(a.iface, tmp, conf)
            out["c_model_wall_s"] = round(time.monotonic() - t0, 1)
            t0 = time.monotonic()
            out["localnode"] = localnode(a.iface, conf)
            out["localnode_wall_s"] = round(time.monotonic() - t0, 1)
        if a.fw is not None and a.only != "tool":
            sys.path.insert(0, str(Path(__file__).resolve().parent))
            import thirdparty_drill

            out["drill"] = thirdparty_drill.run(a.drill_out, a.iface, a.fw)
    print(MARK + json.dumps(out), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
