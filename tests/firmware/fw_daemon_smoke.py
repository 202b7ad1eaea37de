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
REPO = Path(__file__).resolve().parents[2]
EDS = REPO / "drives" / "ovf-drive.eds"
sys.path.insert(0, str(REPO))
NODES = (1, 2, 3)


class Drives:
    """The project's C drive model (hil/plant: object dictionary of drives/ovf-drive.eds, SDO server, NMT,
    heartbeat, PDOs, CiA 402) and its plant, on the bus: the firmware's boot-up runs against it."""

    def __init__(self, bus: Any, fw_text: str, dilation: float) -> None:
        from hil import fwconf, plant  # the repo's C model through cffi
        from host._shared import ffi, lib

        self.ffi, self.lib = ffi, lib
        self.bus = bus
        self.dilation = dilation
        cfg = fwconf.parse(fw_text)
        self.period = 1.0 / fwconf.num(cfg, "rate_hz")
        self.c = plant.config(None, cfg)
        self.s = ffi.new("hilp_state *")
        q0 = [0.2, 0.7, 0.0, 1.405, -2.086, -0.890]
        assert lib.hilp_init(self.s, self.c, q0) == lib.FFD_OK
        self.b = plant.bus(cfg)
        self.inb = ffi.new("hilp_frame[1]")
        self.outb = ffi.new("hilp_frame[32]")
        self.status = ffi.new("ffd_status *")
        self.t0 = time.monotonic()
        self.stop = threading.Event()
        self.pending_fault: int | None = None

    def now(self) -> float:
        """The drives' nominal time: wall clock since power-on over the firmware's time dilation."""
        return (time.monotonic() - self.t0) / self.dilation

    def _send_out(self, n: int) -> None:
        for i in range(n):
            f = self.outb[i]
            data = bytes(self.ffi.buffer(f.data)[0 : f.dlc])
            try:
                self.bus.send(can.Message(arbitration_id=int(f.id), data=data, is_extended_id=False))
            except can.CanError:
                pass

    def fault(self, joint: int) -> None:
        """A transient drive fault (EMCY 0x2310, Fault) in the model, from the drives' thread."""
        self.pending_fault = joint

    def rx_loop(self) -> None:
        lib = self.lib
        self._send_out(lib.hilp_bus_power_on(self.b, self.now(), self.outb, 32))
        while not self.stop.is_set():
            m = self.bus.recv(0.005)
            if self.pending_fault is not None:
                self._send_out(lib.hilp_bus_fault(self.b, self.pending_fault, self.outb, 32))
                self.pending_fault = None
            n_in = 0
            if m is not None and not m.is_error_frame and not m.is_extended_id:
                f = self.inb[0]
                f.id, f.dlc = m.arbitration_id, len(m.data)
                self.ffi.memmove(f.data, bytes(m.data), len(m.data))
                n_in = 1
            n = lib.hilp_bus_rx(
                self.b, self.s, self.c, self.inb, n_in, self.now(), self.period, self.outb, 32, self.status
            )
            self._send_out(n)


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
    return [d[0] | d[1] << 8 for _, cob, d in frames if 0x201 <= cob <= 0x203 and len(d) == 4]


def run(cmd: list[str], iface: str, dilation: float, rate: int) -> dict[str, Any]:
    res: dict[str, Any] = {"cmd": cmd, "dilation": dilation}
    bus = can.Bus(interface="socketcan", channel=iface)
    with tempfile.TemporaryDirectory() as tmp:
        conf = Path(tmp) / "ovf-fw.conf"
        text = (
            f"rate_hz = {rate}\ntime_dilation = {dilation}\ncan_interface = {iface}\n"
            f"traj_path = {tmp}/none.bin\nlog_dir = {tmp}/runs\nvision_udp_port = 15005\n"
            "vision_bind_address = 127.0.0.1\n"
            # A TCG guest on a shared host wakes up late now and then: keep the smoke about the protocol.
            "tpdo_max_missed_cycles = 20\noverrun_max_consecutive = 200\n"
            # the boot-up configures the drives from the shipped EDS and checks their identity
            f"joint1_dcf = {EDS}\njoint2_dcf = {EDS}\njoint3_dcf = {EDS}\n"
            "joint1_vendor_id = 0x004F5646\njoint2_product_code = 0x402\njoint3_device_type = 0x00020192\n"
        )
        conf.write_text(text)
        drives = Drives(bus, text, dilation)
        threads = [threading.Thread(target=drives.rx_loop, daemon=True)]
        for t in threads:
            t.start()
        period = dilation / rate
        dump_path = Path(tmp) / "candump.log"
        with dump_path.open("w") as dump_file:
            dump = subprocess.Popen(["candump", "-L", iface], stdout=dump_file, stderr=subprocess.DEVNULL)
            time.sleep(0.3)
            t0 = time.time()
            proc = subprocess.Popen([*cmd, "--config", str(conf)], stderr=subprocess.PIPE, text=True)
            time.sleep(max(1.5, 400 * period))  # boot + 400 cycles of IDLE
            t_emcy = time.time()
            drives.fault(1)  # EMCY 0x2310 from node 2 (the model's transient over current)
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
        res["nmt_reset_at_boot"] = sorted({d[1] for _, cob, d in boot if cob == 0 and d[0] == 0x82})
        res["sdo_requests"] = sum(1 for _, cob, _ in boot if 0x601 <= cob <= 0x603)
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
