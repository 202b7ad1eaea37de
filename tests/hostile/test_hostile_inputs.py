"""Every class of malformed input to the host CLI: one line naming it, exit 2, no traceback, no file."""

from __future__ import annotations

import os
import stat
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from host.plan import csvout

ROOT = Path(__file__).resolve().parents[2]
PAPER = (ROOT / "scenarios" / "paper.toml").read_text()
GOOD_CSV = "t,x,y,psi,theta1,theta2,theta3,x_ch,y_ch,psi_ch\n" + "".join(
    f"{i / 500:.9f},1,0.5,0,1.4,-2.08,-0.89,0.2,0.7,0\n" for i in range(5)
)
LOG_HEADER = "t,state,x_ref,y_ref,psi_ref,x_g,y_g,psi_g,x_ch,y_ch,psi_ch,theta1,theta2,theta3\n"


def _paper_with(old: str, new: str) -> str:
    assert old in PAPER
    return PAPER.replace(old, new, 1)


def _obstacles(n: int) -> str:
    one = "\n[[obstacles]]\ncenter = [{x}, 3.0]\nwidth = 0.05\nheight = 0.05\nangle_deg = 0\n"
    return PAPER + "".join(one.format(x=0.1 * k) for k in range(n))


@dataclass
class Case:
    """argv with {d} for the case's folder; files to create there; the words the message must hold."""

    name: str
    argv: list[str]
    files: dict[str, str | bytes] = field(default_factory=dict)
    says: str = ""
    absent: tuple[str, ...] = ("out.csv",)


CASES = [
    Case("toml-deep-nesting", ["plan", "{d}/s.toml", "-o", "{d}/out.csv"],
         {"s.toml": "a = " + "[" * 50000 + "]" * 50000 + "\n"}, "nested"),
    Case("toml-int-too-large-for-float", ["plan", "{d}/s.toml", "-o", "{d}/out.csv"],
         {"s.toml": _paper_with("duration = 16.0", "duration = 1" + "0" * 400)}, "duration"),
    Case("toml-int-beyond-int-digits", ["plan", "{d}/s.toml", "-o", "{d}/out.csv"],
         {"s.toml": _paper_with("duration = 16.0", "duration = 1" + "0" * 5000)}, "s.toml"),
    Case("duration-1e9", ["plan", "{d}/s.toml", "-o", "{d}/out.csv"],
         {"s.toml": _paper_with("duration = 16.0", "duration = 1e9")}, "samples"),
    Case("duration-1e308", ["plan", "{d}/s.toml", "-o", "{d}/out.csv"],
         {"s.toml": _paper_with("duration = 16.0", "duration = 1e308")}, "samples"),
    Case("rate-1e7", ["plan", "{d}/s.toml", "-o", "{d}/out.csv", "--rate", "1e7"], {"s.toml": PAPER}, "rate"),
    Case("rate-nan", ["plan", "{d}/s.toml", "-o", "{d}/out.csv", "--rate", "nan"], {"s.toml": PAPER}, "rate"),
    Case("rate-zero", ["plan", "{d}/s.toml", "-o", "{d}/out.csv", "--rate", "0"], {"s.toml": PAPER}, "rate"),
    Case("plot-unsupported-extension", ["plan", "{d}/s.toml", "-o", "{d}/out.csv", "--plot", "{d}/x.xyz"],
         {"s.toml": PAPER}, ".xyz"),
    Case("scenario-not-utf8", ["plan", "{d}/s.toml", "-o", "{d}/out.csv"],
         {"s.toml": PAPER.encode() + b"# \xff\xfe\n"}, "s.toml"),
    Case("obstacles-beyond-the-planner", ["plan", "{d}/s.toml", "-o", "{d}/out.csv"],
         {"s.toml": _obstacles(9)}, "obstacles"),
    Case("upload-csv-not-utf8", ["upload", "{d}/t.csv", "--port", "{d}/none"],
         {"t.csv": GOOD_CSV.encode() + b"0.01,\xff,0,0,0,0,0,0,0,0\n"}, "t.csv"),
    Case("upload-csv-long-field", ["upload", "{d}/t.csv", "--port", "{d}/none"],
         {"t.csv": GOOD_CSV + "1" * 200000 + ",0,0,0,0,0,0,0,0,0\n"}, "t.csv"),
    Case("upload-config-not-utf8", ["upload", "{d}/t.csv", "--port", "{d}/none", "--config", "{d}/c.conf"],
         {"t.csv": GOOD_CSV, "c.conf": b"rate_hz = 500 # \xff\xfe\nlog_dir = \xff\n"}, "line 1: not UTF-8"),
    Case("upload-config-duplicate-key", ["upload", "{d}/t.csv", "--port", "{d}/none", "--config",
         "{d}/c.conf"], {"t.csv": GOOD_CSV, "c.conf": "rate_hz = 0500\nrate_hz = 500\n"}, "line 2"),
    Case("upload-retries-negative", ["upload", "{d}/t.csv", "--port", "{d}/none", "--retries", "-5"],
         {"t.csv": GOOD_CSV}, "--retries"),
    Case("upload-baud-zero", ["upload", "{d}/t.csv", "--port", "{d}/none", "--baud", "0"],
         {"t.csv": GOOD_CSV}, "--baud"),
    Case("status-retries-negative", ["status", "--port", "{d}/none", "--retries", "-5"], {}, "--retries"),
    Case("start-baud-zero", ["start", "--port", "{d}/none", "--baud", "0"], {}, "--baud"),
    Case("plot-output-extension", ["plot", "{d}/run.csv", "-o", "{d}/x.xyz"],
         {"run.csv": LOG_HEADER + "0,3" + ",0" * 12 + "\n0.002,3" + ",0" * 12 + "\n"}, ".xyz", ("x.xyz",)),
    Case("plot-log-not-utf8", ["plot", "{d}/run.csv", "-o", "{d}/p.png"],
         {"run.csv": LOG_HEADER.encode() + b"0,\xff\n"}, "run.csv", ("p.png",)),
    Case("plot-log-long-field", ["plot", "{d}/run.csv", "-o", "{d}/p.png"],
         {"run.csv": LOG_HEADER + "1" * 200000 + "\n"}, "run.csv", ("p.png",)),
    Case("plot-reference-other-header",
         ["plot", "{d}/run.csv", "--reference", "{d}/ref.csv", "-o", "{d}/p.png"],
         {"run.csv": LOG_HEADER + "0,3" + ",0" * 12 + "\n0.002,3" + ",0" * 12 + "\n",
          "ref.csv": "a,b\n1,2\n"}, "ref.csv", ("p.png",)),
]  # fmt: skip


def run_host(argv: list[str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "host.cli", *argv],
        capture_output=True,
        text=True,
        errors="replace",
        cwd=ROOT,
        check=False,
    )


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_malformed_input_is_one_line_exit_2_nothing_written(case: Case, tmp_path: Path) -> None:
    for name, content in case.files.items():
        p = tmp_path / name
        if isinstance(content, bytes):
            p.write_bytes(content)
        else:
            p.write_text(content)
    r = run_host([a.replace("{d}", str(tmp_path)) for a in case.argv])
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert "Traceback" not in r.stderr, r.stderr[-2000:]
    assert r.returncode == 2, (r.returncode, r.stderr[-500:])
    usage = [ln for ln in lines if not ln.startswith("usage:") and not ln.startswith(" ")]
    assert len(usage) == 1, lines
    assert case.says in usage[0], usage[0]
    for name in case.absent:
        assert not (tmp_path / name).exists(), f"{name} written although the input was refused"
    assert not [p.name for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_csv_written_with_the_users_umask(tmp_path: Path) -> None:
    old = os.umask(0o022)
    try:
        csvout.write(tmp_path / "t.csv", np.zeros((2, 10)))
        csvout.write(tmp_path / "t.csv", np.zeros((3, 10)))  # replacing keeps the umask too
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "t.csv").stat().st_mode) == 0o644


def test_upload_runs_the_firmwares_commit_check_offline(tmp_path: Path) -> None:
    from host import dynamics
    from host.commands import upload
    from host.link.errors import TrajectoryError

    # 1 s at rest-to-rest on a cosine bump, the gripper from the forward kinematics of q
    p, n = dynamics.Params(), 501
    table = np.empty((n, 10))
    for i in range(n):
        s = 0.5 - 0.5 * np.cos(np.pi * i / (n - 1))
        q = [0.2, 0.7, 0.0, 1.405 + 0.2 * s, -2.086 - 0.1 * s, -0.89]
        g = dynamics.gripper_pose(p, q)
        table[i] = (i / 500, g[0], g[1], g[2], q[3], q[4], q[5], q[0], q[1], q[2])
    upload.check_meaning(table, 500, None, tmp_path / "t.csv")  # consistent: accepted
    off = table.copy()
    off[:, 2] += 0.5  # the gripper reference 0.5 m off the joints' kinematics
    with pytest.raises(TrajectoryError, match=r"t\.csv:2: sample 0: gripper reference inconsistent"):
        upload.check_meaning(off, 500, None, tmp_path / "t.csv")
