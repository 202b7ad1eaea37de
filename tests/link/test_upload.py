"""host upload/status/start/stop/log over real ptys against the firmware link server (native and qemu-arm)."""

from __future__ import annotations

import errno
import os
import signal
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path

import numpy as np
import pytest
import serial

from host._shared import lib
from host.cli import main
from host.link import framing, ops, provenance, trajcsv
from host.link.client import Client
from host.link.errors import PortError, RejectedError, TrajectoryError, VersionMismatchError
from host.link.framing import Reply
from host.link.transport import SerialTransport
from link import trajgen
from link.conftest import QEMU, Firmware
from link.relay import Relay


def image_of(csv: Path) -> bytes:
    """The image the host builds from a CSV (the CSV's rounding included)."""
    return trajcsv.encode_image(trajcsv.read_csv(csv), 500)


def _upload_cli(csv: Path, port: str, capsys: pytest.CaptureFixture[str], *extra: str) -> tuple[int, str]:
    rc = main(["upload", str(csv), "--port", port, "--quiet", *extra])
    out = capsys.readouterr()
    return rc, out.out + out.err


def test_upload_status_start_log(
    firmware: Firmware, line: Relay, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rows = trajgen.table(1.0)
    csv = trajgen.write(tmp_path / "t.csv", rows)
    rc, out = _upload_cli(csv, line.host_path, capsys)
    assert rc == 0, out
    image = image_of(csv)
    assert firmware.stored() == image  # byte for byte on "disk"
    tid, _ = trajcsv.image_id(image)
    assert f"stored trajectory {tid:016x}" in out
    assert main(["status", "--port", line.host_path]) == 0
    out = capsys.readouterr().out
    assert f"{tid:016x}" in out and "state:       idle" in out and "faults:      none" in out
    assert main(["start", "--port", line.host_path]) == 0
    with ops.session(line.host_path, 115200) as c:
        for _ in range(3000):  # the run ends after 50 ms of harness cycles; only a dead loop exhausts this
            if ops.log_info(c)[2]:
                break
            time.sleep(0.01)
    log = tmp_path / "run.csv"
    assert main(["log", "--port", line.host_path, "-o", str(log), "--quiet"]) == 0
    text = log.read_text().splitlines()
    assert text[0].startswith("cycle,t,sample,x_ref,y_ref,psi_ref,x_g,y_g,psi_g")
    head = provenance.parse(text)
    # the flown trajectory named in the header; uploaded without provenance: its fields empty
    assert head["traj_sha"] == image[32:64].hex()
    assert all(head[k] == "" for k in provenance.META_FIELDS)
    assert len([ln for ln in text if not ln.startswith("#")]) == rows.shape[0] + 1
    assert main(["stop", "--port", line.host_path]) == 0


@pytest.mark.skipif(QEMU is None, reason="qemu-arm not installed")
def test_upload_to_arm_build_under_qemu(
    harnesses: dict[str, Path], line: Relay, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with Firmware(harnesses["arm"], True, line.fw_path, tmp_path) as fw:
        rows = trajgen.table(1.0, phase=0.7)
        csv = trajgen.write(tmp_path / "t.csv", rows)
        rc, out = _upload_cli(csv, line.host_path, capsys)
        assert rc == 0, out
        assert fw.stored() == image_of(csv)


def test_csv_rejected_before_sending(
    firmware: Firmware, line: Relay, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    good = trajgen.table(0.5)
    cases: dict[str, tuple[np.ndarray | str, str]] = {}
    r = good.copy()
    r[10, 0] = r[9, 0]
    cases["monotonic"] = (r, "not increasing")
    r = good.copy()
    r[10, 0] += 1e-4
    cases["uniform"] = (r, "not uniform")
    r = good.copy()
    r[5, 4] = np.nan
    cases["finite"] = (r, "non-finite theta1")
    cases["rate"] = (trajgen.table(0.5, rate=250), "250 Hz but the firmware's control rate is 500 Hz")
    r = good.copy()
    r[:, 6] -= 2.5
    cases["limit"] = (r, "outside the joint limits")
    cases["velocity"] = (trajgen.table(0.3, amplitude=0.6), "rad/s at t = ")
    r = good.copy()
    r[0, 1] += 0.1
    cases["start"] = (r, "start pose inconsistent")
    cases["header"] = ("t,x,y,psi,theta1,theta2,theta3,x_ch,y_ch\n0,1,2,3,4,5,6,7,8\n", "header is")
    for name, (data, msg) in cases.items():
        p = tmp_path / f"{name}.csv"
        if isinstance(data, str):
            p.write_text(data)
        else:
            trajgen.write(p, data)
        rc, out = _upload_cli(p, line.host_path, capsys)
        assert rc == 2, (name, out)
        assert msg in out, (name, out)
        assert firmware.stored() is None, name  # nothing was sent


def test_firmware_revalidates(firmware: Firmware, line: Relay) -> None:
    """An image that bypasses the host's checks (wrong rate) is refused by the firmware; nothing stored."""
    image = trajcsv.encode_image(trajgen.table(0.5, rate=250), 250)
    with ops.session(line.host_path, 115200) as c, pytest.raises(RejectedError) as exc:
        ops.upload(c, image)
    assert exc.value.code == lib.LINK_E_INVALID and "rate" in exc.value.reason
    bad = bytearray(trajcsv.encode_image(trajgen.table(0.5), 500))
    bad[200] ^= 1  # sample bytes changed after hashing: the image's own hash fails
    with ops.session(line.host_path, 115200) as c, pytest.raises(RejectedError) as exc:
        ops.upload(c, bytes(bad))
    assert exc.value.code == lib.LINK_E_INVALID and "SHA" in exc.value.reason.upper()
    assert firmware.stored() is None


def test_not_replaced_while_executing(
    firmware: Firmware, line: Relay, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    long = trajgen.table(40.0, amplitude=0.5)  # 20001 samples: ~1 s in the 20x harness
    rc, out = _upload_cli(trajgen.write(tmp_path / "long.csv", long), line.host_path, capsys)
    assert rc == 0, out
    before = firmware.stored()
    assert main(["start", "--port", line.host_path]) == 0
    capsys.readouterr()
    assert main(["log", "--port", line.host_path, "-o", str(tmp_path / "partial.csv"), "--quiet"]) == 0
    assert "still in progress" in capsys.readouterr().err
    rc, out = _upload_cli(trajgen.write(tmp_path / "new.csv", trajgen.table(0.5)), line.host_path, capsys)
    assert rc == 1 and "executing" in out and "host stop" in out, out
    image = trajcsv.encode_image(trajgen.table(0.5), 500)
    with ops.session(line.host_path, 115200) as c:  # the firmware itself refuses, too
        with pytest.raises(RejectedError) as exc:
            ops.upload(c, image)
        assert exc.value.code == lib.LINK_E_BUSY
    assert firmware.stored() == before
    assert main(["stop", "--port", line.host_path]) == 0
    rc, out = _upload_cli(tmp_path / "new.csv", line.host_path, capsys)
    assert rc == 0, out


def test_port_errors(line: Relay, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    csv = trajgen.write(tmp_path / "t.csv", trajgen.table(0.5))
    rc, out = _upload_cli(csv, "/dev/ttyNOSUCH7", capsys)
    assert rc == 1 and "does not exist" in out and "plugged in" in out
    with pytest.raises(PortError) as exc:
        SerialTransport("/dev/ttyNOSUCH7")
    assert exc.value.errno == errno.ENOENT
    holder = serial.Serial(line.host_path, exclusive=True)
    try:
        rc, out = _upload_cli(csv, line.host_path, capsys)
        assert rc == 1 and "busy" in out, out
    finally:
        holder.close()
    # nobody at the other end: bounded retries, then advice
    t0 = time.monotonic()
    rc, out = _upload_cli(csv, line.host_path, capsys, "--retries", "2")
    assert rc == 1 and "no answer from the firmware" in out, out
    assert time.monotonic() - t0 < 5


def test_version_mismatch(firmware: Firmware, line: Relay) -> None:
    t = SerialTransport(line.host_path)
    try:
        c = Client(t)
        seq = c._next_seq()
        t.write(framing.hello(seq, 1234, version=framing.PROTO_VERSION + 1))
        deadline = time.monotonic() + 2
        replies: list[Reply] = []
        while not replies and time.monotonic() < deadline:
            replies = c.dec.feed(t.read(0.1))
        assert replies and replies[0].type == lib.LINK_T_ERROR
        assert replies[0].fields["code"] == lib.LINK_E_VERSION
        # the refused HELLO opened no session: the next request is not processed
        t.write(framing.simple(lib.LINK_T_START, seq + 1))
        deadline, replies = time.monotonic() + 30, []
        while not replies and time.monotonic() < deadline:
            replies = c.dec.feed(t.read(0.1))
        assert replies and replies[0].type == lib.LINK_T_ERROR
        assert replies[0].fields["code"] == lib.LINK_E_NO_SESSION, replies[0].fields
        # and the client turns it into the actionable error
        orig = framing.hello
        try:
            framing.hello = lambda s, n, version=framing.PROTO_VERSION + 1: orig(s, n, version)  # type: ignore[assignment]
            with pytest.raises(VersionMismatchError) as exc:
                Client(t).connect()
            assert "update" in str(exc.value)
        finally:
            framing.hello = orig
    finally:
        t.close()


def test_hello_reports_the_configured_joint_limits(firmware: Firmware, line: Relay) -> None:
    with ops.session(line.host_path, 115200) as c:
        info = c.info
    assert info["limits_known"], info
    for lo, hi, vmax in zip(info["joint_min"], info["joint_max"], info["joint_vmax"], strict=True):
        assert lo < 0.0 < hi and vmax > 0.0  # the harness's configuration defaults (firmware/config.c)


def test_request_before_hello_and_after_restart(firmware: Firmware, line: Relay) -> None:
    with ops.session(line.host_path, 115200) as c:
        ops.status(c)
        firmware.kill()
        firmware.start()  # restarted firmware has no session: clear error, no silent misbehaviour
        with pytest.raises(Exception) as exc:
            ops.status(c)
        assert "restarted" in str(exc.value)


def test_no_session_leaks_tmp(firmware: Firmware, line: Relay, tmp_path: Path) -> None:
    """A killed firmware leaves at most a candidate file, which the next start removes."""
    cand = Path(str(firmware.traj) + ".tmp")
    cand.write_bytes(b"half written")
    firmware.kill()
    firmware.start()
    assert not cand.exists()
    assert os.path.exists(firmware.work)


def test_latched_faults_block_start_until_reset(
    harnesses: dict[str, Path], line: Relay, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with Firmware(harnesses["native"], False, line.fw_path, tmp_path, ("500", "0x110")):
        csv = trajgen.write(tmp_path / "t.csv", trajgen.table(0.5))
        rc, out = _upload_cli(csv, line.host_path, capsys)  # replacing is allowed while faulted
        assert rc == 0, out
        assert main(["status", "--port", line.host_path]) == 1  # faults latched
        out = capsys.readouterr().out
        assert (
            "state:       fault" in out
            and "vision, joint_velocity latched" in out
            and "--reset-faults" in out
        )
        assert main(["start", "--port", line.host_path]) == 1
        err = capsys.readouterr().err
        assert "firmware refused START" in err and "reset" in err, err
        assert main(["stop", "--port", line.host_path, "--reset-faults"]) == 0
        assert "state idle" in capsys.readouterr().out
        assert main(["start", "--port", line.host_path]) == 0


def test_firmware_refuses_protocol_violations(firmware: Firmware, line: Relay) -> None:
    """The firmware's own checks, driven below the host's safeguards: size, offsets, completeness, hash."""
    image = image_of(trajgen.write(firmware.work / "t.csv", trajgen.table(0.5)))
    sha = framing.sha256(image)

    def refused(c: Client, build: Callable[[int], bytes], code: int) -> str:
        with pytest.raises(RejectedError) as exc:
            c.request(build, "test")
        assert exc.value.code == code, exc.value
        return exc.value.reason

    with ops.session(line.host_path, 115200) as c:
        too_big = lib.TRAJ_MAX_BYTES + 1
        assert "maximum" in refused(c, lambda s: framing.upload_begin(s, too_big, sha), lib.LINK_E_TOO_LARGE)
        refused(c, lambda s: framing.upload_chunk(s, 0, image[:100]), lib.LINK_E_NO_UPLOAD)
        c.request(lambda s: framing.upload_begin(s, len(image), sha), "BEGIN")
        c.request(lambda s: framing.upload_chunk(s, 0, image[:1024]), "CHUNK")
        assert "expected 1024" in refused(
            c, lambda s: framing.upload_chunk(s, 2048, image[2048:3072]), lib.LINK_E_OFFSET
        )
        c.request(lambda s: framing.upload_begin(s, len(image), sha), "BEGIN")
        c.request(lambda s: framing.upload_chunk(s, 0, image[:1024]), "CHUNK")
        assert "of" in refused(c, lambda s: framing.upload_commit(s, sha), lib.LINK_E_INCOMPLETE)
        wrong = bytes(32)
        c.request(lambda s: framing.upload_begin(s, len(image), wrong), "BEGIN")
        for o in range(0, len(image), 1024):
            piece = image[o : o + 1024]
            c.request(partial(framing.upload_chunk, offset=o, data=piece), "CHUNK")
        refused(c, lambda s: framing.upload_commit(s, wrong), lib.LINK_E_HASH)
        c.request(lambda s: framing.simple(lib.LINK_T_UPLOAD_ABORT, s), "ABORT")
        refused(c, lambda s: framing.upload_commit(s, sha), lib.LINK_E_NO_UPLOAD)
        st = ops.status(c)
        assert not st["has_traj"] and not st["upload_active"]
    assert firmware.stored() is None


def test_upload_while_the_loop_boots(
    harnesses: dict[str, Path], line: Relay, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Drives not up yet: the image is stored and confirmed, and taken over by the loop once it is idle."""
    with Firmware(harnesses["native"], False, line.fw_path, tmp_path, ("500", "boot")) as fw:
        csv = trajgen.write(tmp_path / "t.csv", trajgen.table(0.5))
        rc, out = _upload_cli(csv, line.host_path, capsys)
        assert rc == 0 and "still booting" in out, out
        assert fw.stored() == image_of(csv)
        rc, out = _upload_cli(
            trajgen.write(tmp_path / "u.csv", trajgen.table(0.5, phase=1)), line.host_path, capsys
        )
        assert rc == 1 and "not yet taken over" in out, out
        assert fw.proc is not None
        fw.proc.send_signal(signal.SIGUSR1)  # the drives come up: the loop takes the stored image over
        tid, _ = trajcsv.image_id(image_of(csv))
        with ops.session(line.host_path, 115200) as c:
            for _ in range(3000):  # 1 ms cycles of the harness; only a dead loop exhausts this
                st = ops.status(c)
                if st["has_traj"] and st["state"] == lib.FW_STATE_IDLE:
                    break
                time.sleep(0.01)
        assert st["traj_id"] == tid and st["state"] == lib.FW_STATE_IDLE, st


def test_largest_trajectory(firmware: Firmware, line: Relay) -> None:
    """TRAJ_MAX_SAMPLES samples (4.8 MB, 120 s at 500 Hz) go through; the host refuses one sample more."""
    rows = trajgen.table((lib.TRAJ_MAX_SAMPLES - 1) / 500, amplitude=0.5)
    assert rows.shape[0] == lib.TRAJ_MAX_SAMPLES
    image = trajcsv.encode_image(rows, 500)
    assert len(image) == lib.TRAJ_MAX_BYTES
    with ops.session(line.host_path, 921600) as c:
        ops.upload(c, image)
    assert firmware.stored() == image
    big = trajgen.write(firmware.work / "big.csv", trajgen.table(lib.TRAJ_MAX_SAMPLES / 500, amplitude=0.5))
    with pytest.raises(TrajectoryError, match="at most 60000"):
        trajcsv.read_csv(big)
