"""Reading a drive's objects, comparing them with a NodePlan, writing a NodePlan (CiA 301 PDO procedure)."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

from host.drives import objects as o
from host.drives.bus import Bus, SdoTransferError
from host.drives.expected import Expect, NodePlan


@dataclass
class Snapshot:
    """The values read from one node; failures keep their SDO error."""

    node: int
    values: dict[tuple[int, int], int] = field(default_factory=dict)
    failed: dict[tuple[int, int], SdoTransferError] = field(default_factory=dict)
    names: dict[tuple[int, int], str] = field(default_factory=dict)

    def get(self, ob: o.Obj) -> int | None:
        return self.values.get((ob.index, ob.sub))

    def read(self, bus: Bus, ob: o.Obj) -> int | None:
        key = (ob.index, ob.sub)
        if key in self.values:
            return self.values[key]
        if key in self.failed:
            return None
        self.names[key] = ob.name
        try:
            self.values[key] = bus.upload(self.node, ob)
        except SdoTransferError as exc:
            self.failed[key] = exc
            return None
        return self.values[key]


def read_node(bus: Bus, n: int, extra: list[o.Obj] | None = None) -> Snapshot:
    """Identity, SYNC, heartbeats, PDO parameters and mappings, modes, rated torque, gear, encoder."""
    s = Snapshot(n)
    if s.read(bus, o.DEVICE_TYPE) is None and s.failed[(0x1000, 0)].code == 0:
        return s  # no answer at all: do not wait for every other object too
    for ob in o.PLAIN:
        s.read(bus, ob)
    count = s.read(bus, o.HB_CONSUMER_N)
    for sub in range(1, min(count or 0, 127) + 1):
        s.read(bus, o.hb_consumer(sub))
    for comm, mapping in o.pdo_pairs():
        if s.read(bus, o.pdo_cob(comm)) is None:
            continue
        s.read(bus, o.pdo_type(comm))
        k = s.read(bus, o.pdo_count(mapping))
        for sub in range(1, min(k or 0, 64) + 1):
            s.read(bus, o.pdo_entry(mapping, sub))
    for ob in extra or []:
        s.read(bus, ob)
    return s


def _show(ob: o.Obj, v: int) -> str:
    """Mapping entries as index:sub/bits, identifiers and identity in hex, the rest in decimal."""
    i = ob.index
    if (0x1600 <= i <= 0x17FF or 0x1A00 <= i <= 0x1BFF) and ob.sub > 0:
        return f"0x{v & 0xFFFFFFFF:08X} ({o.mapping_text(v)})"
    if i in (0x1000, 0x1005, 0x1014, 0x1016, 0x1018) or (
        (0x1400 <= i <= 0x15FF or 0x1800 <= i <= 0x19FF) and ob.sub == 1
    ):
        return f"0x{v & 0xFFFFFFFF:X}"
    return str(v)


def mismatches(plan: NodePlan, s: Snapshot) -> list[str]:
    """One line per expectation the snapshot does not meet: node, object, expected, actual."""
    out: list[str] = []
    head = f"node {plan.node} ({plan.role})"
    for e in plan.expects:
        key = (e.obj.index, e.obj.sub)
        actual = s.values.get(key)
        if actual is None:
            why = s.failed[key] if key in s.failed else "not read"
            out.append(f"{head}: {e.obj.ref} {e.obj.name}: expected {_want(e)} ({e.source}), actual: {why}")
        elif not e.matches(actual):
            out.append(
                f"{head}: {e.obj.ref} {e.obj.name}: expected {_want(e)} ({e.source}), "
                f"actual {_show(e.obj, actual)}"
            )
    for r in plan.ratios:
        num, den = s.get(r.num), s.get(r.den)
        scale = 1.0
        if r.scale is not None:
            a, b = s.get(r.scale[0]), s.get(r.scale[1])
            scale = a / b if a and b else float("nan")
        if num is None or den is None:
            missing = [x for x in (r.num, r.den) if s.get(x) is None]
            absent = [s.failed.get((x.index, x.sub)) for x in missing]
            if all(f is not None and f.code in (0x06020000, 0x06090011) for f in absent):
                continue  # a drive without the object: not checked (as the firmware's boot-up does)
            why = "; ".join(f"{x.ref}: {s.failed.get((x.index, x.sub), 'not read')}" for x in missing)
            out.append(
                f"{head}: {r.name} {r.num.ref}/{r.den.ref}: expected {r.value:g} ({r.source}), actual: {why}"
            )
            continue
        got = num / den * scale if den else float("inf")
        if not abs(got - r.value) <= 1e-6 * abs(r.value):
            out.append(
                f"{head}: {r.name} {r.num.ref}/{r.den.ref}: expected {r.value:g} ({r.source}), "
                f"actual {num}/{den}" + (f" x gear {scale:g}" if r.scale is not None else "") + f" = {got:g}"
            )
    return out


def _want(e: Expect) -> str:
    if e.mask == o.PDO_INVALID:
        return "invalid (bit 31 set)" if e.value & o.PDO_INVALID else "valid (bit 31 clear)"
    if e.mask == o.PDO_INVALID | o.COB_ID_MASK:
        return f"0x{e.value & o.COB_ID_MASK:03X}, valid" if not e.value & o.PDO_INVALID else "invalid"
    if e.mask == o.COB_ID_MASK:
        return f"COB-ID 0x{e.value & o.COB_ID_MASK:03X}"
    return _show(e.obj, e.value)


class ConfigureError(Exception):
    """A write was refused: the line names node, object, value and the SDO error."""


def configure(bus: Bus, plan: NodePlan, say: Callable[[str], None]) -> int:
    """Writes every writable expectation of plan to its node in pre-operational: each PDO by the CiA 301
    procedure (COB-ID invalid, mapping count 0, entries, count, transmission type, COB-ID valid), then the
    other objects. Returns the number of SDO writes; ConfigureError on the first refusal."""
    n = plan.node
    head = f"node {n} ({plan.role})"
    writes = 0

    def write(ob: o.Obj, value: int) -> None:
        nonlocal writes
        try:
            bus.download(n, ob, value)
        except SdoTransferError as exc:
            raise ConfigureError(
                f"{head}: writing {ob.ref} {ob.name} = {_show(ob, value)} refused: {exc}"
            ) from exc
        writes += 1

    bus.nmt(n, 0x80)  # enter pre-operational: PDO mappings may only change there on many drives
    time.sleep(0.05)
    by_ref = {(e.obj.index, e.obj.sub): e for e in plan.expects if e.writable}
    done: set[tuple[int, int]] = set()
    for comm, mapping in o.pdo_pairs():
        cob = by_ref.get((comm, 1))
        if cob is None:
            continue
        current = _read_or(bus, n, o.pdo_cob(comm))
        base = current if current is not None else cob.value
        value = (base & ~cob.mask) | (cob.value & cob.mask)
        write(o.pdo_cob(comm), value | o.PDO_INVALID)
        done.add((comm, 1))
        if value & o.PDO_INVALID:
            continue
        count = by_ref.get((mapping, 0))
        if count is not None:
            write(count.obj, 0)
            for sub in range(1, count.value + 1):
                e = by_ref.get((mapping, sub))
                if e is not None:
                    write(e.obj, e.value)
                    done.add((mapping, sub))
            write(count.obj, count.value)
            done.add((mapping, 0))
        for key in sorted(k for k in by_ref if k[0] == comm and k[1] >= 2):
            write(by_ref[key].obj, by_ref[key].value)
            done.add(key)
        write(o.pdo_cob(comm), value)
    for key, e in by_ref.items():
        if key in done or 0x1400 <= key[0] <= 0x1BFF:
            continue
        write(e.obj, e.value)
    say(f"{head}: {writes} objects written (pre-operational)")
    return writes


def _read_or(bus: Bus, n: int, ob: o.Obj) -> int | None:
    try:
        return bus.upload(n, ob)
    except SdoTransferError:
        return None


def store(bus: Bus, plan: NodePlan) -> None:
    """0x1010 sub 1 = "save": the drive keeps its parameters over a power cycle."""
    try:
        bus.download(plan.node, o.STORE, o.SAVE_SIGNATURE)
    except SdoTransferError as exc:
        raise ConfigureError(
            f'node {plan.node} ({plan.role}): storing the parameters (0x1010:01 = "save") refused: {exc}; '
            "the configuration is active until the next power cycle or NMT reset"
        ) from exc
