"""Power loss: SIGKILL the firmware at random points of uploads and commits; one valid version survives."""

from __future__ import annotations

import os
import random
import threading
import time
from pathlib import Path

from host._shared import ffi, lib
from host.link import framing, ops, provenance, trajcsv
from host.link.errors import LinkError
from link import trajgen
from link.conftest import Firmware
from link.relay import Relay

TRIALS = int(os.environ.get("LINK_POWERLOSS_TRIALS", "24"))


def _valid(data: bytes) -> bool:
    h = ffi.new("traj_header *")
    return bool(lib.traj_validate(data, len(data), 500, h) == lib.TRAJ_OK)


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

    outcomes = {"old": 0, "new": 0, "commit-window kills": 0}
    with Relay(baud=921600, turnaround=0.001) as line:
        fw = Firmware(harnesses["native"], False, f"{line.fw_path}@921600", tmp_path).start()
        with ops.session(line.host_path, 921600) as c:
            t0 = time.monotonic()
            ops.upload(c, images[0], meta=metas[0])
            full = time.monotonic() - t0
        current = images[0]
        committed_at: list[float] = []
        orig_commit = framing.upload_commit

        def spy(seq: int, sha: bytes) -> bytes:
            committed_at.append(time.monotonic())
            return orig_commit(seq, sha)

        framing.upload_commit = spy
        try:
            for trial in range(TRIALS):
                new = images[1] if current == images[0] else images[0]
                committed_at.clear()
                errors: list[BaseException] = []

                def upload(new: bytes = new, errors: list[BaseException] = errors) -> None:
                    try:
                        with ops.session(line.host_path, 921600, retries=2) as cc:
                            ops.upload(cc, new, meta=meta_of(new))
                    except LinkError as exc:
                        errors.append(exc)

                th = threading.Thread(target=upload)
                start = time.monotonic()
                th.start()
                if trial % 2:
                    # anywhere in the transfer and commit
                    time.sleep(rng.uniform(0.0, full * 1.05))
                else:
                    # inside the commit: within a few ms of the firmware receiving UPLOAD_COMMIT
                    while not committed_at and time.monotonic() - start < full * 3:
                        time.sleep(0.0005)
                    time.sleep(rng.uniform(0.0, 0.012))
                    outcomes["commit-window kills"] += 1
                fw.kill()  # power gone: no cleanup, no atexit, nothing flushed from user space
                on_disk = fw.stored()
                assert on_disk is not None and _valid(on_disk), f"trial {trial}: stored file invalid"
                assert on_disk in (current, new), f"trial {trial}: a mix of versions"
                outcomes["new" if on_disk == new else "old"] += 1
                fw.start()  # reboot: the candidate is dropped, the stored trajectory loads
                assert not Path(str(fw.traj) + ".tmp").exists()
                th.join(timeout=30)  # the rebooted firmware answers "no session": the host gives up quickly
                assert not th.is_alive()
                # (a kill during the HELLO lets the retried HELLO reach the rebooted firmware, which then
                # legitimately receives the whole upload: read the disk again)
                on_disk = fw.stored()
                assert on_disk is not None and _valid(on_disk) and on_disk in (current, new)
                with ops.session(line.host_path, 921600) as c:
                    st = ops.status(c)
                    for _ in range(1000):  # the rebooted loop's first snapshot (a busy machine delays it)
                        if st["has_traj"]:
                            break
                        time.sleep(0.01)
                        st = ops.status(c)
                assert st["has_traj"] and st["traj_sha"] == on_disk[32:64]
                # the provenance survived the same crash: the stored trajectory's entry, never the other's
                assert st["scenario"].encode() == meta_of(on_disk)["scenario"], f"trial {trial}: provenance"
                assert st["scenario_sha"] == meta_of(on_disk)["scenario_sha"]
                assert not Path(str(fw.traj) + ".meta.tmp").exists()
                current = on_disk
        finally:
            framing.upload_commit = orig_commit
            fw.stop()
    print(f"power loss: {TRIALS} SIGKILLs, survivors {outcomes}")
    assert outcomes["old"] > 0 and outcomes["new"] > 0  # kills landed both before and after the rename
