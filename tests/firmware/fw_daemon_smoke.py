"""On a vcan bus (run-on-vcan): the real ovf-fw daemon against python-can drives - boot, EMCY, SIGTERM."""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import can

MARK = "FW-SMOKE-JSON: "
NODES = (1, 2, 3)


class Drives:
    """Three CiA 402 drives (docs/can.md): NMT, heartbeat, TPDO1 after each SYNC, controlword transitions."""

    def __init__(self, bus: Any) -> None:
        self.bus = bus
        self.operational = dict.fromkeys(NODES, False)
        self.sw = dict.fromkeys(NODES, 0x0040)
        self.stop = threading.Event()

    def _send(self, cob: int, data: bytes) -> None:
        try:
            self.bus.send(can.Message(arbitration_id=cob, data=data, is_extended_id=False))
        except can.CanError:
            pass

    def rx_loop(self) -> None:
        while not self.stop.is_set():
            m = self.bus.recv(0.05)
            if m is None or m.is_error_frame:
                continue
            data = bytes(m.data)
            cob = m.arbitration_id
            if cob == 0x000 and len(data) == 2:
                for n in NODES:
                    if data[1] in (0, n):
                        self.operational[n] = data[0] == 0x01
            elif 0x201 <= cob <= 0x203 and len(data) == 5:
                n = cob - 0x200
                cw = data[0] | data[1] << 8
                sw = self.sw[n]
                if not cw & 0x02:
                    sw = 0x0040
                elif not cw & 0x04:
                    sw = 0x0007 if sw == 0x0027 else 0x0040
                elif cw & 0x0F == 0x06:
                    sw = 0x0021
                elif cw & 0x0F == 0x07 and sw in (0x0021, 0x0027):
                    sw = 0x0023
                elif cw & 0x0F == 0x0F and sw == 0x0023:
                    sw = 0x0027
                self.sw[n] = sw
            elif cob == 0x080 and len(data) == 0:
                for n in NODES:
                    if self.operational[n]:
                        pos = (100000 * n).to_bytes(4, "little", signed=True)
                        self._send(0x180 + n, self.sw[n].to_bytes(2, "little") + pos + b"\x00\x00")

    def hb_loop(self) -> None:
        while not self.stop.is_set():
            for n in NODES:
                self._send(0x700 + n, bytes([0x05 if self.operational[n] else 0x7F]))
            time.sleep(0.1)


def candump_frames(path: Path, since: float = 0.0) -> list[tuple[float, int, bytes]]:
    """Frames of a `candump -L` log: (kernel timestamp, COB-id, data), error frames skipped."""
    out: list[tuple[float, int, bytes]] = []
    for line in path.read_text().splitlines():
        parts = line.split()
        if len(parts) != 3 or "#" not in parts[2]:
            continue
        ident, _, data = parts[2].partition("#")
        if len(ident) != 3 or data.startswith("R"):
            continue
        t = float(parts[0].strip("()"))
        if t >= since:
            out.append((t, int(ident, 16), bytes.fromhex(data)))
    return out


def rpdo_cws(frames: list[tuple[float, int, bytes]]) -> list[int]:
    return [d[0] | d[1] << 8 for _, cob, d in frames if 0x201 <= cob <= 0x203 and len(d) == 5]


def run(cmd: list[str], iface: str, dilation: float, rate: int) -> dict[str, Any]:
    res: dict[str, Any] = {"cmd": cmd, "dilation": dilation}
    bus = can.Bus(interface="socketcan", channel=iface)
    drives = Drives(bus)
    threads = [
        threading.Thread(target=drives.rx_loop, daemon=True),
        threading.Thread(target=drives.hb_loop, daemon=True),
    ]
    for t in threads:
        t.start()
    with tempfile.TemporaryDirectory() as tmp:
        conf = Path(tmp) / "ovf-fw.conf"
        conf.write_text(
            f"rate_hz = {rate}\ntime_dilation = {dilation}\ncan_interface = {iface}\n"
            f"traj_path = {tmp}/none.bin\nlog_dir = {tmp}/runs\nvision_udp_port = 15005\n"
            "vision_bind_address = 127.0.0.1\n"
            # A TCG guest on a shared host wakes up late now and then: keep the smoke about the protocol.
            "tpdo_max_missed_cycles = 20\noverrun_max_consecutive = 200\n"
        )
        period = dilation / rate
        dump_path = Path(tmp) / "candump.log"
        with dump_path.open("w") as dump_file:
            dump = subprocess.Popen(["candump", "-L", iface], stdout=dump_file, stderr=subprocess.DEVNULL)
            time.sleep(0.3)
            t0 = time.time()
            proc = subprocess.Popen([*cmd, "--config", str(conf)], stderr=subprocess.PIPE, text=True)
            time.sleep(max(1.5, 400 * period))  # boot + 400 cycles of IDLE
            t_emcy = time.time()
            drives._send(0x082, bytes([0x10, 0x23, 0x03, 0, 0, 0, 0, 0]))  # EMCY 0x2310 from node 2
            time.sleep(max(0.3, 50 * period))
            t_term = time.time()
            proc.send_signal(signal.SIGTERM)
            try:
                _, err = proc.communicate(timeout=max(5.0, 200 * period))
            except subprocess.TimeoutExpired:
                proc.kill()
                _, err = proc.communicate()
            res["exit_s"] = round(time.time() - t_term, 3)
            res["rc"] = proc.returncode
            res["stderr"] = err[-2000:]
            time.sleep(0.5)
            dump.terminate()
            dump.wait(5)
        frames = candump_frames(dump_path)
        boot = [f for f in frames if f[0] < t_emcy]
        res["nmt_start"] = sorted({d[1] for _, cob, d in boot if cob == 0 and d[0] == 0x01})
        syncs = [t for t, cob, d in boot if cob == 0x080 and len(d) == 0]
        res["syncs"] = len(syncs)
        if len(syncs) > 20:
            res["sync_period_ms"] = round((syncs[-1] - syncs[20]) / (len(syncs) - 21) * 1e3, 3)
        res["master_heartbeats"] = sum(1 for _, cob, d in boot if cob == 0x77F and d == b"\x05")
        tpdos = [t for t, cob, d in boot if 0x181 <= cob <= 0x183]
        res["tpdos"] = len(tpdos)
        res["idle_cws"] = sorted(set(rpdo_cws([f for f in boot if f[0] > t_emcy - 100 * period])))
        after = [(t, d) for t, cob, d in frames if t >= t_emcy and t < t_term and 0x201 <= cob <= 0x203]
        first_qs = next((t for t, d in after if d[0] == 0x02), None)
        res["emcy_reaction_ms"] = None if first_qs is None else round((first_qs - t_emcy) * 1e3, 2)
        res["emcy_cws_tail"] = sorted({d[0] | d[1] << 8 for _, d in after[-6:]})
        res["emcy_torque_zero"] = all(d[2] == 0 and d[3] == 0 for _, d in after[-6:])
        tail = [f for f in frames if f[0] >= t_term]
        res["nmt_reset_comm"] = sorted({d[1] for _, cob, d in tail if cob == 0 and d[0] == 0x82})
        res["final_cws"] = rpdo_cws(tail)[-3:]
        res["shutdown_quick_stop_cycles"] = sum(1 for c in rpdo_cws(tail) if c == 0x0002) // 3
        res["wall_s"] = round(time.time() - t0, 2)
    drives.stop.set()
    for t in threads:
        t.join(1.0)
    bus.shutdown()
    return res


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--native")
    ap.add_argument("--arm")
    ap.add_argument("--qemu", default="qemu-arm-static")
    ap.add_argument("--iface", default=os.environ.get("RUN_ON_VCAN_IFACE", "vcan0"))
    a = ap.parse_args()
    out: dict[str, Any] = {}
    if a.native:
        out["native"] = run([a.native], a.iface, 20.0, 500)
    if a.arm:
        out["arm"] = run([a.qemu, a.arm], a.iface, 40.0, 500)
    print(MARK + json.dumps(out), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
