"""What a drive should hold: the configured objects of its DCF/EDS (CiA 306) and what the firmware needs."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import canopen
from canopen import objectdictionary as cod

from host import fwconfig
from host.drives import objects as o
from host.errors import UsageError


@dataclass(frozen=True)
class Expect:
    """obj must hold value in the bits of mask; source names the file or the config key it comes from;
    writable: configure writes it."""

    obj: o.Obj
    value: int
    source: str
    mask: int = -1
    writable: bool = False
    weak: bool = False  # a DefaultValue of an EDS: a requirement of the firmware config replaces it

    def matches(self, actual: int) -> bool:
        return (actual ^ self.value) & self.mask == 0


@dataclass
class Ratio:
    """A derived check: num / den of two objects must equal value (the firmware's gear ratio, encoder)."""

    name: str
    num: o.Obj
    den: o.Obj
    value: float
    source: str
    scale: tuple[o.Obj, o.Obj] | None = None  # multiplied by scale[0] / scale[1] (the gear, for the encoder)


@dataclass
class NodePlan:
    """Everything checked on one node (and written by configure)."""

    node: int
    file: Path
    role: str  # "joint1" or "node 5"
    od: Any = None
    expects: list[Expect] = field(default_factory=list)
    ratios: list[Ratio] = field(default_factory=list)

    def expect(self, e: Expect) -> None:
        """Adds e; the same bits of the same object from two sources must agree (else the inputs conflict)."""
        for old in self.expects:
            if old.obj.index == e.obj.index and old.obj.sub == e.obj.sub:
                both = old.mask & e.mask
                if old.weak != e.weak:
                    strong, weak = (e, old) if old.weak else (old, e)
                    value = (strong.value & strong.mask) | (weak.value & weak.mask & ~strong.mask)
                    self.expects[self.expects.index(old)] = Expect(
                        old.obj, value, strong.source, old.mask | e.mask, old.writable or e.writable
                    )
                    return
                if (old.value ^ e.value) & both:
                    raise UsageError(
                        f"node {self.node}: {e.obj.ref} {e.obj.name}: {old.source} gives {old.value:#x}, "
                        f"{e.source} gives {e.value:#x}; make them agree"
                    )
                merged = Expect(
                    old.obj, old.value | (e.value & e.mask & ~old.mask), old.source, old.mask | e.mask,
                    old.writable or e.writable, old.weak and e.weak,
                )  # fmt: skip
                self.expects[self.expects.index(old)] = merged
                return
        self.expects.append(e)


def load_od(path: Path, node: int) -> Any:
    """The object dictionary of an EDS/DCF for node (ParameterValue over DefaultValue, $NODEID expanded)."""
    if not path.is_file():
        raise UsageError(f"{path}: no such file (an EDS or DCF, e.g. drives/ovf-drive.eds)")
    try:
        return canopen.import_od(str(path), node)
    except Exception as exc:  # the parser raises whatever the INI or a value makes it raise
        raise UsageError(f"{path}: not a readable EDS/DCF: {exc}") from exc


def _value(var: Any) -> int | None:
    v = var.value if var.value is not None else var.default
    return v if isinstance(v, int) else None


def _var(od: Any, index: int, sub: int) -> Any:
    if index not in od:
        return None
    obj = od[index]
    if isinstance(obj, cod.ODVariable):
        return obj if sub == 0 else None
    return obj[sub] if sub in obj else None


def _obj(var: Any, index: int, sub: int) -> o.Obj:
    return o.Obj(index, sub, str(var.name), int(var.data_type))


def from_file(plan: NodePlan) -> None:
    """The identity and the configured objects (objects.configured) of plan.file."""
    od = plan.od = load_od(plan.file, plan.node)
    src = plan.file.name
    dev = _var(od, 0x1000, 0)
    if dev is not None and _value(dev):
        plan.expect(Expect(o.DEVICE_TYPE, int(_value(dev) or 0), src))
    info = od.device_information
    for ob, num in ((o.VENDOR, info.vendor_number), (o.PRODUCT, info.product_number)):
        var = _var(od, 0x1018, ob.sub)
        v = _value(var) if var is not None else None
        v = v or num
        if v:
            plan.expect(Expect(ob, int(v), src))
    for index in od:
        if not o.configured(index):
            continue
        entry = od[index]
        subs = [entry] if isinstance(entry, cod.ODVariable) else list(entry.values())
        for var in subs:
            sub = int(var.subindex)
            v = _value(var)
            if v is None or not var.writable:
                continue
            weak = var.value is None
            ob = _obj(var, index, sub)
            plan.expect(Expect(ob, v, src + (" DefaultValue" if weak else ""), writable=True, weak=weak))
    _prune_pdos(plan)


def _prune_pdos(plan: NodePlan) -> None:
    """Of a PDO expected invalid (COB-ID bit 31), only the bit is checked; of a mapping, sub 0 and the
    entries it counts."""
    keep: list[Expect] = []
    by_ref = {(e.obj.index, e.obj.sub): e for e in plan.expects}
    for e in plan.expects:
        i, s = e.obj.index, e.obj.sub
        comm = i if 0x1400 <= i <= 0x15FF or 0x1800 <= i <= 0x19FF else i - 0x200
        if 0x1400 <= i <= 0x1BFF:
            cob = by_ref.get((comm, 1))
            invalid = cob is not None and cob.value & o.PDO_INVALID
            if i == comm and s == 1:
                mask = o.PDO_INVALID if invalid else o.PDO_INVALID | o.COB_ID_MASK
                e = Expect(e.obj, e.value, e.source, mask, e.writable, e.weak)
            elif invalid:
                continue
            elif i != comm and s > 0:
                count = by_ref.get((i, 0))
                if count is not None and s > count.value:
                    continue
        keep.append(e)
    plan.expects = keep


def from_firmware(plan: NodePlan, cfg: dict[str, str], joint: int) -> None:
    """What the firmware config requires of joint's drive (docs/can.md sections 2, 4, 5)."""
    k = f"joint{joint}_"

    def integer(key: str) -> int:
        v = cfg[key].strip()
        return int(v, 16) if v.lower().startswith("0x") else int(float(v))

    plan.expect(Expect(o.pdo_cob(o.RPDO_COMM), integer(k + "rpdo_cob_id"), k + "rpdo_cob_id",
                       o.PDO_INVALID | o.COB_ID_MASK, True))  # fmt: skip
    plan.expect(Expect(o.pdo_cob(o.TPDO_COMM), integer(k + "tpdo_cob_id"), k + "tpdo_cob_id",
                       o.PDO_INVALID | o.COB_ID_MASK, True))  # fmt: skip
    if k + "tpdo2_cob_id" in cfg:  # the firmware's two-TPDO layout (docs/can.md section 5)
        plan.expect(Expect(o.pdo_cob(o.TPDO_COMM + 1), integer(k + "tpdo2_cob_id"), k + "tpdo2_cob_id",
                           o.PDO_INVALID | o.COB_ID_MASK, True))  # fmt: skip
    for ob, key in ((o.DEVICE_TYPE, "device_type"), (o.VENDOR, "vendor_id"), (o.PRODUCT, "product_code")):
        if integer(k + key) if k + key in cfg else 0:  # 0: not checked by the firmware either
            plan.expect(Expect(ob, integer(k + key), k + key))
    plan.expect(Expect(o.SYNC_COB_ID, integer("sync_cob_id"), "sync_cob_id", o.COB_ID_MASK))
    if "sync_counter_overflow" in cfg:
        plan.expect(Expect(o.SYNC_OVERFLOW, integer("sync_counter_overflow"), "sync_counter_overflow"))
    plan.expect(Expect(o.RATED_TORQUE, round(float(cfg[k + "rated_torque_mNm"])), k + "rated_torque_mNm"))
    gear = float(cfg[k + "gear_ratio"])
    plan.ratios.append(Ratio("gear ratio", o.GEAR_MOTOR, o.GEAR_SHAFT, gear, k + "gear_ratio"))
    counts = float(cfg[k + "encoder_counts_per_rev"])
    gear_objs = (o.GEAR_MOTOR, o.GEAR_SHAFT)
    enc = Ratio(
        "encoder increments per joint turn",
        o.ENCODER_INC,
        o.ENCODER_REV,
        counts,
        k + "encoder_counts_per_rev",
    )
    enc.scale = gear_objs
    plan.ratios.append(enc)


def firmware_config(path: Path) -> dict[str, str]:
    """The firmware config read by the firmware's own loader (every key, defaults filled in)."""
    try:
        return fwconfig.values(fwconfig.load(path))
    except fwconfig.ConfigError as exc:
        raise UsageError(f"--firmware-config: {exc}") from exc


def joint_nodes(cfg: dict[str, str]) -> list[int]:
    return [int(cfg[f"joint{j}_node_id"], 0) for j in (1, 2, 3)]


def plans(
    nodes: list[int], eds: Path | None, dcfs: dict[int, Path], cfg: dict[str, str] | None
) -> list[NodePlan]:
    """One NodePlan per node: its file (--dcf NODE=FILE, else --eds), the joint it drives (firmware cfg)."""
    joints = {n: j + 1 for j, n in enumerate(joint_nodes(cfg))} if cfg is not None else {}
    out: list[NodePlan] = []
    for n in nodes:
        f = dcfs.get(n, eds)
        key = f"joint{joints[n]}_dcf" if n in joints else ""
        if f is None and cfg is not None and cfg.get(key, "").strip():
            f = Path(cfg[key].strip())  # the DCF the firmware's boot-up configures this drive from
        if f is None:
            raise UsageError(f"node {n}: no configuration file: give --eds FILE or --dcf {n}=FILE")
        plan = NodePlan(n, f, f"joint{joints[n]}" if n in joints else f"node {n}")
        from_file(plan)
        # the firmware flies cyclic synchronous torque only (docs/can.md section 4)
        plan.expect(Expect(o.MODE, o.CST, "the firmware flies CST (10)", writable=True))
        plan.expect(Expect(o.MODE_DISPLAY, o.CST, "the firmware flies CST (10)"))
        if cfg is not None and n in joints:
            from_firmware(plan, cfg, joints[n])
        out.append(plan)
    return out
