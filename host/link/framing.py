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


def state_name(state: int) -> str:
    """Name of an enum fw_state value, by the firmware's own function (fw_state_name, firmware/faults.h)."""
    return str(ffi.string(lib.fw_state_name(state)).decode())


def fault_names(bits: int) -> list[str]:
    """Names of the set fault bits, by the firmware's own table (fw_fault_name, firmware/faults.h)."""
    return [str(ffi.string(lib.fw_fault_name(1 << i)).decode()) for i in range(32) if bits & (1 << i)]


def error_name(code: int) -> str:
    return str(ffi.string(lib.link_error_name(code)).decode())


def stage_name(stage: int) -> str:
    """What a commit stage of IN_PROGRESS is doing, in words (link_stage_name, shared/link/link.h)."""
    return str(ffi.string(lib.link_stage_name(stage)).decode())


def type_name(t: int) -> str:
    return str(ffi.string(lib.link_type_name(t)).decode())


def _fields(t: int) -> list[Any]:
    """The field list of type t's body (link_body_of, generated from the one table in link.h)."""
    body = lib.link_body_of(t)
    if body == ffi.NULL:
        raise ValueError(f"unknown message type 0x{t:02x}")
    return [body.fields[i] for i in range(body.nfields)]


def _body(m: Any) -> Any:
    member = ffi.string(lib.link_body_of(m.type).member).decode()
    return getattr(m.u, member) if member else None


def encode(m: Any) -> bytes:
    buf = ffi.new("uint8_t[]", MAX_ENCODED)
    n = lib.link_msg_encode(m, buf, MAX_ENCODED)
    if n == 0:
        raise ValueError(f"cannot encode {type_name(m.type)}")
    return bytes(ffi.buffer(buf, n))


def request(t: int, seq: int, **values: Any) -> bytes:
    """The frame of request type t: each field of its body set from values by name (arrays as bytes/lists)."""
    m = ffi.new("link_msg *")
    m.type = t
    m.seq = seq & 0xFFFF
    body = _body(m)
    for f in _fields(t):
        name = ffi.string(f.name).decode()
        if name not in values:
            continue
        v = values[name]
        if f.kind in (lib.LINK_K_BYTES, lib.LINK_K_DATA, lib.LINK_K_TEXT):
            ffi.memmove(getattr(body, name), v, len(v))
        elif f.count > 1:
            getattr(body, name)[0 : len(v)] = v
        else:
            setattr(body, name, v)
    return encode(m)


def hello(seq: int, nonce: int, version: int = PROTO_VERSION) -> bytes:
    return request(lib.LINK_T_HELLO, seq, version=version, nonce=nonce & 0xFFFFFFFF)


def simple(t: int, seq: int) -> bytes:
    """A request without body: GET_STATUS, UPLOAD_ABORT, START, STOP, RESET, LOG_INFO."""
    return request(t, seq)


def upload_begin(seq: int, size: int, sha: bytes, meta: dict[str, bytes] | None = None) -> bytes:
    """BEGIN with the trajectory's provenance (host/link/provenance.py; absent fields stay empty)."""
    return request(lib.LINK_T_UPLOAD_BEGIN, seq, size=size, sha=sha, **(meta or {}))


def upload_chunk(seq: int, offset: int, data: bytes) -> bytes:
    return request(lib.LINK_T_UPLOAD_CHUNK, seq, offset=offset, len=len(data), data=data)


def upload_commit(seq: int, sha: bytes) -> bytes:
    return request(lib.LINK_T_UPLOAD_COMMIT, seq, sha=sha)


def log_read(seq: int, offset: int, length: int) -> bytes:
    return request(lib.LINK_T_LOG_READ, seq, offset=offset, len=length)


@dataclass(frozen=True)
class Reply:
    """One decoded reply frame; `fields` holds the body of its type."""

    type: int
    seq: int
    fields: dict[str, Any] = field(default_factory=dict)

    @property
    def name(self) -> str:
        return type_name(self.type)


def _value(f: Any, v: Any, data_len: int) -> Any:
    """One decoded field as a Python value, by its kind."""
    if f.kind == lib.LINK_K_TEXT:
        return ffi.string(v).decode(errors="replace")
    if f.kind == lib.LINK_K_BYTES:
        return bytes(ffi.buffer(v, f.count))
    if f.kind == lib.LINK_K_DATA:
        return bytes(ffi.buffer(v, data_len))
    if f.count > 1:
        return [float(v[i]) for i in range(f.count)]
    if f.kind == lib.LINK_K_BOOL:
        return bool(v)
    return float(v) if f.kind == lib.LINK_K_F64 else int(v)


def _reply_of(m: Any) -> Reply:
    t = int(m.type)
    fields: dict[str, Any] = {}
    body = _body(m)
    for f in _fields(t):
        name = ffi.string(f.name).decode()
        fields[name] = _value(f, getattr(body, name), fields.get("len", 0))
    if t == lib.LINK_T_HELLO_REPLY:
        limits = fields["joint_min"] + fields["joint_max"] + fields["joint_vmax"]
        fields["limits_known"] = all(math.isfinite(v) for v in limits)
    return Reply(t, int(m.seq), fields)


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
