"""The host's CSV checks and limits file, without a firmware: each failure names the line and the fix."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from host._shared import lib
from host.link import trajcsv
from host.link.errors import TrajectoryError
from link import trajgen


def test_limits_from_config(tmp_path: Path) -> None:
    conf = tmp_path / "fw.conf"
    conf.write_text(
        "# comment\nrate_hz = 250\njoint2_min_rad = -1.5  # tighter\njoint3_rate_max_rad_s = 0.5\n"
        "joint3_rate_cmd_max_rad_s = 0.4\n"
    )
    lim = trajcsv.load_limits(conf)
    assert lim.rate_hz == 250 and lim.joint_min == (-2.9, -1.5, -2.9) and lim.joint_vmax[2] == 0.5
    assert lim.source == str(conf)
    conf.write_text("joint1_max_rad = lots\n")
    with pytest.raises(TrajectoryError, match="line 1: joint1_max_rad: 'lots' is not a valid finite number"):
        trajcsv.load_limits(conf)
    conf.write_text("just words\n")
    with pytest.raises(TrajectoryError, match=r"fw.conf: line 1: expected 'key = value'"):
        trajcsv.load_limits(conf)
    conf.write_text("joint1_max_rad = 2\njoint1_max_rad = 2.5\n")  # the firmware's own parser
    with pytest.raises(TrajectoryError, match=r"line 2: joint1_max_rad is already set on line 1"):
        trajcsv.load_limits(conf)
    with pytest.raises(TrajectoryError, match=r"missing\.conf: No such file"):
        trajcsv.load_limits(tmp_path / "missing.conf")


def test_rate_and_timing(tmp_path: Path) -> None:
    p = tmp_path / "t.csv"
    rows = trajgen.table(0.2)
    assert trajcsv.sample_rate(rows, p) == 500
    assert trajcsv.sample_rate(trajgen.table(0.2, rate=250), p) == 250
    r = rows.copy()
    r[:, 0] += 0.5
    with pytest.raises(TrajectoryError, match="must start at 0"):
        trajcsv.sample_rate(r, p)
    r = rows.copy()
    r[:, 0] *= 1.37  # period 2.74 ms: no integer rate
    with pytest.raises(TrajectoryError, match="not 1/N s"):
        trajcsv.sample_rate(r, p)


def test_read_csv_errors(tmp_path: Path) -> None:
    p = tmp_path / "t.csv"
    p.write_text("")
    with pytest.raises(TrajectoryError, match="empty file"):
        trajcsv.read_csv(p)
    p.write_text(",".join(trajcsv.HEADER) + "\n0,1,2,3,4,5,6,7,8,9\n0.002,1,2,3,4,5,6,7,8\n")
    with pytest.raises(TrajectoryError, match=r"t.csv:3: 9 fields, expected 10"):
        trajcsv.read_csv(p)
    p.write_text(",".join(trajcsv.HEADER) + "\n0,1,2,3,4,5,6,7,8,x\n")
    with pytest.raises(TrajectoryError, match=r"t.csv:2: not a number"):
        trajcsv.read_csv(p)
    p.write_text(",".join(trajcsv.HEADER) + "\n0,1,2,3,4,5,6,7,8,9\n")
    with pytest.raises(TrajectoryError, match="at least 2"):
        trajcsv.read_csv(p)
    p.write_text(",".join(trajcsv.HEADER) + "\n0,1,2,3,4,5,6,7,8,inf\n0.002,1,2,3,4,5,6,7,8,9\n")
    with pytest.raises(TrajectoryError, match="non-finite psi_ch"):
        trajcsv.read_csv(p)


def test_image_is_what_the_firmware_validates() -> None:
    rows = trajgen.table(0.3)
    image = trajcsv.encode_image(rows, 500)
    assert len(image) == lib.TRAJ_HEADER_BYTES + lib.TRAJ_SAMPLE_BYTES * rows.shape[0]
    tid, h = trajcsv.image_id(image)
    assert h == image[32:64] and tid == int.from_bytes(h[:8], "little")
    assert image[:4] == b"OVFT"
    assert np.frombuffer(image[64:144], "<f8").tolist() == rows[0].tolist()
