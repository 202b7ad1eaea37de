"""Fault injection on the byte stream: exact trajectory stored, or a clear error with the old one kept."""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest

from host.link import ops, trajcsv
from host.link.errors import LinkError
from link import trajgen
from link.conftest import QEMU, Firmware
from link.relay import Faults, Relay

TRIALS = int(os.environ.get("LINK_FAULT_TRIALS", "6"))

# Per byte (bitflip/drop/dup) or per frame (truncate/garbage/reorder), on both directions.
KINDS: dict[str, dict[str, float]] = {
    "bitflip": {"bitflip": 3e-4},
    "drop": {"drop": 3e-4},
    "dup": {"dup": 3e-4},
    "truncate": {"truncate": 0.05},
    "garbage": {"garbage": 0.1},
    "reorder": {"reorder": 0.08},
    "mixed": {"bitflip": 1e-4, "drop": 1e-4, "dup": 1e-4, "truncate": 0.02, "garbage": 0.03, "reorder": 0.03},
    # beyond what retransmission can carry: must end in a clear error with the previous trajectory kept
    "heavy": {"bitflip": 1e-3, "truncate": 0.15, "garbage": 0.2, "reorder": 0.2},
}

SUMMARY: dict[str, dict[str, int]] = {}


def _set(f: Faults, spec: dict[str, float]) -> None:
    for k in ("bitflip", "drop", "dup", "truncate", "garbage", "reorder"):
        setattr(f, k, spec.get(k, 0.0))


def _clean_upload(line: Relay, image: bytes) -> None:
    _set(line.to_fw, {})
    _set(line.to_host, {})
    with ops.session(line.host_path, 115200) as c:
        ops.upload(c, image)


@pytest.mark.parametrize("kind", list(KINDS))
def test_upload_under_faults(kind: str, firmware: Firmware, line: Relay, tmp_path: Path) -> None:
    images = [trajcsv.encode_image(trajgen.table(0.5, phase=0.1 * i), 500) for i in range(2)]
    _clean_upload(line, images[0])
    outcome = {"stored": 0, "error": 0}
    errors: list[str] = []
    for trial in range(TRIALS if kind != "heavy" else max(2, TRIALS // 3)):
        old, new = images[trial % 2], images[(trial + 1) % 2]
        assert firmware.stored() == old  # (ensured at the end of the previous trial)
        _set(line.to_fw, KINDS[kind])
        _set(line.to_host, KINDS[kind])
        try:
            with ops.session(line.host_path, 115200, retries=6) as c:
                res = ops.upload(c, new)
            assert res.image_hash == new[32:64]
            assert firmware.stored() == new  # exactly the new trajectory, byte for byte
            outcome["stored"] += 1
        except LinkError as exc:
            msg = str(exc)
            assert len(msg) > 20, msg  # an actionable message, not a bare code
            on_disk = firmware.stored()
            if "UPLOAD_COMMIT" in msg:
                assert on_disk in (old, new)  # the commit's answer was lost: one complete version
            else:
                assert on_disk == old, msg  # previous intact
            outcome["error"] += 1
            errors.append(msg)
        _set(line.to_fw, {})
        _set(line.to_host, {})
        if firmware.stored() != new:
            _clean_upload(line, new)
    SUMMARY[kind] = outcome
    print(f"faults {kind}: {outcome}, injected to fw {line.to_fw.counts}, to host {line.to_host.counts}")
    for msg in errors[:2]:
        print(f"  error: {msg}")
    if kind != "heavy":
        assert outcome["stored"] >= TRIALS - 1, outcome  # retransmission copes with moderate noise


def test_temporary_stall_recovers(firmware: Firmware, line: Relay) -> None:
    image = trajcsv.encode_image(trajgen.table(0.5), 500)
    line.to_host.stall_after = time.monotonic() - line.t0 + 0.3  # replies held for 1 s mid-upload
    line.to_host.stall_for = 1.0
    with ops.session(line.host_path, 115200) as c:
        ops.upload(c, image)
    assert firmware.stored() == image


def test_stalled_peer_gives_clear_error(firmware: Firmware, line: Relay) -> None:
    old = trajcsv.encode_image(trajgen.table(0.5), 500)
    _clean_upload(line, old)
    new = trajcsv.encode_image(trajgen.table(0.5, phase=1.0), 500)
    t0 = time.monotonic()
    with ops.session(line.host_path, 115200, retries=3) as c:
        line.to_host.stall_after = time.monotonic() - line.t0  # firmware's answers stop for good
        line.to_host.stall_for = 1e9
        with pytest.raises(LinkError) as exc:
            ops.upload(c, new)
    assert "no acknowledgement" in str(exc.value) or "no answer" in str(exc.value)
    assert time.monotonic() - t0 < 15  # bounded
    assert firmware.stored() == old


@pytest.mark.skipif(QEMU is None, reason="qemu-arm not installed")
def test_arm_build_under_faults(harnesses: dict[str, Path], line: Relay, tmp_path: Path) -> None:
    """The cross-built link server under qemu-arm behind the same noisy line."""
    with Firmware(harnesses["arm"], True, line.fw_path, tmp_path) as fw:
        images = [trajcsv.encode_image(trajgen.table(0.5, phase=0.2 * i), 500) for i in range(2)]
        _clean_upload(line, images[0])
        stored = 0
        for trial in range(3):
            new = images[(trial + 1) % 2]
            _set(line.to_fw, KINDS["mixed"])
            _set(line.to_host, KINDS["mixed"])
            try:
                with ops.session(line.host_path, 115200, retries=6) as c:
                    ops.upload(c, new)
                stored += 1
                assert fw.stored() == new
            except LinkError:
                assert fw.stored() in (images[trial % 2], new)
            _set(line.to_fw, {})
            _set(line.to_host, {})
            if fw.stored() != new:
                _clean_upload(line, new)
        assert stored >= 2
