"""Provenance of a trajectory (scenario, its SHA-256, planner version): plan sidecar, log lines, upload."""

from __future__ import annotations

import hashlib
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from host._shared import ffi, lib

# The fields an upload carries and the firmware stores, reports and writes into each run log's
# header: LINK_F_META of shared/link/link.h, read from the BEGIN body's field list (after size, sha).
_BEGIN = lib.link_body_of(lib.LINK_T_UPLOAD_BEGIN)
_FIELDS = [_BEGIN.fields[i] for i in range(_BEGIN.nfields)]
META_FIELDS: tuple[str, ...] = tuple(ffi.string(f.name).decode() for f in _FIELDS)[2:]
# Their sizes on the wire: TEXT[n] holds n - 1 bytes, BYTES[n] n bytes.
TEXT_MAX: dict[str, int] = {
    ffi.string(f.name).decode(): int(f.count) - 1 for f in _FIELDS[2:] if f.kind == lib.LINK_K_TEXT
}
# The sidecar's own extra lines: the scenario file as given to `host plan` (host side only) and the
# SHA-256 of the CSV's bytes, which binds the sidecar to the CSV it was written with.
SCENARIO_FILE = "scenario_file"
CSV_SHA = "csv_sha256"
# `host plan -o traj.csv` writes traj.csv (header and numbers only, so any CSV reader takes it) and
# traj.csv.meta beside it (like the firmware's <traj_path>.meta).
SIDECAR_SUFFIX = ".meta"
PREFIX = "# "


@dataclass(frozen=True)
class Provenance:
    """Where a trajectory came from; empty strings when unknown (a CSV without these lines)."""

    scenario: str = ""
    scenario_sha: str = ""  # 64 hex digits
    planner: str = ""
    scenario_file: str = ""

    @property
    def known(self) -> bool:
        return bool(self.scenario or self.scenario_sha or self.planner)

    def sidecar_text(self, csv_bytes: bytes) -> str:
        """The "key: value" lines of the sidecar of the CSV whose bytes are csv_bytes."""
        out = [f"{k}: {getattr(self, k)}" for k in (*META_FIELDS, SCENARIO_FILE)]
        out.append(f"{CSV_SHA}: {hashlib.sha256(csv_bytes).hexdigest()}")
        return "\n".join(out) + "\n"

    def upload_fields(self) -> dict[str, bytes]:
        """BEGIN's metadata fields; the scenario name cut to what the link carries (whole characters)."""
        sha = bytes.fromhex(self.scenario_sha) if self.scenario_sha else bytes(32)
        return {
            "scenario": _cut(self.scenario, TEXT_MAX["scenario"]),
            "scenario_sha": sha,
            "planner": _cut(self.planner, TEXT_MAX["planner"]),
        }


def _cut(text: str, n: int) -> bytes:
    b = text.encode("utf-8")[:n]
    return b.decode("utf-8", "ignore").encode("utf-8")


def _printable(text: str) -> str:
    """Control characters (a newline would end the header line) become spaces."""
    return "".join(" " if ord(c) < 0x20 or ord(c) == 0x7F else c for c in text)


def of_scenario(path: str | Path, planner_version: str) -> Provenance:
    """The provenance of a plan of the scenario file at path: its name (the file's stem), the SHA-256
    of its bytes, the planner's version and the file's absolute path."""
    p = Path(path)
    data = p.read_bytes()
    return Provenance(
        scenario=_printable(p.stem),
        scenario_sha=hashlib.sha256(data).hexdigest(),
        planner=f"ovf-host {planner_version}",
        scenario_file=_printable(str(p.resolve())),
    )


def parse_line(line: str) -> tuple[str, str] | None:
    """("key", "value") of a "# key: value" line, else None."""
    if not line.startswith(PREFIX.rstrip()):
        return None
    key, sep, value = line[1:].strip().partition(":")
    if not sep or not key.strip() or " " in key.strip():
        return None
    return key.strip(), value.strip()


def parse(lines: Iterable[str]) -> dict[str, str]:
    """Every "# key: value" line's key and value (the first of each key)."""
    out: dict[str, str] = {}
    for line in lines:
        kv = parse_line(line.rstrip("\r\n"))
        if kv and kv[0] not in out:
            out[kv[0]] = kv[1]
    return out


def from_dict(d: dict[str, str]) -> Provenance:
    return Provenance(**{k: d.get(k, "") for k in (*META_FIELDS, SCENARIO_FILE)})


def sidecar(csv: Path) -> Path:
    """The provenance file `host plan` writes beside the trajectory CSV csv."""
    return csv.with_name(csv.name + SIDECAR_SUFFIX)


def of_csv(path: Path) -> tuple[Provenance, str]:
    """The provenance of a trajectory CSV and where it came from: its sidecar when that was written
    with these very bytes, else "# key: value" lines in the CSV itself (a hand-made file); empty with
    the reason when neither holds."""
    side = sidecar(path)
    try:
        text = side.read_text(encoding="utf-8", errors="replace")
    except FileNotFoundError:
        text = None
    except OSError as exc:
        return Provenance(), f"{side} unreadable ({exc.strerror or exc})"
    if text is not None:
        d = parse(f"{PREFIX}{ln}" for ln in text.splitlines())
        if d.get(CSV_SHA) != hashlib.sha256(path.read_bytes()).hexdigest():
            return Provenance(), f"{side} belongs to another version of {path.name} (its {CSV_SHA} differs)"
        return from_dict(d), str(side)
    inline = from_dict(of_file(path))
    if inline.known:
        return inline, f"the provenance lines of {path.name}"
    return Provenance(), f"no {side.name} beside the CSV (planned by an older `host plan`?)"


def of_file(path: Path, max_lines: int = 64) -> dict[str, str]:
    """The "# key: value" lines near the top of a CSV (trajectory or run log)."""
    head: list[str] = []
    with path.open(encoding="utf-8", errors="replace") as f:
        for _ in range(max_lines):
            line = f.readline()
            if not line:
                break
            head.append(line)
    return parse(head)


def of_status(st: dict[str, object]) -> Provenance:
    """The stored trajectory's provenance as STATUS reports it (empty: uploaded without)."""
    sha = st.get("scenario_sha", b"")
    hexsha = sha.hex() if isinstance(sha, bytes) and any(sha) else ""
    return Provenance(
        scenario=str(st.get("scenario", "")), scenario_sha=hexsha, planner=str(st.get("planner", ""))
    )
