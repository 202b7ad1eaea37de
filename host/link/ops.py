"""What the link commands do: open a session, upload with read-back, status, start/stop, fetch the run log."""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

from host import env
from host._shared import lib
from host.link import framing
from host.link.client import Client, Progress
from host.link.errors import IntegrityError, LinkError, NoAnswerError, ProtocolError
from host.link.transport import SerialTransport

DEFAULT_PORT = env.DEFAULT_PORT
DEFAULT_BAUD = env.DEFAULT_BAUD
# Slowest expected storage on the board (SD card: write, fsync, read-back, validation):
# sets the COMMIT timeout.
COMMIT_BYTES_PER_S = 200_000


def add_link_args(p: argparse.ArgumentParser) -> None:
    """--port/--baud/--retries, shared by every command that talks to the firmware."""
    # Defaults resolved when the command runs (session_from), so the help shows where they come from.
    p.add_argument("--port", help=f"serial device (default: $OVF_PORT, else {DEFAULT_PORT})")
    p.add_argument("--baud", type=_baud, help=f"line rate in baud (default: $OVF_BAUD, else {DEFAULT_BAUD})")
    p.add_argument("--retries", type=int, default=8, help="retransmissions before giving up (default 8)")


@contextmanager
def session(port: str, baud: int, retries: int = 8) -> Iterator[Client]:
    t = SerialTransport(port, baud)
    try:
        c = Client(t, retries=retries)
        c.connect()
        yield c
    finally:
        t.close()


def _baud(text: str) -> int:
    try:
        return env.parse_baud(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


@contextmanager
def session_from(args: argparse.Namespace) -> Iterator[Client]:
    """The session of a command's --port/--baud/--retries; the port and rate it used stay in args."""
    args.port = args.port or env.port()
    args.baud = args.baud or env.baud()
    with session(args.port, args.baud, args.retries) as c:
        yield c


def status(c: Client) -> dict[str, Any]:
    r = c.request(lambda s: framing.simple(lib.LINK_T_GET_STATUS, s), "GET_STATUS")
    if r.type != lib.LINK_T_STATUS:
        raise ProtocolError(f"unexpected answer {r.name} to GET_STATUS")
    return r.fields


@dataclass(frozen=True)
class UploadResult:
    id: int
    sha: bytes  # SHA-256 of the transferred file
    image_hash: bytes  # the image's embedded hash, as read back from the status
    bytes: int
    retransmissions: int
    pending: bool = False  # stored, but the control loop (still booting) has not taken it over yet


def upload(c: Client, image: bytes, progress: Progress | None = None) -> UploadResult:
    """BEGIN, pipelined CHUNKs, COMMIT (firmware validates + stores atomically), then read-back via STATUS."""
    sha = framing.sha256(image)
    max_bytes = int(c.info.get("max_traj_bytes", len(image)))
    if len(image) > max_bytes:
        raise LinkError(f"trajectory image is {len(image)} bytes; the firmware accepts at most {max_bytes}")
    c.request(lambda s: framing.upload_begin(s, len(image), sha), "UPLOAD_BEGIN")
    chunk = max(1, min(int(c.info.get("chunk_max", framing.CHUNK_MAX)), framing.CHUNK_MAX))
    offsets = list(range(0, len(image), chunk))

    def build(o: int) -> Callable[[int], bytes]:
        return lambda s: framing.upload_chunk(s, o, image[o : o + chunk])

    try:
        c.pipeline(
            [build(o) for o in offsets], "upload", progress, [len(image[o : o + chunk]) for o in offsets]
        )
    except LinkError:
        _abort_quietly(c)
        raise
    want_id = int(lib.traj_id(image[32:64]))
    try:
        # validation, write, fsync, read-back and rename of up to 4.8 MB on the board
        r = c.request(
            lambda s: framing.upload_commit(s, sha),
            "UPLOAD_COMMIT",
            extra_timeout=0.5 + len(image) / COMMIT_BYTES_PER_S,
        )
    except NoAnswerError:
        raise NoAnswerError(
            f"no answer to UPLOAD_COMMIT on {c.t.port}: the firmware holds either its previous trajectory or "
            f"the new one ({want_id:016x}), never a mix; check with `host status`"
        ) from None
    if r.type != lib.LINK_T_COMMITTED:
        raise ProtocolError(f"unexpected answer {r.name} to UPLOAD_COMMIT")
    if r.fields["sha"] != sha or r.fields["id"] != want_id or r.fields["bytes"] != len(image):
        raise IntegrityError(
            f"firmware committed id {r.fields['id']:016x} ({r.fields['bytes']} bytes), sent {want_id:016x} "
            f"({len(image)} bytes): run `host status` and upload again"
        )
    # read-back: the control loop publishes the new image in its next status snapshot
    deadline = time.monotonic() + 2.0
    st = status(c)
    while not (st["has_traj"] and st["traj_id"] == want_id) and time.monotonic() < deadline:
        time.sleep(0.02)
        st = status(c)
    taken_over = st["has_traj"] and st["traj_id"] == want_id and st["traj_sha"] == image[32:64]
    if not taken_over and st["state"] == lib.FW_STATE_BOOT:
        # stored and confirmed by COMMITTED (id + SHA-256); the loop takes images over once the drives are up
        return UploadResult(want_id, sha, image[32:64], len(image), c.retransmissions, pending=True)
    if not taken_over:
        raise IntegrityError(
            f"read-back mismatch: firmware reports trajectory {st['traj_id']:016x}, sent {want_id:016x}: "
            "upload again; if it persists the firmware's storage is faulty"
        )
    return UploadResult(want_id, sha, st["traj_sha"], len(image), c.retransmissions)


def _abort_quietly(c: Client) -> None:
    retries, c.retries = c.retries, 1
    try:
        c.request(lambda s: framing.simple(lib.LINK_T_UPLOAD_ABORT, s), "UPLOAD_ABORT")
    except LinkError:
        pass  # the firmware also drops an upload without traffic after 30 s
    finally:
        c.retries = retries


def command(c: Client, t: int, what: str) -> None:
    """START / STOP / RESET: the firmware answers once its control loop took the command."""
    c.request(lambda s: framing.simple(t, s), what, extra_timeout=1.5)


def fetch_log(c: Client, progress: Progress | None = None) -> tuple[int, bytes, bool]:
    """(run id, bytes, complete) of the telemetry CSV of the last run (complete: the run has ended)."""
    r = c.request(lambda s: framing.simple(lib.LINK_T_LOG_INFO, s), "LOG_INFO")
    size, run, complete = int(r.fields["size"]), int(r.fields["id"]), bool(r.fields["complete"])
    chunk = framing.CHUNK_MAX
    offsets = list(range(0, size, chunk))

    def build(o: int) -> Callable[[int], bytes]:
        return lambda s: framing.log_read(s, o, min(chunk, size - o))

    replies = c.pipeline(
        [build(o) for o in offsets], "log download", progress, [min(chunk, size - o) for o in offsets]
    )
    parts: dict[int, bytes] = {}
    for rep in replies:
        if rep.type == lib.LINK_T_DATA:
            parts[int(rep.fields["offset"])] = rep.fields["data"]
    missing = [o for o in offsets if o not in parts]
    # a cumulatively acknowledged read (its DATA reply lost) is simply read again
    for o in missing:
        rep = c.request(build(o), "LOG_READ")
        parts[o] = rep.fields["data"]
    data = b"".join(parts[o] for o in offsets)
    if len(data) != size:
        raise ProtocolError(f"log download: got {len(data)} of {size} bytes (log changed during download?)")
    return run, data, complete
