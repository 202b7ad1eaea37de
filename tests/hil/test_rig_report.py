"""HIL rig, pure parts: report statistics, drill reaction analysis, clearance, vision datagrams and timing."""

from __future__ import annotations

import itertools
import json
import math
import socket
import struct
import zlib
from pathlib import Path

import numpy as np
import pytest

from hil import report, vision
from hil.paths import SCENARIO
from hil.sim import RECORD_FIELDS
from host.plan import scenario

Q0 = [0.2, 0.7, 0.0, math.radians(80.5), math.radians(-119.51), math.radians(-51.0)]


def test_stats_min_max_avg() -> None:
    assert report.stats([0.004, 0.001, 0.007]) == {"min": 0.001, "max": 0.007, "avg": pytest.approx(0.004)}
    assert report.stats([]) == {"min": None, "max": None, "avg": None}


def test_min_clearance_of_the_paper_start_and_of_a_collision() -> None:
    sc = scenario.load(SCENARIO)
    d, _ = report.min_clearance(np.array([Q0]), sc)
    # the gripper starts at (1.00, 0.55); the obstacle's left edge is at x = 1.2 - 0.06 = 1.14
    assert 0.0 < d <= 0.14 + 1e-6
    through = list(Q0)
    through[0] += 0.2  # the whole system 20 cm to the right: the last link crosses the obstacle
    d2, _ = report.min_clearance(np.array([Q0, through]), sc)
    assert d2 == 0.0


def write_truth(tmp: Path, rows: list[dict[str, float]], k_inj: int) -> None:
    arr = np.zeros((len(rows), len(RECORD_FIELDS)))
    for i, r in enumerate(rows):
        for k, v in r.items():
            arr[i, RECORD_FIELDS.index(k)] = v
    arr.tofile(tmp / "truth.bin")
    (tmp / "sim.json").write_text(
        json.dumps(
            {
                "fields": RECORD_FIELDS,
                "period_s": 0.01,
                "faults": [{"kind": "emcy", "at_s": 3.0, "joint": 0, "k_injected": k_inj}],
            }
        )
    )


def drill_rows(k_cmd: int, k_safe: int, n: int = 80) -> list[dict[str, float]]:
    rows = []
    for k in range(1, n + 1):
        r = {"k": float(k), "t": k * 0.01}
        for j in range(3):
            if k < k_cmd:
                r |= {f"cw{j}": 0x0F, f"state{j}": report.OP_ENABLED, f"tau_cmd{j}": 0.5, f"permille{j}": 50}
            elif k < k_safe:
                r |= {f"cw{j}": 0x02, f"state{j}": report.QUICK_STOP, f"tau_cmd{j}": 0.2, f"permille{j}": 0}
            else:
                r |= {f"cw{j}": 0x02, f"state{j}": 1, f"tau_cmd{j}": 0.0, f"permille{j}": 0}
        rows.append(r)
    return rows


def test_drill_reaction_counts_cycles_from_the_injection(tmp_path: Path) -> None:
    write_truth(tmp_path, drill_rows(k_cmd=42, k_safe=43), k_inj=41)
    res = {"status_end": {"faults": 2, "first_fault": 2}, "fw_rc": 0, "disturbances": {}}
    d = report.analyse_drill(tmp_path, res, {"rate_hz": "100"})
    assert (d["reaction_cycles"], d["safe_cycles"], d["bound_cycles"]) == (1, 2, 2)
    assert d["stays_safe"] and d["fw_first_fault"] == ["emcy"] and d["ok"]


def test_drill_fails_when_too_slow_or_wrong_fault(tmp_path: Path) -> None:
    write_truth(tmp_path, drill_rows(k_cmd=45, k_safe=50), k_inj=41)
    res = {"status_end": {"faults": 2, "first_fault": 2}, "fw_rc": 0}
    assert not report.analyse_drill(tmp_path, res, {"rate_hz": "100"})["ok"]
    write_truth(tmp_path, drill_rows(k_cmd=42, k_safe=43), k_inj=41)
    res = {"status_end": {"faults": 1 << 10, "first_fault": 1 << 10}, "fw_rc": 0}
    assert not report.analyse_drill(tmp_path, res, {"rate_hz": "100"})["ok"]


def test_drill_fails_when_torque_comes_back(tmp_path: Path) -> None:
    rows = drill_rows(k_cmd=42, k_safe=43)
    rows[60] |= {"tau_cmd1": 0.3}
    write_truth(tmp_path, rows, k_inj=41)
    res = {"status_end": {"faults": 2, "first_fault": 2}, "fw_rc": 0}
    d = report.analyse_drill(tmp_path, res, {"rate_hz": "100"})
    assert not d["stays_safe"] and not d["ok"]


def test_drill_invalid_when_a_fault_latched_before_the_injection(tmp_path: Path) -> None:
    write_truth(tmp_path, drill_rows(k_cmd=42, k_safe=43), k_inj=41)
    stend = {"faults": 2, "first_fault": 2, "fault_cycle": 30}
    res = {"status_end": stend, "fw_rc": 0, "disturbances": {}}
    d = report.analyse_drill(tmp_path, res, {"rate_hz": "100"})
    assert "before the injection" in d["invalid"] and not d["ok"]
    stend["fault_cycle"] = 42
    assert "invalid" not in report.analyse_drill(tmp_path, res, {"rate_hz": "100"})


def test_sync_latency_from_the_plants_arrival_times(tmp_path: Path) -> None:
    """Arrivals on a 40 ms wall schedule, one 7 ms late, one tick skipped: latency 0 except the late one."""
    pw, late, skip = 0.04, {10: 0.007}, 20
    rows, t = [], 0.0
    for k in range(1, 41):
        t = (k - 1 + (1 if k > skip else 0)) * pw + late.get(k, 0.0)
        rows.append({"k": float(k), "wall_lag": t - (k - 1) * pw})
    write_truth(tmp_path, rows, k_inj=1)
    sim = json.loads((tmp_path / "sim.json").read_text()) | {"dilation": 4.0}
    (tmp_path / "sim.json").write_text(json.dumps(sim))
    lat = report.sync_latency(tmp_path)
    assert lat["skipped_ticks"] == 1 and lat["syncs"] == 40
    assert lat["min_ms"] == pytest.approx(0.0, abs=1e-9) and lat["max_ms"] == pytest.approx(7.0)
    assert lat["median_ms"] == pytest.approx(0.0, abs=1e-9)


def test_reproducibility_compares_twins_byte_for_byte(tmp_path: Path) -> None:
    def run(name: str, hogs: int, truth: bytes) -> dict[str, object]:
        d = tmp_path / "runs" / name
        d.mkdir(parents=True)
        (d / "truth.bin").write_bytes(truth)
        (d / "telemetry.csv").write_text("cycle\n1\n")
        return {"name": name, "hogs": hogs, "clock": "lockstep", "kind": "track", "seed": 2, "feedforward": 1,
                "ok": True, "error": None}  # fmt: skip

    runs = [run("nominal-2", 0, b"abc"), run("repro-2", -1, b"abc")]
    assert report.reproducibility(tmp_path, runs) == [
        {
            "run": "repro-2",
            "twin": "nominal-2",
            "hogs": -1,
            "truth.bin": True,
            "telemetry.csv": True,
            "ok": True,
        }
    ]
    (tmp_path / "runs" / "repro-2" / "truth.bin").write_bytes(b"abd")
    [c] = report.reproducibility(tmp_path, runs)
    assert not c["ok"] and not c["truth.bin"] and not runs[1]["ok"]


def test_vision_datagram_layout_and_crc() -> None:
    buf = vision.encode(7, 123456, (1.0, 0.55, -1.5), (0.2, 0.7, 0.01))
    assert len(buf) == 76 and buf[:4] == b"OVFV"
    assert struct.unpack_from("<HHII", buf, 4) == (1, 3, 7, 0)
    assert struct.unpack_from("<I", buf, 72)[0] == zlib.crc32(buf[:72])
    seq, ts, g, c = vision.decode(buf)
    assert (seq, ts, g, c) == (7, 123456, (1.0, 0.55, -1.5), (0.2, 0.7, 0.01))
    bad = bytearray(buf)
    bad[40] ^= 0x01  # one bit of psi_g
    with pytest.raises(ValueError, match="crc"):
        vision.decode(bytes(bad))


def receiver() -> tuple[socket.socket, int]:
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(0.5)
    return rx, rx.getsockname()[1]


def test_vision_rate_latency_noise_and_freeze() -> None:
    rx, port = receiver()
    v = vision.VisionSystem(50.0, 0.015, 0.001, 0.0, seed=3, port=port)
    got = []
    for k in range(0, 30):  # 100 Hz SYNCs for 0.3 s
        t = k * 0.01
        if k == 20:
            v.freeze_at = t
        v.expose(t, (1.0, 0.5, 0.0), (0.2, 0.7, 0.0))
        for _ in range(v.poll(t)):
            got.append((t, vision.decode(rx.recv(100))))
    rx.close()
    v.close()
    # one frame per 20 ms, each delivered at the first SYNC >= exposure + 15 ms
    sent_t = [t for t, _ in got]
    assert sent_t[:3] == pytest.approx([0.02, 0.04, 0.06])
    ts = [d[1] for _, d in got]
    assert all((b - a) == 20000 for a, b in itertools.pairwise(ts[:10]))
    xs = [d[2][0] for _, d in got[:10]]
    assert 0.0 < float(np.std(xs)) < 0.003 and len(set(xs)) == len(xs)
    # frozen camera: the same datagram (sequence number and timestamp) again and again
    frozen = [d for t, d in got if t >= 0.22]
    assert len(frozen) >= 3 and all(f == frozen[0] for f in frozen)
