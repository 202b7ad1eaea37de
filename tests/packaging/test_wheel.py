"""The package as a user gets it: sdist -> wheel (the cffi extension built by the backend) -> a fresh venv
that plans the paper scenario with the installed `ovf-host`, outside the repository."""

from __future__ import annotations

import csv
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import host

ROOT = Path(__file__).resolve().parents[2]
# A bound against a hang only (pip resolving against an unreachable index), not a speed target.
HANG_S = 1800


def run(cmd: list[str], cwd: Path, env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    r = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=HANG_S)
    assert r.returncode == 0, f"{' '.join(cmd)} -> {r.returncode}\n{r.stdout}\n{r.stderr}"
    return r


def test_wheel_installs_in_a_fresh_venv_and_plans_the_paper_scenario(tmp_path: Path) -> None:
    # Nothing of the repository's venv or source tree may leak into the fresh one.
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONHOME")}
    dist = tmp_path / "dist"
    # The sdist first, and the wheel built from it alone: proves the sdist carries every C file the
    # extension needs. No build isolation: the build requirements are this venv's (dev extra).
    run(
        [sys.executable, "-m", "build", "--no-isolation", "--sdist", "--outdir", str(dist), str(ROOT)],
        ROOT,
        env,
    )
    (sdist,) = sorted(dist.glob("*.tar.gz"))
    run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "-q",
            "--no-build-isolation",
            "--no-deps",
            "-w",
            str(dist),
            str(sdist),
        ],
        tmp_path,
        env,
    )
    (wheel,) = dist.glob("ovf_host-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    for pkg in ("host/commands/plan.py", "host/link/ops.py", "host/plan/planner.py", "hil/sim.py"):
        assert pkg in names, f"{pkg} missing from {wheel.name}"
    assert any(n.startswith("host/_shared") and n.endswith(".so") for n in names), "no cffi extension"
    assert not any(n.endswith((".c", ".h")) for n in names), "C sources installed with the package"

    venv = tmp_path / "venv"
    run([sys.executable, "-m", "venv", str(venv)], tmp_path, env)
    run([str(venv / "bin/python"), "-m", "pip", "install", "-q", str(wheel)], tmp_path, env)
    work = tmp_path / "work"
    work.mkdir()
    where = run(
        [str(venv / "bin/python"), "-c", "import host, host._shared; print(host.__file__)"], work, env
    )
    assert Path(where.stdout.strip()).is_relative_to(venv), where.stdout

    for name in ("host", "ovf-host"):
        v = run([str(venv / "bin" / name), "--version"], work, env)
        assert v.stdout.split()[-1] == host.__version__
    run([str(venv / "bin/ovf-host"), "plan", str(ROOT / "scenarios/paper.toml"), "-o", "traj.csv"], work, env)
    with (work / "traj.csv").open(newline="") as f:
        lines = f.read().splitlines()
    rows = list(csv.reader(lines))  # a plain CSV: the column line and numbers only
    # the installed planner names itself and the scenario in the provenance sidecar
    meta = (work / "traj.csv.meta").read_text().splitlines()
    assert f"planner: ovf-host {host.__version__}" in meta and "scenario: paper" in meta
    # Section 4.2: a 16 s manoeuvre re-timed at the firmware's 500 Hz.
    assert rows[0][:4] == ["t", "x", "y", "psi"]
    assert abs(float(rows[-1][0]) - 16.0) < 1e-9 and len(rows) - 1 == 8001
