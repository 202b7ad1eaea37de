"""Power loss: SIGKILL the firmware at random points of uploads and commits; one valid version survives."""

from __future__ import annotations

import os
import random
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from host._shared import ffi, lib
from host.link import framing, ops, provenance, trajcsv
from host.link.errors import LinkError
from link import trajgen
from link.conftest import Firmware
from link.relay import Relay

TRIALS = int(os.environ.get("LINK_POWERLOSS_TRIALS", "24"))
HANG_GUARD_S = 300.0  # only a hang fails on this: every wait is for an event


def _valid(data: bytes) -> bool:
    h = ffi.new("traj_header *")
    return bool(lib.traj_validate(data, len(data), 500, h) == lib.TRAJ_OK)


def _one_kill(
    trial: int,
    rng: random.Random,
    fw: Firmware,
    line: Relay,
    current: bytes,
    new: bytes,
    meta_of: Callable[[bytes], dict[str, bytes]],
    full: float,
    outcomes: dict[str, int],
) -> bytes:
    """One upload of `new` over `current`, the firmware killed at a point chosen by the trial's kind:
    0 at a random time of transfer and commit, 1 within a few ms of the host sending COMMIT, 2 once
    half the bytes are acknowledged (before the commit: the old one must survive), 3 with the control
    loop stalled, once the firmware says it is handing the stored image to the loop (after the
    rename: the new one must survive). Kinds 2 and 3 are events, not times: both sides of the rename
    are hit however busy the machine is. Returns the trajectory that survived."""
    kind = trial % 4
    halfway, handing_over, commit_sent = threading.Event(), threading.Event(), threading.Event()

    def progress(done: int, total: int) -> None:
        if 2 * done >= total:
            halfway.set()

    def working(stage: str, seconds: float) -> None:
        if stage == framing.stage_name(lib.LINK_STAGE_TAKEOVER):
            handing_over.set()

    def upload() -> None:
        try:
            with ops.session(line.host_path, 921600) as cc:
                orig = cc.request

                def spy(build: Callable[[int], bytes], what: str, extra_timeout: float = 0.0) -> Any:
                    if what == "UPLOAD_COMMIT":
                        cc.base_timeout = 0.05  # resend often: the IN_PROGRESS answers name the stage
                        commit_sent.set()
                    return orig(build, what, extra_timeout)

                cc.request = spy  # type: ignore[method-assign]
                ops.upload(cc, new, progress, meta_of(new), working)
        except LinkError:
            pass  # the firmware was killed under it: expected

    if kind == 3:
        fw.stall()  # the commit waits for the loop to take the image over
    th = threading.Thread(target=upload)
    th.start()
    if kind == 0:
        time.sleep(rng.uniform(0.0, full * 1.05))
    elif kind == 1:
        assert commit_sent.wait(HANG_GUARD_S)
        time.sleep(rng.uniform(0.0, 0.012))
        outcomes["commit-window kills"] += 1
    else:
        assert (halfway if kind == 2 else handing_over).wait(HANG_GUARD_S), f"trial {trial}: no event"
        outcomes["event kills"] += 1
    fw.kill()  # power gone: no cleanup, no atexit, nothing flushed from user space
    on_disk = fw.stored()
    assert on_disk is not None and _valid(on_disk), f"trial {trial}: stored file invalid"
    assert on_disk in (current, new), f"trial {trial}: a mix of versions"
    if kind in (2, 3):
        assert on_disk == (current if kind == 2 else new), f"trial {trial}: killed {kind}, wrong survivor"
    outcomes["new" if on_disk == new else "old"] += 1
    fw.start()  # reboot: the candidate is dropped, the stored trajectory loads
    assert not Path(str(fw.traj) + ".tmp").exists()
    th.join(HANG_GUARD_S)  # the rebooted firmware answers "no session": the host gives up quickly
    assert not th.is_alive()
    # (a kill during the HELLO lets the retried HELLO reach the rebooted firmware, which then
    # legitimately receives the whole upload: read the disk again)
    on_disk = fw.stored()
    assert on_disk is not None and _valid(on_disk) and on_disk in (current, new)
    with ops.session(line.host_path, 921600) as c:
        st = ops.status(c)
        guard = time.monotonic() + HANG_GUARD_S
        while st["cycles"] == 0 and time.monotonic() < guard:  # the rebooted loop's first snapshot
            st = ops.status(c)
    assert st["has_traj"] and st["traj_sha"] == on_disk[32:64]
    # the provenance survived the same crash: the stored trajectory's entry, never the other's
    assert st["scenario"].encode() == meta_of(on_disk)["scenario"], f"trial {trial}: provenance"
    assert st["scenario_sha"] == meta_of(on_disk)["scenario_sha"]
    assert not Path(str(fw.traj) + ".meta.tmp").exists()
    return on_disk


def test_sigkill_during_upload_and_commit(harnesses: dict[str, Path], tmp_path: Path) -> None:
    rng = random.Random(int(os.environ.get("LINK_POWERLOSS_SEED", "5")))
    # 1.5 s at 500 Hz = 60 KB: ~0.7 s of transfer at 921600 baud, then the commit.
    images = [trajcsv.encode_image(trajgen.table(1.5, phase=0.3 * i), 500) for i in range(2)]
    # each image with its own provenance: after every reboot the firmware must report the stored one's
    metas = [
        provenance.Provenance(f"image{i}", f"{i:02x}" * 32, f"planner {i}").upload_fields() for i in range(2)
    ]

    def meta_of(image: bytes) -> dict[str, bytes]:
        return metas[images.index(image)]

    outcomes = {"old": 0, "new": 0, "commit-window kills": 0, "event kills": 0}
    with Relay(baud=921600, turnaround=0.001) as line:
        with Firmware(harnesses["native"], False, f"{line.fw_path}@921600", tmp_path) as fw:
            with ops.session(line.host_path, 921600) as c:
                t0 = time.monotonic()
                ops.upload(c, images[0], meta=metas[0])
                full = time.monotonic() - t0
            current = images[0]
            for trial in range(TRIALS):
                new = images[1] if current == images[0] else images[0]
                current = _one_kill(trial, rng, fw, line, current, new, meta_of, full, outcomes)
    print(f"power loss: {TRIALS} SIGKILLs, survivors {outcomes}")
    assert outcomes["old"] > 0 and outcomes["new"] > 0  # kills landed both before and after the rename
