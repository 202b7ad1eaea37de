"""HIL rig, plant side without a bus: the plant process fed scripted firmware frames (nominal, mismatch)."""

from __future__ import annotations

import json
import math
import struct
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hil import fwconf, plant
from hil.paths import SCENARIO
from hil.report.runfiles import load_truth
from hil.sim import Sim, Spec
from host import dynamics
from host._shared import ffi, lib
from host.plan import scenario

Q0 = list(scenario.load(SCENARIO).q0)


class ScriptPort:
    """A bus whose receive side replays frames (optionally with wall-clock pauses) and records sends."""

    def __init__(self, frames: list[tuple[int, bytes]], pause_every: int = 0, pause_s: float = 0.0) -> None:
        self.frames = list(reversed(frames))
        self.sent: list[tuple[int, bytes]] = []
        self.sim: Sim | None = None
        self.pause_every, self.pause_s, self.n = pause_every, pause_s, 0

    def recv(self, timeout: float) -> tuple[int, bytes] | None:
        if not self.frames:
            assert self.sim is not None
            self.sim.stopping = True
            return None
        self.n += 1
        if self.pause_every and self.n % self.pause_every == 0:
            time.sleep(self.pause_s)
        return self.frames.pop()

    def send(self, can_id: int, data: bytes) -> bool:
        self.sent.append((can_id, data))
        return True

    def close(self) -> None:
        pass


def firmware_script(cycles: int, torque_permille: int) -> list[tuple[int, bytes]]:
    """What the firmware sends: 0x6060 = 10 by SDO and NMT start (its boot-up), the enable sequence,
    then torque on joint 1 every cycle."""
    out: list[tuple[int, bytes]] = [(0x600 + n, bytes([0x2F, 0x60, 0x60, 0, 10, 0, 0, 0])) for n in (1, 2, 3)]
    out.append((0x000, bytes([1, 0])))
    for k in range(cycles):
        cw = 0x0006 if k == 0 else 0x0007 if k == 1 else 0x000F
        for n in (1, 2, 3):
            tq = torque_permille if (n == 1 and k >= 3) else 0
            out.append((0x200 + n, struct.pack("<Hh", cw, tq)))  # RPDO1: controlword, target torque
        out.append((0x080, b""))
        if k % 10 == 0:
            out.append((0x77F, bytes([5])))
    return out


def spec(tmp: Path, **dist: Any) -> Spec:
    cfg = {"rate_hz": "100", "time_dilation": "1", "vision_udp_port": "59999"}
    (tmp / "fw.conf").write_text(fwconf.render(cfg, "test"))
    base = {"frame_loss": 0.0, "vision_noise_m": 0.0, "vision_noise_rad": 0.0}
    base.update(dist)
    return Spec(fw_config=str(tmp / "fw.conf"), out_dir=str(tmp), q0=Q0, dist=base)


def fly(tmp: Path, cycles: int = 60, pause_every: int = 0, **dist: Any) -> tuple[Any, Any, Any]:
    sp = spec(tmp, **dist)
    port = ScriptPort(firmware_script(cycles, 200), pause_every, 0.03)
    sim = Sim(sp, port)
    port.sim = sim
    summary = sim.run()
    ix, tr = load_truth(tmp)
    return summary, (ix, tr), port.sent


def test_enables_applies_torque_and_reports_encoders(tmp_path: Path) -> None:
    summary, (ix, tr), sent = fly(tmp_path)
    assert summary["syncs"] == 60 and summary["nominal_s"] == pytest.approx(0.6)
    assert summary["final_drive_states"] == ["operation enabled"] * 3
    # joint 1 got 200 per mille = 2 N m from SYNC 4 on (the lag smooths it), the others none
    assert tr[-1, ix["tau_cmd0"]] == pytest.approx(2.0) and tr[-1, ix["tau_cmd1"]] == 0.0
    assert tr[-1, ix["qd3"]] > 0.05
    tpdos = [d for c, d in sent if c == 0x181]
    assert len(tpdos) == 60
    sw, pos = struct.unpack("<Hi", tpdos[-1])
    assert len([d for c, d in sent if c == 0x281]) == 60  # TPDO2: velocity actual value, 32 bits
    assert sw & 0x006F == 0x0027  # Operation enabled
    # the last TPDO samples the state of the SYNC before the last step
    theta = 2 * math.pi * pos / 524288
    assert theta == pytest.approx(tr[-2, ix["q3"]], abs=4 * 2 * math.pi / 524288 + 1e-9)
    assert pos % 4 == 0  # encoder_step_counts
    assert [c for c, _ in sent].count(0x701) >= 1  # boot-up / heartbeats


def test_physics_does_not_depend_on_wall_clock(tmp_path: Path) -> None:
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    _, (ix, fast), _ = fly(tmp_path / "a", 40)
    _, (_, slow), _ = fly(tmp_path / "b", 40, pause_every=7)
    cols = [ix[f"q{i}"] for i in range(6)] + [ix[f"qd{i}"] for i in range(6)]
    assert np.array_equal(fast[:, cols], slow[:, cols])
    assert slow[:, ix["wall_lag"]].max() > 0.05 > fast[:, ix["wall_lag"]].max()


def test_summary_written(tmp_path: Path) -> None:
    fly(tmp_path, 10)
    s = json.loads((tmp_path / "sim.json").read_text())
    assert s["fields"][0] == "k" and s["syncs"] == 10
    assert (s["sync_periods"], s["sync_jumps"], s["sync_skipped"], s["sync_repeats"]) == (10, 0, 0, 0)


CENTRE = [1.2, 1.5]


def fly_spec(tmp: Path, sp: Spec, cycles: int = 40) -> tuple[Sim, dict[str, int], Any]:
    port = ScriptPort(firmware_script(cycles, 0))
    sim = Sim(sp, port)
    port.sim = sim
    sim.run()
    ix, tr = load_truth(tmp)
    return sim, ix, tr


def test_the_plant_integrates_the_campaigns_truth_and_drifts_from_release(tmp_path: Path) -> None:
    sp = replace(spec(tmp_path, tilt_force_n=0.0), mismatch_seed=17, camera_centre=CENTRE)
    sim, ix, tr = fly_spec(tmp_path, sp)
    nominal = ffi.new("ffd_params *")
    lib.ffd_params_paper(nominal)
    t = plant.truth(17, nominal)  # the campaign draws around the firmware's nominal model alike
    assert sim.c.body.mass == t.body.mass and sim.c.body.link[2].length == t.body.link[2].length
    assert sim.c.body.mass != nominal.mass
    s = json.loads((tmp_path / "sim.json").read_text())
    m = s["mismatch"]
    assert m["seed"] == 17 and m["drawn"] == plant.drawn(t) and len(m["drawn"]) == lib.HILP_MM_NDRAWN
    assert plant.true_body(m["true_body"]).c.link[1].com[0] == t.body.link[1].com[0]
    # at rest until the drives are enabled (SYNC 3), then the chaser moves with the drift (no torque)
    k_en = round(s["t_enabled"] / 0.01)  # spec(): 100 Hz
    assert tr[k_en - 2, ix["qd0"]] == 0.0 and tr[k_en - 2, ix["qd2"]] == 0.0
    assert tr[k_en + 2, ix["qd0"]] == pytest.approx(t.drift[0], rel=0.05, abs=2e-5)
    assert tr[k_en + 2, ix["qd2"]] == pytest.approx(t.drift[2], rel=0.05, abs=2e-5)


def test_the_camera_reports_through_its_bias_rigidly() -> None:
    nominal = ffi.new("ffd_params *")
    lib.ffd_params_paper(nominal)
    t = plant.truth(3, nominal)
    cam = plant.Camera(t, (CENTRE[0], CENTRE[1]))
    xb, yb, pb = t.vision_bias
    assert (xb, yb) != (0.0, 0.0) and pb != 0.0
    # the point the camera looks at moves by the position bias only; every pose turns by psi_b
    c = cam((CENTRE[0], CENTRE[1], 0.3))
    assert c[0] == pytest.approx(CENTRE[0] + xb) and c[1] == pytest.approx(CENTRE[1] + yb)
    assert c[2] == pytest.approx(0.3 + pb)
    a, b = cam((0.5, 0.4, 0.0)), cam((1.3, 1.1, 1.0))
    assert math.dist(a[:2], b[:2]) == pytest.approx(math.dist((0.5, 0.4), (1.3, 1.1)))  # rigid
    assert dynamics.wrap_angle(b[2] - a[2]) == pytest.approx(1.0)


def test_a_mismatch_run_needs_the_camera_centre(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="camera_centre"):
        Sim(replace(spec(tmp_path), mismatch_seed=1), ScriptPort([]))
