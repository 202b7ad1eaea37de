"""HIL rig, pure parts: report statistics, drill reaction analysis, clearance, vision datagrams and timing."""

from __future__ import annotations

import itertools
import json
import socket
import struct
import zlib
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hil import fwconf, vision
from hil.paths import SCENARIO
from hil.report import bus, canlog, compare, drill, judge, runfiles, summary, track
from hil.sim import RECORD_FIELDS
from host.plan import scenario

Q0 = list(scenario.load(SCENARIO).q0)


def test_stats_min_max_avg() -> None:
    assert summary.stats([0.004, 0.001, 0.007]) == {"min": 0.001, "max": 0.007, "avg": pytest.approx(0.004)}
    assert summary.stats([]) == {"min": None, "max": None, "avg": None}


def test_min_clearance_of_the_paper_start_and_of_a_collision() -> None:
    sc = scenario.load(SCENARIO)
    d, _ = track.min_clearance(np.array([Q0]), sc)
    # the gripper starts at (1.00, 0.55); the obstacle's left edge is at x = 1.2 - 0.06 = 1.14
    assert 0.0 < d <= 0.14 + 1e-6
    through = list(Q0)
    through[0] += 0.2  # the whole system 20 cm to the right: the last link crosses the obstacle
    d2, _ = track.min_clearance(np.array([Q0, through]), sc)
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
                r |= {
                    f"cw{j}": 0x0F,
                    f"state{j}": runfiles.OP_ENABLED,
                    f"tau_cmd{j}": 0.5,
                    f"permille{j}": 50,
                }
            elif k < k_safe:
                r |= {f"cw{j}": 0x02, f"state{j}": runfiles.QUICK_STOP, f"tau_cmd{j}": 0.2, f"permille{j}": 0}
            else:
                r |= {f"cw{j}": 0x02, f"state{j}": 1, f"tau_cmd{j}": 0.0, f"permille{j}": 0}
        rows.append(r)
    return rows


def test_drill_reaction_counts_cycles_from_the_injection(tmp_path: Path) -> None:
    write_truth(tmp_path, drill_rows(k_cmd=42, k_safe=43), k_inj=41)
    res = {"status_end": {"faults": 2, "first_fault": 2}, "fw_rc": 0, "disturbances": {}}
    d = drill.analyse_drill(tmp_path, res, {"rate_hz": "100"})
    assert (d["reaction_cycles"], d["safe_cycles"], d["bound_cycles"]) == (1, 2, 2)
    assert d["stays_safe"] and d["fw_first_fault"] == ["emcy"] and d["ok"]


def test_drill_fails_when_too_slow_or_wrong_fault(tmp_path: Path) -> None:
    write_truth(tmp_path, drill_rows(k_cmd=45, k_safe=50), k_inj=41)
    res = {"status_end": {"faults": 2, "first_fault": 2}, "fw_rc": 0}
    assert not drill.analyse_drill(tmp_path, res, {"rate_hz": "100"})["ok"]
    write_truth(tmp_path, drill_rows(k_cmd=42, k_safe=43), k_inj=41)
    res = {"status_end": {"faults": 1 << 10, "first_fault": 1 << 10}, "fw_rc": 0}
    assert not drill.analyse_drill(tmp_path, res, {"rate_hz": "100"})["ok"]


def test_drill_fails_when_torque_comes_back(tmp_path: Path) -> None:
    rows = drill_rows(k_cmd=42, k_safe=43)
    rows[60] |= {"tau_cmd1": 0.3}
    write_truth(tmp_path, rows, k_inj=41)
    res = {"status_end": {"faults": 2, "first_fault": 2}, "fw_rc": 0}
    d = drill.analyse_drill(tmp_path, res, {"rate_hz": "100"})
    assert not d["stays_safe"] and not d["ok"]


def test_drill_invalid_when_a_fault_latched_before_the_injection(tmp_path: Path) -> None:
    write_truth(tmp_path, drill_rows(k_cmd=42, k_safe=43), k_inj=41)
    stend = {"faults": 2, "first_fault": 2, "fault_cycle": 30}
    res = {"status_end": stend, "fw_rc": 0, "disturbances": {}}
    d = drill.analyse_drill(tmp_path, res, {"rate_hz": "100"})
    assert "before the injection" in d["invalid"] and not d["ok"]
    stend["fault_cycle"] = 42
    assert "invalid" not in drill.analyse_drill(tmp_path, res, {"rate_hz": "100"})


def test_sync_latency_from_the_plants_arrival_times(tmp_path: Path) -> None:
    """Arrivals on a 40 ms wall schedule, one 7 ms late, one tick skipped: latency 0 except the late one."""
    pw, late, skip = 0.04, {10: 0.007}, 20
    rows, t = [], 0.0
    for k in range(1, 41):
        t = (k - 1 + (1 if k > skip else 0)) * pw + late.get(k, 0.0)
        # no SYNC counter: the plant's device clock takes one period per SYNC
        rows.append({"k": float(k), "tdev": (k - 1) * 0.01, "wall_lag": t - (k - 1) * pw})
    write_truth(tmp_path, rows, k_inj=1)
    sim = json.loads((tmp_path / "sim.json").read_text()) | {"dilation": 4.0}
    (tmp_path / "sim.json").write_text(json.dumps(sim))
    lat = bus.sync_latency(tmp_path)
    assert lat["skipped_ticks"] == 1 and lat["syncs"] == 40
    assert lat["min_ms"] == pytest.approx(0.0, abs=1e-9) and lat["max_ms"] == pytest.approx(7.0)
    assert lat["median_ms"] == pytest.approx(0.0, abs=1e-9)


def counted_run(tmp: Path, steps: list[int], overflow: int = 240, pw: float = 0.04) -> dict[str, Any]:
    """A real-time run whose SYNC k advanced the plant steps[k - 1] periods, each SYNC arriving on time
    (the firmware's tick n at n pw; the plant's device clock tdev follows the counted periods, and
    wall_lag is the arrival against it, as hil/sim.py records them)."""
    rows, n = [], 0
    for k, step in enumerate(steps, start=1):
        n += step
        rows.append({"k": float(k), "t": n * 0.01, "tdev": n * 0.01, "wall_lag": 0.0})
    write_truth(tmp, rows, k_inj=1)
    jumps = [s for s in steps if s > 1]
    sim: dict[str, Any] = json.loads((tmp / "sim.json").read_text()) | {
        "dilation": pw / 0.01,
        "sync_periods": sum(steps),
        "sync_jumps": len(jumps),
        "sync_skipped": sum(s - 1 for s in jumps),
        "sync_repeats": steps.count(0),
    }
    (tmp / "sim.json").write_text(json.dumps(sim))
    (tmp / "ovf-fw.conf").write_text(f"sync_counter_overflow = {overflow}\n")
    return sim


def test_sync_counter_figures_are_the_drives_and_the_plant_must_follow_them(tmp_path: Path) -> None:
    steps = [1] * 10 + [3] + [1] * 5 + [0] + [1] * 300
    sim = counted_run(tmp_path, steps)
    c = bus.sync_counter(tmp_path, sim, fwconf.load(tmp_path / "ovf-fw.conf"))
    assert c is not None and c["plant_follows_counter"] and c["overflow"] == 240 and c["syncs"] == len(steps)
    assert (c["sync_periods"], c["sync_jumps"], c["sync_skipped"], c["sync_repeats"]) == (sum(steps), 1, 2, 1)
    assert c["wraps"] == sum(steps) // 240 == 1
    # drives that counted a jump the plant did not make (or missed one it made)
    wrong = bus.sync_counter(tmp_path, sim | {"sync_skipped": 3}, {"sync_counter_overflow": "240"})
    assert wrong is not None and not wrong["plant_follows_counter"]
    # no counter configured: the drives checked nothing, so there are no figures
    assert bus.sync_counter(tmp_path, sim, {"sync_counter_overflow": "0"}) is None


def test_sync_latency_takes_the_skipped_ticks_from_the_counter(tmp_path: Path) -> None:
    """SYNC 10 reaches the plant 1.5 periods late (the plant was descheduled), but the firmware sent it
    on time (the counter advanced by one): no skipped tick, a 60 ms latency; one real skip at SYNC 20."""
    pw = 0.04
    steps = [1] * 19 + [2] + [1] * 20
    counted_run(tmp_path, steps, pw=pw)
    ix, tr = runfiles.load_truth(tmp_path)
    tr[9, ix["wall_lag"]] += 1.5 * pw
    tr.tofile(tmp_path / "truth.bin")
    lat = bus.sync_latency(tmp_path)
    assert lat["skipped_ticks"] == 1 and lat["skipped_ticks_from"] == "SYNC counter"
    assert lat["max_ms"] == pytest.approx(60.0) and lat["median_ms"] == pytest.approx(0.0, abs=1e-9)
    (tmp_path / "ovf-fw.conf").write_text("sync_counter_overflow = 0\n")
    # from arrival times alone the late SYNC looks like a skipped tick, and every later one a period late
    alone = bus.sync_latency(tmp_path)
    assert alone["skipped_ticks_from"] == "SYNC arrival times" and alone["median_ms"] == pytest.approx(40.0)


def test_a_real_time_flight_with_overruns_is_graded_and_degraded_only_when_it_misses(tmp_path: Path) -> None:
    """A skipped tick costs latency, not physics: overruns and the criteria met pass (the overruns
    reported); overruns and a miss are the machine's (degraded, not failed); no overruns and a miss fail."""
    counted_run(tmp_path, [1] * 19 + [2] + [1] * 20)
    for overruns, judged_ok, ok, verdict in (
        (1, True, True, "graded: 1 overruns"),
        (1, False, True, "degraded: 1 overruns"),
        (0, False, False, "graded: no overruns"),
    ):
        e: dict[str, Any] = {
            "overruns": overruns,
            "overruns_in_run": overruns,
            "ok": judged_ok,
            "error": None,
        }
        if overruns == 0:
            counted_run(tmp_path, [1] * 40)  # no tick skipped either
        bus.judge_realtime(e, tmp_path)
        assert e["ok"] is ok and e["realtime"].startswith(verdict), e["realtime"]


CANDUMP_LINES = [
    "(1766170000.000100) vcan0 701#00",
    "(1766170000.000200) vcan0 000#0100",
    "(1766170000.010000) vcan0 201#0F00000000",
    "(1766170000.010100) vcan0 080#01",
    "(1766170000.010200) vcan0 181#0700000000000000",
    "(1766170000.010300) vcan0 7FF#0100000001000000",
    "(1766170000.020100) vcan0 080#02",
    "(1766170000.020200) vcan0 081#1000000000000000",
    "(1766170000.020300) vcan0 601#4061600000000000",
    "(1766170000.020400) vcan0 20000080#0000000000000000",
    "(1766170000.020500) vcan0 12345601#00",
]


def test_bus_log_is_read_by_python_can_and_needs_nmt_sync_and_both_pdos(tmp_path: Path) -> None:
    cfg = fwconf.parse("")
    log = tmp_path / "can.log"
    # a remark of candump's and a last line cut off by its end are not frames
    log.write_text(
        "\n".join([*CANDUMP_LINES[:5], "buffer adjusted", *CANDUMP_LINES[5:]]) + "\n(1766170000.03"
    )
    s = canlog.summary(log, cfg)
    assert s["torn_tail"] and s["other_lines"] == 1
    assert s["ok"] and s["frames"] == len(CANDUMP_LINES) and s["wall_s"] == pytest.approx(0.0204)
    assert s["by_kind"] == {"emcy": 1, "error": 1, "heartbeat": 1, "lockstep-release": 1, "nmt": 1,
                            "other": 1, "rpdo": 1, "sdo-rx": 1, "sync": 2, "tpdo": 1}  # fmt: skip
    assert s["sync_counter"] == {"syncs_with_counter": 2, "min": 1, "max": 2}
    log.write_text("\n".join(ln for ln in CANDUMP_LINES if " 181#" not in ln and " 000#" not in ln) + "\n")
    s = canlog.summary(log, cfg)
    assert not s["ok"] and s["missing"] == ["nmt", "tpdo"]


def test_compare_with_another_rig_output(tmp_path: Path) -> None:
    def rig(name: str, truth: bytes, ok: bool) -> tuple[Path, list[dict[str, object]]]:
        out = tmp_path / name
        d = out / "runs" / "nominal-1"
        d.mkdir(parents=True)
        (d / "truth.bin").write_bytes(truth)
        (d / "telemetry.csv").write_text("cycle\n1\n")
        (out / "ovf-fw.sha256").write_text("ab12  build/arm/firmware/ovf-fw\n")
        runs: list[dict[str, object]] = [{"name": "nominal-1", "clock": "lockstep", "ok": ok, "error": None}]
        (out / "report.json").write_text(json.dumps({"runs": runs}))
        return out, runs

    idle, _ = rig("idle", b"abc", True)
    busy, runs = rig("busy", b"abc", True)
    c = compare.compare_with(busy, idle, runs)
    assert c["ok"] and c["runs"][0]["truth.bin"] and c["runs"][0]["same_verdict"]
    (busy / "runs" / "nominal-1" / "truth.bin").write_bytes(b"abd")
    c = compare.compare_with(busy, idle, runs)
    assert not c["ok"] and not c["runs"][0]["truth.bin"] and not runs[0]["ok"]
    missing = compare.compare_with(busy, tmp_path / "nowhere", runs)
    assert not missing["ok"] and "make hil" in missing["error"]


def test_reproducibility_compares_twins_byte_for_byte(tmp_path: Path) -> None:
    def run(name: str, hogs: int, truth: bytes) -> dict[str, object]:
        d = tmp_path / "runs" / name
        d.mkdir(parents=True)
        (d / "truth.bin").write_bytes(truth)
        (d / "telemetry.csv").write_text("cycle\n1\n")
        return {"name": name, "hogs": hogs, "clock": "lockstep", "kind": "track", "seed": 2, "feedforward": 1,
                "ok": True, "error": None}  # fmt: skip

    runs = [run("nominal-2", 0, b"abc"), run("repro-2", -1, b"abc")]
    assert compare.reproducibility(tmp_path, runs) == [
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
    [c] = compare.reproducibility(tmp_path, runs)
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


def test_an_overloaded_real_time_flight_is_degraded_and_a_lockstep_one_fails(tmp_path: Path) -> None:
    sc = scenario.load(SCENARIO)
    res: dict[str, Any] = {
        "error": "RuntimeError('host start failed')",
        "attempt": 2,
        "fw_rc": 0,
        "sim_rc": 0,
    }
    res["overloaded"] = "overload before the start (faults 0x8)"
    rdef = {"name": "realtime-1", "kind": "track", "seed": 1, "feedforward": 1, "clock": "realtime"}
    (tmp_path / "runs" / "realtime-1").mkdir(parents=True)
    (tmp_path / "runs" / "realtime-1" / "result.json").write_text(json.dumps(res))
    e = judge.judge_run(tmp_path, rdef, np.zeros((2, 10)), sc)
    assert e["ok"] and e["realtime"].startswith("degraded: overload before the start")
    e = judge.judge_run(tmp_path, rdef | {"clock": "lockstep"}, np.zeros((2, 10)), sc)
    assert not e["ok"] and "host start failed" in e["error"]
    res["fw_rc"] = -11  # a crash is a failure whatever the machine did
    (tmp_path / "runs" / "realtime-1" / "result.json").write_text(json.dumps(res))
    assert not judge.judge_run(tmp_path, rdef, np.zeros((2, 10)), sc)["ok"]


def test_a_run_whose_bus_log_lost_frames_fails(tmp_path: Path) -> None:
    sc = scenario.load(SCENARIO)
    rd = tmp_path / "runs" / "nominal-1"
    rd.mkdir(parents=True)
    (rd / "result.json").write_text(json.dumps({"fw_rc": 0, "sim_rc": 0}))
    (rd / "ovf-fw.conf").write_text("")
    sim = dict.fromkeys(judge.PLANT_KEYS, 0) | {"syncs": 2}
    (rd / "sim.json").write_text(json.dumps(sim))
    rdef = {"name": "nominal-1", "kind": "track", "seed": 1, "feedforward": 1, "clock": "lockstep"}
    # candump -d reports its socket's overflows: the log then lacks frames, whatever SYNCs it has
    drop = "DROPCOUNT: dropped 3 CAN frames on 'vcan0' socket (total drops 7)"
    (rd / "can.log").write_text("\n".join([*CANDUMP_LINES[:3], drop, *CANDUMP_LINES[3:]]) + "\n")
    assert canlog.summary(rd / "can.log", {})["dropped"] == 7
    e = judge.judge_run(tmp_path, rdef, np.zeros((2, 10)), sc)
    assert not e["ok"] and "can.log is incomplete" in e["error"] and "dropped 7" in e["error"]
    # every SYNC the plant took on the log and nothing dropped: the bus log passes (the judge comes next)
    (rd / "can.log").write_text("\n".join(CANDUMP_LINES) + "\n")
    e = judge.judge_run(tmp_path, rdef, np.zeros((2, 10)), sc)
    assert e["can_log"]["complete"] and "can.log" not in e["error"]
    (rd / "sim.json").write_text(json.dumps(sim | {"syncs": 3}))  # a SYNC the plant took is missing
    e = judge.judge_run(tmp_path, rdef, np.zeros((2, 10)), sc)
    assert not e["ok"] and "can.log is incomplete: 2 SYNCs on it, the plant took 3" in e["error"]


def test_a_lockstep_start_that_missed_its_tick_fails_the_run(tmp_path: Path) -> None:
    sc = scenario.load(SCENARIO)
    rd = tmp_path / "runs" / "nominal-2"
    rd.mkdir(parents=True)
    late = {"fw_rc": 0, "sim_rc": 0, "start_on_time": False, "start_cycle": 202, "start_hold_cycle": 200}
    (rd / "result.json").write_text(json.dumps(late))
    rdef = {"name": "nominal-2", "kind": "track", "seed": 2, "feedforward": 1, "clock": "lockstep"}
    e = judge.judge_run(tmp_path, rdef, np.zeros((2, 10)), sc)
    assert not e["ok"] and "cycle 202, not at the tick after the hold (200 + 1)" in e["error"]


def test_the_summary_says_its_final_errors_are_the_simulated_truth() -> None:
    """The summary's tables are on the plant's truth; `host plot`'s Table 2 of the same logs is the
    firmware's view: the printout says which is which."""
    on = summary.table([{"metrics": {"final_error": {"x_m": 1e-4, "y_m": 2e-4, "psi_deg": 0.01},
                                     "tracking": {"rms_pos_m": 1e-3, "max_pos_m": 2e-3},
                                     "min_clearance_m": 8e-3, "chaser_drift": {"max_vs_planner_deg": 0.3}},
                         "overruns": 0, "overruns_in_run": 0}])  # fmt: skip
    off = summary.table([])
    rep: dict[str, Any] = {"table2": {"feedforward_on": on, "feedforward_off": off, "paper": {}}}
    lines = summary.table_lines(rep)
    assert "simulated truth" in lines[0] and "firmware's logged view" in lines[0]
    assert lines[1].startswith("  feed-forward on: 1 runs") and "0.1000" in lines[2]
    rep["table2"]["feedforward_on"] = summary.table([])
    assert summary.table_lines(rep) == []  # no graded run: no title over nothing
    rep["mismatch"] = {
        "mismatch-8": {"final_error": {"x_m": 1.5e-3, "y_m": 0.0, "psi_deg": 0.5}, "within_target": True},
        "mismatch-13": {"final_error": None, "within_target": None},
    }
    m8, m13 = summary.mismatch_lines(rep)
    assert "true body" in m8 and "X 1.500 mm" in m8 and m8.endswith("-> within target")
    assert "no final error" in m13 and m13.endswith("NOT within target")


def test_the_hogs_of_a_reproducibility_twin_in_words() -> None:
    assert summary.hog_count(-1) == "one CPU hog per CPU"  # RunDef.hogs -1, not "-1 hogs"
    assert summary.hog_count(1) == "1 CPU hog" and summary.hog_count(2) == "2 CPU hogs"
