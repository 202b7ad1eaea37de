"""The rig's inputs, natively before any flight: the plan, a second trajectory, the frozen firmware."""

from __future__ import annotations

import compileall
import dataclasses
import hashlib
import shutil
import sys
import time
from pathlib import Path

import numpy as np

from hil.paths import FW_BIN, REPO, SCENARIO
from hil.rig.runs import HIL_RATE_HZ
from host import cli
from host.link import provenance

TRAJ = "traj.csv"  # the plan every run flies
TRAJ_ALT = "traj-alt.csv"  # the upload-cut drill's second, slower trajectory
FW_COPY = "ovf-fw"  # the binary under test, frozen for this rig run


def log(msg: str) -> None:
    print(f"hil: {msg}", file=sys.stderr, flush=True)


def prepare(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    traj = out / TRAJ
    t0 = time.monotonic()
    rc = cli.main(["plan", str(SCENARIO), "-o", str(traj), "--rate", str(HIL_RATE_HZ)])
    if rc != 0:
        raise SystemExit(f"hil: host plan failed ({rc})")
    log(f"planned {traj} in {time.monotonic() - t0:.1f} s")
    write_slow_variant(traj, out / TRAJ_ALT, 1.25)
    freeze_firmware(out)
    # The guest's root is read-only: byte-compile what it imports now, so it need not compile each time.
    for d in ("hil", "host"):
        compileall.compile_dir(str(REPO / d), quiet=1)


def freeze_firmware(out: Path) -> None:
    """A copy of the firmware under test and its sha256 (the build tree may be rebuilt meanwhile)."""
    if not FW_BIN.is_file():
        raise SystemExit(f"hil: {FW_BIN} not built (make firmware)")
    shutil.copy2(FW_BIN, out / FW_COPY)
    digest = hashlib.sha256((out / FW_COPY).read_bytes()).hexdigest()
    (out / f"{FW_COPY}.sha256").write_text(
        f"{digest}  {FW_BIN.relative_to(REPO) if FW_BIN.is_relative_to(REPO) else FW_BIN}\n"
    )
    log(f"firmware under test: {FW_BIN} sha256 {digest[:16]}...")


def write_slow_variant(src: Path, dst: Path, stretch: float) -> None:
    """The same path flown `stretch` times slower (linear re-sampling): a different valid trajectory,
    with a provenance sidecar of its own (the plan's scenario; its planner marked "slowed")."""
    a = np.loadtxt(src, delimiter=",", skiprows=1)
    t = a[:, 0]
    rate = round(1.0 / (t[1] - t[0]))
    n = round(float(t[-1]) * stretch * rate) + 1
    tn = np.arange(n) / rate
    cols = [tn] + [np.interp(tn / stretch, t, a[:, c]) for c in range(1, a.shape[1])]
    header = src.read_text().splitlines()[0]
    lines = [header] + [f"{r[0]:.9f}," + ",".join(f"{v:.12g}" for v in r[1:]) for r in np.column_stack(cols)]
    dst.write_text("\n".join(lines) + "\n")
    prov, source = provenance.of_csv(src)
    if not prov.known:
        raise SystemExit(f"hil: {src} has no provenance ({source}): plan it with `host plan`")
    slow = dataclasses.replace(prov, planner=f"{prov.planner} slowed {stretch:g}x")
    provenance.sidecar(dst).write_text(slow.sidecar_text(dst.read_bytes()))
