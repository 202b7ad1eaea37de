"""`host drives scan|check|configure`: commission the CiA 402 joint drives on a CAN bus (python-canopen)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from host.errors import HostError, UsageError

DESCRIPTION = (
    "Commission the joint drives over CANopen. scan lists the nodes on the bus (boot-up/heartbeat and an "
    "SDO probe of 0x1000 on ids 1..127) with identity 0x1018, PDO parameters and mappings, 0x6060/0x6061, "
    "0x6076, 0x605A, 0x1016/0x1017. check compares them with the drive's DCF/EDS and the firmware config: "
    "one line per mismatch naming node, object, expected and actual (exit 1 on a mismatch, 2 on bad input). "
    "configure writes the configuration in pre-operational (PDO mappings by the CiA 301 procedure), "
    "reads it back, and with --store keeps it in the drive (0x1010). docs/can.md, section Commissioning."
)
EXAMPLES = (
    "host drives scan --interface can0",
    "host drives check --interface can0 --eds drives/ovf-drive.eds --firmware-config /etc/ovf-fw.conf",
    "host drives configure --interface can0 --dcf 1=joint1.dcf --dcf 2=joint2.dcf --dcf 3=joint3.dcf "
    "--firmware-config /etc/ovf-fw.conf --store",
    "host drives scan --bustype pcan --channel PCAN_USBBUS1 --bitrate 1000000",
)


def register(sub: Any) -> None:
    p = sub.add_parser("drives", help="scan, check and configure the CANopen drives", description=DESCRIPTION)
    p.add_argument("action", choices=("scan", "check", "configure"), help="what to do (see above)")
    p.add_argument(
        "--interface",
        help="CAN interface, e.g. can0 (default: the firmware config's can_interface, else can0)",
    )
    p.add_argument("--bustype", default="socketcan", help="python-can interface type (default socketcan)")
    p.add_argument("--channel", help="python-can channel (default: --interface)")
    p.add_argument(
        "--bitrate", type=int, help="bit rate for interfaces that set it themselves (not socketcan)"
    )
    p.add_argument(
        "--eds", type=Path, help="EDS or DCF for every node without its own --dcf (drives/ovf-drive.eds)"
    )
    p.add_argument(
        "--dcf", action="append", default=[], metavar="NODE=FILE", help="DCF (or EDS) of one node; repeatable"
    )
    p.add_argument(
        "--firmware-config",
        type=Path,
        help="the firmware's ovf-fw.conf: node ids, COB-ids, rated torque, gear, encoder",
    )
    p.add_argument(
        "--node", type=int, action="append", default=[], help="only this node id (1..127); repeatable"
    )
    p.add_argument(
        "--timeout", type=float, default=1.0, help="seconds to wait for one SDO answer (default 1.0)"
    )
    p.add_argument(
        "--listen", type=float, default=1.0, help="scan: seconds to listen for answers (default 1.0)"
    )
    p.add_argument(
        "--store", action="store_true", help="configure: then store the parameters (0x1010 'save')"
    )
    p.add_argument("--json", action="store_true", help="scan: print one JSON object (for scripts)")
    p.epilog = "examples:\n" + "\n".join(f"  {e}" for e in EXAMPLES)
    p.set_defaults(func=run)


def _dcfs(items: list[str]) -> dict[int, Path]:
    out: dict[int, Path] = {}
    for it in items:
        node, sep, path = it.partition("=")
        if not sep or not node.strip().isdigit() or not 1 <= int(node) <= 127 or not path:
            raise UsageError(f"--dcf {it!r}: expected NODE=FILE with NODE 1..127, e.g. --dcf 1=joint1.dcf")
        out[int(node)] = Path(path)
    return out


def run(args: argparse.Namespace) -> int:
    # python-canopen and python-can are imported here: the other commands do not need them.
    try:
        from host.drives import bus as busmod
        from host.drives import commission, expected
        from host.drives import objects as o
    except ImportError as exc:
        raise HostError(f"needs python-canopen and python-can: pip install 'ovf-host[can]' ({exc})") from exc
    for n in args.node:
        if not 1 <= n <= 127:
            raise UsageError(f"--node {n}: a CANopen node id is 1..127")
    if not 0 < args.timeout <= 60 or not 0 < args.listen <= 60:
        raise UsageError("--timeout and --listen: seconds, more than 0 and at most 60")
    dcfs = _dcfs(args.dcf)
    cfg = expected.firmware_config(args.firmware_config) if args.firmware_config else None
    iface = args.interface or (cfg["can_interface"] if cfg else "can0")
    plans: list[expected.NodePlan] = []
    if args.action != "scan":
        if args.eds is None and not dcfs and not (cfg and any(cfg.get(f"joint{j}_dcf") for j in (1, 2, 3))):
            raise UsageError(
                f"{args.action} needs the configuration: --eds FILE, --dcf NODE=FILE, or jointN_dcf in "
                "--firmware-config"
            )
        nodes = args.node or (expected.joint_nodes(cfg) if cfg else sorted(dcfs))
        if nodes:
            plans = expected.plans(nodes, args.eds, dcfs, cfg)
    with busmod.Bus(args.channel or iface, args.bustype, args.timeout, args.bitrate) as bus:
        if args.action == "scan":
            return _scan(bus, args, o, commission)
        if not plans:  # no node named: every node that answers, against --eds
            seen = bus.scan(range(1, 128), args.listen)
            if not seen:
                raise HostError(_nobody(iface))
            plans = expected.plans(sorted(seen), args.eds, dcfs, cfg)
        if args.action == "configure":
            return _configure(bus, plans, args.store, commission)
        return _check(bus, plans, commission)


def _nobody(iface: str) -> str:
    return (
        f"no node answered on {iface}: are the drives powered and wired, the bus terminated (120 ohm at both "
        "ends), the bit rate the drives' (1 Mbit/s here)? `candump` shows whether anything is on the bus"
    )


def _scan(bus: Any, args: argparse.Namespace, o: Any, commission: Any) -> int:
    ids = args.node or list(range(1, 128))
    seen = bus.scan(range(1, 128), args.listen)
    seen = {n: s for n, s in seen.items() if n in ids}
    if not seen:
        raise HostError(_nobody(bus.channel))
    report: dict[str, Any] = {}
    for n, s in seen.items():
        snap = commission.read_node(bus, n) if s.sdo else None
        report[str(n)] = _node_json(n, s, snap, o)
        if not args.json:
            print(_node_text(n, s, snap, o))
    if args.json:
        print(json.dumps({"interface": bus.channel, "nodes": report}, sort_keys=True))
    return 0


def _node_json(n: int, s: Any, snap: Any, o: Any) -> dict[str, Any]:
    out: dict[str, Any] = {"sdo": s.sdo, "nmt_state": s.nmt_state, "boot_up": s.boot_up}
    if snap is not None:
        out["objects"] = {f"0x{i:04X}:{k:02X}": v for (i, k), v in sorted(snap.values.items())}
        out["failed"] = {f"0x{i:04X}:{k:02X}": str(e) for (i, k), e in sorted(snap.failed.items())}
    return out


def _node_text(n: int, s: Any, snap: Any, o: Any) -> str:
    from host.drives.bus import NMT_STATES

    state = NMT_STATES.get(s.nmt_state, f"0x{s.nmt_state:02X}") if s.nmt_state is not None else "no heartbeat"
    lines = [f"node {n}: NMT {state}" + (" (boot-up seen)" if s.boot_up else "")]
    if snap is None:
        lines.append("  no SDO answer to 0x1000 (SDO server off, or another protocol)")
        return "\n".join(lines)

    def v(ob: Any, fmt: str = "{}") -> str:
        x = snap.get(ob)
        if x is None:
            e = snap.failed.get((ob.index, ob.sub))
            return f"- ({e})" if e is not None else "-"
        return fmt.format(x)

    lines.append(
        f"  identity: device type {v(o.DEVICE_TYPE, '0x{:08X}')}, vendor {v(o.VENDOR, '0x{:08X}')}, "
        f"product {v(o.PRODUCT, '0x{:08X}')}, revision {v(o.REVISION, '0x{:08X}')}, "
        f"serial {v(o.SERIAL, '0x{:08X}')}"
    )
    for comm, mapping in o.pdo_pairs():
        cob = snap.get(o.pdo_cob(comm))
        if cob is None:
            continue
        k = snap.get(o.pdo_count(mapping)) or 0
        entries = [snap.get(o.pdo_entry(mapping, i)) for i in range(1, k + 1)]
        ents = " ".join(o.mapping_text(e) if e is not None else "?" for e in entries) or "(none)"
        valid = "invalid" if cob & o.PDO_INVALID else "valid"
        lines.append(
            f"  {o.pdo_name(comm)}: COB-ID 0x{cob & o.COB_ID_MASK:03X} {valid}, "
            f"type {v(o.pdo_type(comm))}, map {ents}"
        )
    hb = [snap.get(o.hb_consumer(i)) for i in range(1, (snap.get(o.HB_CONSUMER_N) or 0) + 1)]
    cons = ", ".join(f"node {x >> 16 & 0x7F} {x & 0xFFFF} ms" for x in hb if x) or "off"
    lines.append(f"  heartbeat: producer 0x1017 {v(o.HB_PRODUCER)} ms, consumer 0x1016 {cons}")
    lines.append(
        f"  modes: 0x6060 {v(o.MODE)}, 0x6061 {v(o.MODE_DISPLAY)}; 0x605A quick stop {v(o.QUICK_STOP)}, "
        f"0x6007 abort option {v(o.ABORT_OPTION)}; 0x6041 statusword {v(o.STATUSWORD, '0x{:04X}')}"
    )
    lines.append(
        f"  scaling: 0x6076 rated torque {v(o.RATED_TORQUE)} mN m, "
        f"0x6091 gear {v(o.GEAR_MOTOR)}:{v(o.GEAR_SHAFT)}, "
        f"0x608F encoder {v(o.ENCODER_INC)} inc per {v(o.ENCODER_REV)} rev; "
        f"SYNC 0x1005 {v(o.SYNC_COB_ID, '0x{:X}')}"
    )
    return "\n".join(lines)


def _check(bus: Any, plans: list[Any], commission: Any) -> int:
    lines: list[str] = []
    answered = 0
    for plan in plans:
        snap = commission.read_node(bus, plan.node, [e.obj for e in plan.expects])
        if not snap.values:
            lines.append(
                f"node {plan.node} ({plan.role}): no answer: {snap.failed.get((0x1000, 0))} "
                "(powered? node id set? the SDO server's COB-ids 0x600/0x580 + node?)"
            )
            continue
        answered += 1
        bad = commission.mismatches(plan, snap)
        lines.extend(bad)
        if not bad:
            print(
                f"node {plan.node} ({plan.role}): OK, "
                f"{len(plan.expects) + len(plan.ratios)} checks ({plan.file.name})"
            )
    for ln in lines:
        print(ln)
    if answered == 0:
        raise HostError(_nobody(bus.channel))
    if lines:
        print(f"check: {len(lines)} mismatch(es) on {len(plans)} node(s)")
        return 1
    print(f"check: {len(plans)} node(s) as configured")
    return 0


def _configure(bus: Any, plans: list[Any], store: bool, commission: Any) -> int:
    failed = 0
    for plan in plans:
        try:
            commission.configure(bus, plan, print)
            if store:
                commission.store(bus, plan)
                print(f"node {plan.node} ({plan.role}): parameters stored (0x1010)")
        except commission.ConfigureError as exc:
            print(exc)
            failed += 1
    status = _check(bus, plans, commission)
    return 1 if failed else status
