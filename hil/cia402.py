"""Simulated CiA 301/402 joint drive (docs/can.md): NMT, controlword state machine, PDOs, heartbeat, EMCY."""

from __future__ import annotations

import enum
import math
import struct
from dataclasses import dataclass, field

# NMT states as carried in heartbeats (CiA 301).
NMT_BOOTUP = 0x00
NMT_STOPPED = 0x04
NMT_OPERATIONAL = 0x05
NMT_PRE_OPERATIONAL = 0x7F

# NMT commands (byte 0 of COB-id 0x000).
NMT_CMD_START = 0x01
NMT_CMD_STOP = 0x02
NMT_CMD_PRE_OPERATIONAL = 0x80
NMT_CMD_RESET_NODE = 0x81
NMT_CMD_RESET_COMM = 0x82

MODE_CST = 10  # 0x6060 cyclic synchronous torque

# EMCY error codes the simulated drive raises (CiA 402 / CiA 301 classes).
EMCY_NO_ERROR = 0x0000
EMCY_OVERCURRENT = 0x2310  # "continuous over current": used by the EMCY drill
EMCY_HEARTBEAT = 0x8130  # life guard / heartbeat consumer error (firmware heartbeat lost)
EMCY_PDO_LENGTH = 0x8210  # RPDO not processed due to length error
ERROR_REGISTER_GENERIC = 0x01
ERROR_REGISTER_CURRENT = 0x02
ERROR_REGISTER_COMMUNICATION = 0x10

_TPDO = struct.Struct("<HiH")  # statusword, position (int32), velocity (int16 stored as uint16 bits)
_RPDO = struct.Struct("<Hhb")
_EMCY = struct.Struct("<HB5s")


class State(enum.Enum):
    """CiA 402 power state machine states."""

    NOT_READY = "not ready to switch on"
    SWITCH_ON_DISABLED = "switch on disabled"
    READY = "ready to switch on"
    SWITCHED_ON = "switched on"
    OPERATION_ENABLED = "operation enabled"
    QUICK_STOP_ACTIVE = "quick stop active"
    FAULT_REACTION = "fault reaction active"
    FAULT = "fault"


# Statusword per state (docs/can.md section 7); bit 9 "remote" is set as a real drive does, so the
# firmware's masks are exercised.
STATUSWORD = {
    State.NOT_READY: 0x0000,
    State.SWITCH_ON_DISABLED: 0x0040,
    State.READY: 0x0021,
    State.SWITCHED_ON: 0x0023,
    State.OPERATION_ENABLED: 0x0027,
    State.QUICK_STOP_ACTIVE: 0x0007,
    State.FAULT_REACTION: 0x000F,
    State.FAULT: 0x0008,
}
REMOTE_BIT = 0x0200


def decode_statusword(sw: int) -> State:
    """The state a statusword shows (the decoding table of docs/can.md section 7)."""
    for state, mask, value in (
        (State.NOT_READY, 0x004F, 0x0000),
        (State.SWITCH_ON_DISABLED, 0x004F, 0x0040),
        (State.READY, 0x006F, 0x0021),
        (State.SWITCHED_ON, 0x006F, 0x0023),
        (State.OPERATION_ENABLED, 0x006F, 0x0027),
        (State.QUICK_STOP_ACTIVE, 0x006F, 0x0007),
        (State.FAULT_REACTION, 0x004F, 0x000F),
        (State.FAULT, 0x004F, 0x0008),
    ):
        if sw & mask == value:
            return state
    raise ValueError(f"statusword 0x{sw:04x} matches no CiA 402 state")


def next_state(state: State, cw: int, cw_prev: int) -> State:
    """One CiA 402 transition for controlword cw (cw_prev: the previous one, for the fault-reset edge).

    Quick stop option code 2 (0x605A): Quick stop active leaves only to Switch on disabled (see
    Drive.sync for the ramp); it is not re-enabled by Enable operation.
    """
    if state is State.FAULT:
        if cw & 0x80 and not cw_prev & 0x80:
            return State.SWITCH_ON_DISABLED  # transition 15 on the rising edge of bit 7
        return state
    if state in (State.NOT_READY, State.FAULT_REACTION):
        return state  # left by the drive itself
    if cw & 0x80:
        return state  # fault reset bit set outside Fault: no other command is evaluated
    disable_voltage = cw & 0x0002 == 0
    quick_stop = cw & 0x0006 == 0x0002
    shutdown = cw & 0x0007 == 0x0006
    switch_on = cw & 0x000F == 0x0007
    enable = cw & 0x000F == 0x000F
    if state is State.SWITCH_ON_DISABLED:
        return State.READY if shutdown else state  # 2
    if state is State.READY:
        if disable_voltage or quick_stop:
            return State.SWITCH_ON_DISABLED  # 7
        if switch_on:
            return State.SWITCHED_ON  # 3
        if enable:
            return State.OPERATION_ENABLED  # 3 + 4, as EPOS drives accept
        return state
    if state is State.SWITCHED_ON:
        if disable_voltage or quick_stop:
            return State.SWITCH_ON_DISABLED  # 10
        if shutdown:
            return State.READY  # 6
        if enable:
            return State.OPERATION_ENABLED  # 4
        return state
    if state is State.OPERATION_ENABLED:
        if disable_voltage:
            return State.SWITCH_ON_DISABLED  # 9
        if quick_stop:
            return State.QUICK_STOP_ACTIVE  # 11
        if shutdown:
            return State.READY  # 8
        if switch_on:
            return State.SWITCHED_ON  # 5
        return state
    if state is State.QUICK_STOP_ACTIVE:
        if disable_voltage:
            return State.SWITCH_ON_DISABLED  # 12
        return state
    raise AssertionError(state)


def encode_tpdo(statusword: int, position: int, velocity16: int) -> bytes:
    """TPDO1 payload (8 bytes): statusword, position actual value, 16-bit velocity."""
    return _TPDO.pack(statusword & 0xFFFF, position, velocity16 & 0xFFFF)


def decode_tpdo(data: bytes) -> tuple[int, int, int]:
    sw, pos, v = _TPDO.unpack(data)
    return sw, pos, v - 0x10000 if v & 0x8000 else v


def encode_rpdo(controlword: int, torque_permille: int, mode: int = MODE_CST) -> bytes:
    return _RPDO.pack(controlword, torque_permille, mode)


def decode_rpdo(data: bytes) -> tuple[int, int, int]:
    """(controlword, target torque per mille, mode) of an RPDO1 payload of exactly 5 bytes."""
    cw, tq, mode = _RPDO.unpack(data)
    return int(cw), int(tq), int(mode)


def encode_emcy(code: int, register: int) -> bytes:
    return _EMCY.pack(code, register, b"SIMHL")


def sat16(v: float) -> int:
    return max(-32767, min(32767, round(v)))


@dataclass(frozen=True)
class DriveParams:
    """What a drive knows about its joint (must match the firmware config, docs/can.md sections 4-5)."""

    node_id: int
    rpdo_cob_id: int
    tpdo_cob_id: int
    gear_ratio: float = 100.0
    rated_torque_mnm: float = 100.0
    direction: int = 1
    counts_per_rev: float = 524288.0
    offset_counts: float = 0.0
    velocity_lsb_rpm: float = 1.0
    max_torque_nm: float = 4.0  # drive's own output torque limit (0x6072 equivalent), a disturbance
    quick_stop_ramp_s: float = 0.01  # torque ramp to zero in Quick stop active, then Switch on disabled
    heartbeat_ms: int = 100  # 0x1017
    consumer_timeout_ms: int = 300  # 0x1016 for the firmware's node

    @property
    def nm_per_permille(self) -> float:
        return self.gear_ratio * self.rated_torque_mnm / 1000.0 / 1000.0

    def torque_from_permille(self, permille: int) -> float:
        """Joint torque (N m, joint sign) that a target torque in per mille of the rated torque means."""
        return self.direction * permille * self.nm_per_permille

    def position_counts(self, theta: float) -> int:
        """Encoder reading for joint angle theta (quantised to whole increments)."""
        return math.floor(self.offset_counts + self.direction * theta * self.counts_per_rev / (2 * math.pi))

    def velocity16(self, dtheta: float) -> int:
        """0x2C01 for joint rate dtheta: motor rpm over the LSB, rounded and saturated."""
        rpm = self.direction * dtheta * self.gear_ratio * 60.0 / (2 * math.pi)
        return sat16(rpm / self.velocity_lsb_rpm)


@dataclass
class Drive:
    """One simulated drive. Time is the rig's nominal time in seconds; frames are (cob_id, payload).

    The drive is a pure state machine: the rig feeds it frames and SYNC events and sends what it
    returns. Faults it detects itself (firmware heartbeat lost, RPDO length) or has injected raise
    EMCY and go through Fault reaction active to Fault, with zero torque.
    """

    p: DriveParams
    nmt: int = NMT_PRE_OPERATIONAL
    state: State = State.NOT_READY
    cw: int = 0
    cw_prev: int = 0
    target_permille: int = 0
    mode: int = 0
    rpdo_fresh: bool = False
    master_hb_seen: bool = False
    last_master_hb: float = 0.0
    last_hb_sent: float = -1e9
    qs_started: float = 0.0
    qs_torque: float = 0.0
    torque_cmd: float = 0.0  # N m at the joint, what the current loop is asked for after this SYNC
    emcy_code: int = EMCY_NO_ERROR
    fault_pending: tuple[int, int] | None = None
    out: list[tuple[int, bytes]] = field(default_factory=list)
    heartbeat_enabled: bool = True
    booted: bool = False

    # -- frames from the bus ---------------------------------------------------------------------

    def power_on(self, now: float) -> None:
        """Boot-up message, then pre-operational; Not ready to switch on goes to Switch on disabled."""
        self.nmt = NMT_PRE_OPERATIONAL
        self.state = State.SWITCH_ON_DISABLED
        self.booted = True
        self.out.append((0x700 + self.p.node_id, bytes([NMT_BOOTUP])))
        self.last_hb_sent = now

    def on_nmt(self, data: bytes, now: float) -> None:
        if len(data) != 2 or data[1] not in (0, self.p.node_id):
            return
        cmd = data[0]
        if cmd == NMT_CMD_START:
            self.nmt = NMT_OPERATIONAL
        elif cmd == NMT_CMD_STOP:
            self.nmt = NMT_STOPPED
        elif cmd == NMT_CMD_PRE_OPERATIONAL:
            self.nmt = NMT_PRE_OPERATIONAL
        elif cmd in (NMT_CMD_RESET_NODE, NMT_CMD_RESET_COMM):
            self.cw = self.cw_prev = 0
            self.target_permille = 0
            self.power_on(now)

    def on_rpdo(self, data: bytes) -> None:
        """Latched for the next SYNC (transmission type 1). Ignored unless NMT operational."""
        if self.nmt != NMT_OPERATIONAL:
            return
        if len(data) != 5:
            self.raise_fault(EMCY_PDO_LENGTH, ERROR_REGISTER_COMMUNICATION)
            return
        cw, tq, mode = decode_rpdo(data)
        self.cw, self.target_permille, self.mode = cw, tq, mode
        self.rpdo_fresh = True

    def on_master_heartbeat(self, data: bytes, now: float) -> None:
        if len(data) >= 1:
            self.master_hb_seen = True
            self.last_master_hb = now

    def raise_fault(self, code: int, register: int) -> None:
        """A fault of the drive itself: EMCY now, Fault reaction active, Fault at the next SYNC."""
        if self.state in (State.FAULT, State.FAULT_REACTION):
            return
        self.state = State.FAULT_REACTION
        self.emcy_code = code
        self.out.append((0x080 + self.p.node_id, encode_emcy(code, register)))

    # -- time ------------------------------------------------------------------------------------

    def tick(self, now: float) -> None:
        """Time-driven duties (called at every SYNC and while the bus is idle): heartbeats, consumer."""
        if not self.booted:
            return
        if (
            self.master_hb_seen
            and self.p.consumer_timeout_ms > 0
            and now - self.last_master_hb > self.p.consumer_timeout_ms / 1000.0
            and self.state not in (State.FAULT, State.FAULT_REACTION)
        ):
            self.master_hb_seen = False  # one event per loss
            self.raise_fault(EMCY_HEARTBEAT, ERROR_REGISTER_COMMUNICATION)
        if self.heartbeat_enabled and now - self.last_hb_sent >= self.p.heartbeat_ms / 1000.0 - 1e-9:
            self.last_hb_sent = now
            self.out.append((0x700 + self.p.node_id, bytes([self.nmt])))

    def sync(self, now: float, period: float) -> None:
        """Applies the latched RPDO: state machine, then the torque command for the next period."""
        if self.nmt != NMT_OPERATIONAL:
            self.torque_cmd = 0.0
            return
        if self.state is State.FAULT_REACTION:
            self.state = State.FAULT  # the reaction (torque off) takes one cycle
        else:
            prev = self.state
            self.state = next_state(self.state, self.cw, self.cw_prev)
            if self.state is State.QUICK_STOP_ACTIVE and prev is not State.QUICK_STOP_ACTIVE:
                self.qs_started = now
                self.qs_torque = self.torque_cmd
            if prev is State.FAULT and self.state is State.SWITCH_ON_DISABLED:
                self.emcy_code = EMCY_NO_ERROR
                self.out.append((0x080 + self.p.node_id, encode_emcy(EMCY_NO_ERROR, 0)))
        self.cw_prev = self.cw
        self.rpdo_fresh = False
        if self.state is State.OPERATION_ENABLED and self.mode == MODE_CST:
            tau = self.p.torque_from_permille(self.target_permille)
            lim = self.p.max_torque_nm
            self.torque_cmd = max(-lim, min(lim, tau))
        elif self.state is State.QUICK_STOP_ACTIVE:
            ramp = self.p.quick_stop_ramp_s
            frac = 0.0 if ramp <= 0 else max(0.0, 1.0 - (now - self.qs_started + period) / ramp)
            self.torque_cmd = self.qs_torque * frac
            if frac == 0.0:
                self.state = State.SWITCH_ON_DISABLED  # option code 2: then Switch on disabled
        else:
            self.torque_cmd = 0.0

    def statusword(self) -> int:
        return STATUSWORD[self.state] | REMOTE_BIT

    def tpdo(self, theta: float, dtheta: float) -> tuple[int, bytes]:
        return (
            self.p.tpdo_cob_id,
            encode_tpdo(self.statusword(), self.p.position_counts(theta), self.p.velocity16(dtheta)),
        )

    def take_output(self) -> list[tuple[int, bytes]]:
        out, self.out = self.out, []
        return out
