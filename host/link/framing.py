"""Typed Python view of the shared C link protocol (host._shared): build requests, decode reply frames."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from host._shared import ffi, lib

PROTO_VERSION: int = lib.LINK_PROTO_VERSION
CHUNK_MAX: int = lib.LINK_CHUNK_MAX
WINDOW_MAX: int = lib.LINK_WINDOW
MAX_ENCODED: int = lib.LINK_MAX_ENCODED

STATE_NAMES = {
    lib.LINK_FW_BOOT: "boot",
    lib.LINK_FW_IDLE: "idle",
    lib.LINK_FW_ENABLING: "enabling",
    lib.LINK_FW_RUNNING: "running",
    lib.LINK_FW_HOLDING: "holding",
    lib.LINK_FW_STOPPING: "stopping",
    lib.LINK_FW_FAULT: "fault",
    lib.LINK_FW_SHUTDOWN: "shutdown",
}


def fault_names(bits: int) -> list[str]:
    """Names of the set fault bits, by the firmware's own table (fw_fault_name, firmware/faults.h)."""
    return [str(ffi.string(lib.fw_fault_name(1 << i)).decode()) for i in range(32) if bits & (1 << i)]


def error_name(code: int) -> str:
    return str(ffi.string(lib.link_error_name(code)).decode())


def type_name(t: int) -> str:
    return str(ffi.string(lib.link_type_name(t)).decode())


def _new_msg(t: int, seq: int) -> Any:
    m = ffi.new("link_msg *")
    m.type = t
    m.seq = seq & 0xFFFF
    return m


def encode(m: Any) -> bytes:
    buf = ffi.new("uint8_t[]", MAX_ENCODED)
    n = lib.link_msg_encode(m, buf, MAX_ENCODED)
    if n == 0:
        raise ValueError(f"cannot encode {type_name(m.type)}")
    return bytes(ffi.buffer(buf, n))


def hello(seq: int, nonce: int, version: int = PROTO_VERSION) -> bytes:
    m = _new_msg(lib.LINK_T_HELLO, seq)
    m.u.hello.version = version
    m.u.hello.nonce = nonce & 0xFFFFFFFF
    return encode(m)


def simple(t: int, seq: int) -> bytes:
    """A request without body: GET_STATUS, UPLOAD_ABORT, START, STOP, RESET, LOG_INFO."""
    return encode(_new_msg(t, seq))


def upload_begin(seq: int, size: int, sha: bytes) -> bytes:
    m = _new_msg(lib.LINK_T_UPLOAD_BEGIN, seq)
    m.u.begin.size = size
    ffi.memmove(m.u.begin.sha, sha, 32)
    return encode(m)


def upload_chunk(seq: int, offset: int, data: bytes) -> bytes:
    m = _new_msg(lib.LINK_T_UPLOAD_CHUNK, seq)
    m.u.chunk.offset = offset
    m.u.chunk.len = len(data)
    ffi.memmove(m.u.chunk.data, data, len(data))
    return encode(m)


def upload_commit(seq: int, sha: bytes) -> bytes:
    m = _new_msg(lib.LINK_T_UPLOAD_COMMIT, seq)
    ffi.memmove(m.u.commit.sha, sha, 32)
    return encode(m)


def log_read(seq: int, offset: int, length: int) -> bytes:
    m = _new_msg(lib.LINK_T_LOG_READ, seq)
    m.u.log_read.offset = offset
    m.u.log_read.len = length
    return encode(m)


@dataclass(frozen=True)
class Reply:
    """One decoded reply frame; `fields` holds the body of its type."""

    type: int
    seq: int
    fields: dict[str, Any] = field(default_factory=dict)

    @property
    def name(self) -> str:
        return type_name(self.type)


def _floats(arr: Any, n: int) -> list[float]:
    return [float(arr[i]) for i in range(n)]


def _reply_of(m: Any) -> Reply:
    t = int(m.type)
    f: dict[str, Any] = {}
    if t == lib.LINK_T_HELLO_REPLY:
        h = m.u.hello_reply
        f = {
            "version": int(h.version),
            "chunk_max": int(h.chunk_max),
            "window": int(h.window),
            "max_traj_bytes": int(h.max_traj_bytes),
            "rate_hz": int(h.rate_hz),
            "joint_min": _floats(h.joint_min, 3),
            "joint_max": _floats(h.joint_max, 3),
            "joint_vmax": _floats(h.joint_vmax, 3),
            "fw_version": ffi.string(h.fw_version).decode(errors="replace"),
        }
        f["limits_known"] = all(math.isfinite(v) for v in f["joint_min"] + f["joint_max"] + f["joint_vmax"])
    elif t == lib.LINK_T_STATUS:
        s = m.u.status
        f = {
            "state": int(s.state),
            "faults": int(s.faults),
            "first_fault": int(s.first_fault),
            "fault_node": int(s.fault_node),
            "fault_code": int(s.fault_code),
            "rate_hz": int(s.rate_hz),
            "cycles": int(s.cycles),
            "overruns": int(s.overruns),
            "max_late_us": int(s.max_late_us),
            "run_id": int(s.run_id),
            "sample_index": int(s.sample_index),
            "cmd_result": int(s.cmd_result),
            "has_traj": bool(s.has_traj),
            "traj_id": int(s.traj_id),
            "traj_samples": int(s.traj_samples),
            "traj_rate_hz": int(s.traj_rate_hz),
            "traj_sha": bytes(ffi.buffer(s.traj_sha, 32)),
            "tracking_error": _floats(s.tracking_error, 3),
            "vision_age_ms": int(s.vision_age_ms),
            "upload_active": bool(s.upload_active),
            "upload_received": int(s.upload_received),
        }
    elif t == lib.LINK_T_COMMITTED:
        c = m.u.committed
        f = {"id": int(c.id), "bytes": int(c.bytes), "sha": bytes(ffi.buffer(c.sha, 32))}
    elif t == lib.LINK_T_ERROR:
        f = {"code": int(m.u.error.code), "text": ffi.string(m.u.error.text).decode(errors="replace")}
    elif t == lib.LINK_T_LOG_INFO_REPLY:
        f = {
            "size": int(m.u.log_info.size),
            "id": int(m.u.log_info.id),
            "complete": bool(m.u.log_info.complete),
        }
    elif t == lib.LINK_T_DATA:
        c = m.u.chunk
        f = {"offset": int(c.offset), "data": bytes(ffi.buffer(c.data, c.len))}
    elif t == lib.LINK_T_RESYNC:
        f = {"expected": int(m.u.resync.expected)}
    return Reply(t, int(m.seq), f)


class Decoder:
    """Streaming frame decoder (the C one): feed bytes, get the well-formed frames; counts what it dropped."""

    def __init__(self) -> None:
        self._d = ffi.new("link_decoder *")
        lib.link_decoder_init(self._d)
        self._frame = ffi.new("link_frame *")
        self._msg = ffi.new("link_msg *")
        self._used = ffi.new("size_t *")
        self.malformed = 0

    def feed(self, data: bytes) -> list[Reply]:
        out: list[Reply] = []
        buf = ffi.from_buffer(data)
        off = 0
        while off < len(data):
            st = lib.link_decoder_feed(self._d, buf + off, len(data) - off, self._used, self._frame)
            off += int(self._used[0])
            if st == lib.LINK_DEC_FRAME:
                if lib.link_msg_decode(self._frame, self._msg) == 0:
                    out.append(_reply_of(self._msg))
                else:
                    self.malformed += 1
        return out

    @property
    def dropped(self) -> int:
        d = self._d
        return int(d.crc_errors + d.cobs_errors + d.overflows + d.shorts) + self.malformed


def sha256(data: bytes) -> bytes:
    """SHA-256 by the firmware's own code (firmware/traj.c: trajectory ids and upload checks)."""
    out = ffi.new("uint8_t[32]")
    lib.traj_sha256(ffi.from_buffer(data), len(data), out)
    return bytes(ffi.buffer(out, 32))
