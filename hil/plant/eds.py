"""Writes drives/ovf-drive.eds (CiA 306) from the simulated drive's object dictionary (hil/plant/od.c)."""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

from host._shared import ffi, lib

EDS = Path(__file__).resolve().parents[2] / "drives" / "ovf-drive.eds"
# CiA 301 7.4.7: 0x1000, 0x1001 and 0x1018 are mandatory; 0x2000-0x5FFF manufacturer-specific.
MANDATORY = (0x1000, 0x1001, 0x1018)


@dataclass
class Entry:
    index: int
    sub: int
    data_type: int
    access: str
    pdo: bool
    default: str
    object_name: str
    name: str


def entries() -> list[Entry]:
    """Every entry of the drive's object dictionary, in slot order (sorted by index and sub-index)."""
    index, sub, dt = ffi.new("uint16_t *"), ffi.new("uint8_t *"), ffi.new("uint16_t *")
    access, text, oname, name = (ffi.new("char **") for _ in range(4))
    pdo, rel, dflt = ffi.new("int *"), ffi.new("int *"), ffi.new("int64_t *")
    out: list[Entry] = []
    i = 0
    while lib.hilp_od_describe(i, index, sub, dt, access, pdo, dflt, rel, text, oname, name):
        if text[0] != ffi.NULL:
            value = ffi.string(text[0]).decode()
        elif rel[0]:
            value = f"$NODEID+0x{dflt[0]:X}"
        else:
            value = f"0x{dflt[0]:X}" if dflt[0] > 9 else str(dflt[0])
        out.append(
            Entry(
                index[0],
                sub[0],
                dt[0],
                ffi.string(access[0]).decode(),
                bool(pdo[0]),
                value,
                ffi.string(oname[0]).decode(),
                ffi.string(name[0]).decode(),
            )
        )
        i += 1
    return out


def _var(head: str, e: Entry) -> list[str]:
    return [
        head,
        f"ParameterName={e.name}",
        "ObjectType=0x7",
        f"DataType=0x{e.data_type:04X}",
        f"AccessType={e.access}",
        f"DefaultValue={e.default}",
        f"PDOMapping={int(e.pdo)}",
        "",
    ]


def render() -> str:
    ents = entries()
    by_index: dict[int, list[Entry]] = {}
    for e in ents:
        by_index.setdefault(e.index, []).append(e)
    groups: dict[str, list[int]] = {"MandatoryObjects": [], "OptionalObjects": [], "ManufacturerObjects": []}
    for ix in by_index:
        kind = "MandatoryObjects" if ix in MANDATORY else "OptionalObjects"
        groups["ManufacturerObjects" if 0x2000 <= ix < 0x6000 else kind].append(ix)
    lines = [
        "; ovf-drive.eds - the simulated CiA 402 joint drive of hil/plant (python -m hil.plant.eds).",
        "[FileInfo]",
        "FileName=ovf-drive.eds",
        "FileVersion=1",
        "FileRevision=0",
        "EDSVersion=4.0",
        "Description=CiA 402 joint drive in cyclic synchronous torque mode (drives/README.md)",
        "CreatedBy=hil/plant/eds.py",
        "",
        "[DeviceInfo]",
        "VendorName=OVF simulation",
        f"VendorNumber={by_index[0x1018][1].default}",
        f"ProductName={by_index[0x1008][0].default}",
        f"ProductNumber={by_index[0x1018][2].default}",
        f"RevisionNumber={by_index[0x1018][3].default}",
        *[f"BaudRate_{b}={int(b == 1000)}" for b in (10, 20, 50, 125, 250, 500, 800, 1000)],
        "SimpleBootUpMaster=0",
        "SimpleBootUpSlave=1",
        "Granularity=8",
        "DynamicChannelsSupported=0",
        "GroupMessaging=0",
        "NrOfRXPDO=4",
        "NrOfTXPDO=4",
        "LSS_Supported=0",
        "",
        "[DummyUsage]",
        *[f"Dummy000{t}=0" for t in range(1, 8)],
        "",
    ]
    for group, ixs in groups.items():
        lines += [f"[{group}]", f"SupportedObjects={len(ixs)}"]
        lines += [f"{n}=0x{ix:04X}" for n, ix in enumerate(ixs, 1)] + [""]
    for ix, subs in by_index.items():
        if len(subs) == 1 and subs[0].sub == 0 and subs[0].name == subs[0].object_name:
            lines += _var(f"[{ix:04X}]", subs[0])
            continue
        kind = "0x8" if ix in (0x1003, 0x1016) else "0x9"  # ARRAY: entries of one type
        lines += [f"[{ix:04X}]", f"ParameterName={subs[0].object_name}", f"ObjectType={kind}"]
        lines += [f"SubNumber={len(subs)}", ""]
        for e in subs:
            lines += _var(f"[{ix:04X}sub{e.sub:X}]", e)
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Writes the EDS; with --check only compares (exit 1 if the file is not up to date)."""
    args = sys.argv[1:] if argv is None else argv
    text = render()
    if args == ["--check"]:
        ok = EDS.is_file() and EDS.read_text() == text
        if not ok:
            print(f"{EDS} is not up to date: run python -m hil.plant.eds", file=sys.stderr)
        return 0 if ok else 1
    EDS.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
