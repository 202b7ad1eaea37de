"""What the link commands do: open a session, upload with read-back, status, start/stop, fetch the run log."""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from host import env
from host._shared import lib
from host.errors import HostError
from host.link import framing
from host.link.client import Client, Progress
from host.link.errors import IntegrityError, LinkError, NoAnswerError, ProtocolError
from host.link.progress import Progress as ProgressLine
from host.link.transport import SerialTransport

DEFAULT_PORT = env.DEFAULT_PORT
DEFAULT_BAUD = env.DEFAULT_BAUD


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


def upload(
    c: Client,
    image: bytes,
    progress: Progress | None = None,
    meta: dict[str, bytes] | None = None,
    working: Callable[[str, float], None] | None = None,
) -> UploadResult:
    """BEGIN (with the provenance fields in meta), pipelined CHUNKs, COMMIT (firmware validates + stores
    atomically with its provenance), then read-back via STATUS. working(stage, seconds) hears the
    firmware's IN_PROGRESS answers while it stores the trajectory."""
    sha = framing.sha256(image)
    max_bytes = int(c.info.get("max_traj_bytes", len(image)))
    if len(image) > max_bytes:
        raise LinkError(f"trajectory image is {len(image)} bytes; the firmware accepts at most {max_bytes}")
    c.request(lambda s: framing.upload_begin(s, len(image), sha, meta), "UPLOAD_BEGIN")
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
        # validation, write, fsync, read-back and rename: the firmware answers IN_PROGRESS meanwhile,
        # however long its storage takes, so no timeout here guesses how fast that is
        if working:
            c.on_in_progress = lambda f: working(framing.stage_name(f["stage"]), f["elapsed_ms"] / 1000)
        r = c.request(lambda s: framing.upload_commit(s, sha), "UPLOAD_COMMIT")
    except NoAnswerError:
        last = c.last_in_progress
        was = (
            f" (it stopped answering while {framing.stage_name(last['stage'])}, "
            f"{last['elapsed_ms'] / 1000:.1f} s into the commit)"
            if last
            else ""
        )
        raise NoAnswerError(
            f"no answer to UPLOAD_COMMIT on {c.t.port}{was}: the firmware holds either its previous "
            f"trajectory or the new one ({want_id:016x}), never a mix; check with `host status`"
        ) from None
    finally:
        c.on_in_progress = None
    if r.type != lib.LINK_T_COMMITTED:
        raise ProtocolError(f"unexpected answer {r.name} to UPLOAD_COMMIT")
    if r.fields["sha"] != sha or r.fields["id"] != want_id or r.fields["bytes"] != len(image):
        raise IntegrityError(
            f"firmware committed id {r.fields['id']:016x} ({r.fields['bytes']} bytes), sent {want_id:016x} "
            f"({len(image)} bytes): run `host status` and upload again"
        )
    st = _read_back(c, want_id)
    taken_over = st["has_traj"] and st["traj_id"] == want_id and st["traj_sha"] == image[32:64]
    if not taken_over and st["state"] == lib.FW_STATE_BOOT:
        # stored and confirmed by COMMITTED (id + SHA-256); the loop takes images over once the drives are up
        return UploadResult(want_id, sha, image[32:64], len(image), c.retransmissions, pending=True)
    if not taken_over:
        raise IntegrityError(
            f"read-back mismatch: firmware reports trajectory {st['traj_id']:016x}, sent {want_id:016x}: "
            "upload again; if it persists the firmware's storage is faulty"
        )
    if meta is not None:
        got = {k: st[k].encode() if isinstance(st[k], str) else st[k] for k in meta}
        if got != meta:
            raise IntegrityError(
                f"read-back mismatch: the firmware stored the provenance {got}, sent {meta}: upload again"
            )
    return UploadResult(want_id, sha, st["traj_sha"], len(image), c.retransmissions)


# Status snapshots of the control loop within which it shows an image it took over (it does at its next
# idle cycle; the firmware already waits for that before COMMITTED); the wall bound guards a dead loop.
READ_BACK_SNAPSHOTS = 4
READ_BACK_GUARD_S = 30.0


def _read_back(c: Client, want_id: int) -> dict[str, Any]:
    """The status once the control loop shows trajectory want_id, is booting (it takes images over once
    the drives are up), or has published READ_BACK_SNAPSHOTS snapshots without it: counted in the
    loop's cycles, so a busy machine makes it slower, never wrong."""
    st = status(c)
    cycles, snapshots = st["cycles"], 0
    guard = time.monotonic() + READ_BACK_GUARD_S
    while not (st["has_traj"] and st["traj_id"] == want_id) and st["state"] != lib.FW_STATE_BOOT:
        if st["cycles"] != cycles:
            cycles, snapshots = st["cycles"], snapshots + 1
        if snapshots >= READ_BACK_SNAPSHOTS or time.monotonic() > guard:
            break
        time.sleep(0.02)
        st = status(c)
    return st


def _abort_quietly(c: Client) -> None:
    retries, c.retries = c.retries, 1
    try:
        c.request(lambda s: framing.simple(lib.LINK_T_UPLOAD_ABORT, s), "UPLOAD_ABORT")
    except LinkError:
        pass  # the firmware also drops an upload without traffic after 30 s
    finally:
        c.retries = retries


def command(c: Client, t: int, what: str) -> None:
    """START / STOP / RESET: the firmware answers once its control loop took the command (IN_PROGRESS
    until then, however late the loop runs)."""
    c.request(lambda s: framing.simple(t, s), what)


# Log reads per pipelined batch: after each, the bytes so far are on disk, so a broken download resumes there.
LOG_BATCH_BYTES = 256 * 1024


def log_info(c: Client) -> tuple[int, int, bool]:
    """(size, run id, complete) of the telemetry CSV of the current or last run."""
    r = c.request(lambda s: framing.simple(lib.LINK_T_LOG_INFO, s), "LOG_INFO")
    return int(r.fields["size"]), int(r.fields["id"]), bool(r.fields["complete"])


def read_log(
    c: Client, start: int, size: int, sink: Callable[[bytes], None], progress: Progress | None = None
) -> None:
    """Bytes [start, size) of the log LOG_INFO announced, handed to sink in order, one batch at a time."""
    chunk = framing.CHUNK_MAX
    for base in range(start, size, LOG_BATCH_BYTES):
        offsets = list(range(base, min(size, base + LOG_BATCH_BYTES), chunk))

        def build(o: int) -> Callable[[int], bytes]:
            return lambda s: framing.log_read(s, o, min(chunk, size - o))

        def shifted(done: int, total: int, base: int = base) -> None:
            if progress:
                progress(base + done, size)

        lens = [min(chunk, size - o) for o in offsets]
        replies = c.pipeline([build(o) for o in offsets], "log download", shifted, lens, reply_bytes=lens)
        parts = {int(r.fields["offset"]): r.fields["data"] for r in replies if r.type == lib.LINK_T_DATA}
        for o in offsets:
            if o not in parts:  # a cumulatively acknowledged read (its DATA reply lost) is simply read again
                parts[o] = c.request(build(o), "LOG_READ").fields["data"]
            if len(parts[o]) != min(chunk, size - o):
                raise ProtocolError(f"log download: {len(parts[o])} bytes at offset {o} (log changed?)")
            sink(parts[o])


def partial_path(output: Path, run_id: int) -> Path:
    """Where the bytes of run run_id's log collect until the download is complete."""
    return output.with_name(f".{output.name}.run{run_id}.part")


def download_log(
    c: Client, output: Path, resume: bool = False, progress: ProgressLine | None = None
) -> tuple[int, int, bool, int]:
    """(run id, bytes, complete, resumed at) of the log, written to output once complete.

    The bytes collect in partial_path(output, run id) as they arrive in order; a download that
    breaks keeps them, and resume=True continues from there (the log only grows while a run is
    going on, so a prefix of the same run stays valid). Without resume it starts over.
    """
    size, run_id, complete = log_info(c)
    part = partial_path(output, run_id)
    start = part.stat().st_size if resume and part.exists() else 0
    if start > size:
        start = 0  # not a prefix of this log: start over
    if progress:
        progress.start(start)
    try:
        with part.open("ab" if start else "wb") as f:
            f.truncate(start)

            def sink(data: bytes) -> None:
                f.write(data)
                f.flush()  # in the file as soon as it is in order: a later break keeps it

            try:
                read_log(c, start, size, sink, progress)
            finally:
                f.flush()
                os.fsync(f.fileno())
        os.replace(part, output)
    except OSError as exc:
        raise HostError(f"cannot write {output}: {exc.strerror or exc}") from None
    except LinkError as exc:
        kept = part.stat().st_size if part.exists() else 0
        raise type(exc)(f"{exc}; {kept} of {size} bytes kept: `host log --resume` continues there") from None
    return run_id, size, complete, start
