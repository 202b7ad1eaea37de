"""The objects `host drives` reads, checks and writes: indices, names, data types (CiA 301 / CiA 402)."""

from __future__ import annotations

from dataclasses import dataclass

# CiA 301 data types (object dictionary codes) the tool decodes: (bytes, signed).
DATA_TYPES: dict[int, tuple[int, bool]] = {
    0x0001: (1, False),  # BOOLEAN
    0x0002: (1, True),  # INTEGER8
    0x0003: (2, True),  # INTEGER16
    0x0004: (4, True),  # INTEGER32
    0x0005: (1, False),  # UNSIGNED8
    0x0006: (2, False),  # UNSIGNED16
    0x0007: (4, False),  # UNSIGNED32
}
U8, I8, I16, U16, U32 = 0x0005, 0x0002, 0x0003, 0x0006, 0x0007

N_PDO = 4  # PDOs per direction the tool reads and configures (the pre-defined connection set's four)
RPDO_COMM, RPDO_MAP, TPDO_COMM, TPDO_MAP = 0x1400, 0x1600, 0x1800, 0x1A00
PDO_INVALID = 1 << 31  # COB-ID bit 31: the PDO does not exist / is not valid (CiA 301)
COB_ID_MASK = 0x7FF  # 11-bit identifier
SAVE_SIGNATURE = 0x65766173  # "save", written to 0x1010 sub 1 (CiA 301 store parameters)
CST, CSP = 10, 8  # 0x6060 modes of operation: cyclic synchronous torque / position (CiA 402)


@dataclass(frozen=True)
class Obj:
    """One object entry: index, sub-index, name, data type."""

    index: int
    sub: int
    name: str
    data_type: int

    @property
    def ref(self) -> str:
        return f"0x{self.index:04X}:{self.sub:02X}"


DEVICE_TYPE = Obj(0x1000, 0, "device type", U32)
VENDOR = Obj(0x1018, 1, "vendor-ID", U32)
PRODUCT = Obj(0x1018, 2, "product code", U32)
REVISION = Obj(0x1018, 3, "revision number", U32)
SERIAL = Obj(0x1018, 4, "serial number", U32)
SYNC_COB_ID = Obj(0x1005, 0, "COB-ID SYNC", U32)
SYNC_OVERFLOW = Obj(0x1019, 0, "SYNC counter overflow value", U8)
STORE = Obj(0x1010, 1, "store parameters: all", U32)
HB_CONSUMER_N = Obj(0x1016, 0, "heartbeat consumer entries", U8)
HB_PRODUCER = Obj(0x1017, 0, "producer heartbeat time", U16)
ABORT_OPTION = Obj(0x6007, 0, "abort connection option code", I16)
QUICK_STOP = Obj(0x605A, 0, "quick stop option code", I16)
MODE = Obj(0x6060, 0, "modes of operation", I8)
MODE_DISPLAY = Obj(0x6061, 0, "modes of operation display", I8)
RATED_TORQUE = Obj(0x6076, 0, "motor rated torque (mN m)", U32)
STATUSWORD = Obj(0x6041, 0, "statusword", U16)
ENCODER_INC = Obj(0x608F, 1, "encoder increments", U32)
ENCODER_REV = Obj(0x608F, 2, "encoder motor revolutions", U32)
GEAR_MOTOR = Obj(0x6091, 1, "gear ratio: motor revolutions", U32)
GEAR_SHAFT = Obj(0x6091, 2, "gear ratio: shaft revolutions", U32)

# Read by scan and check beside the PDOs and 0x1016 (whose sub-indices depend on sub 0).
PLAIN: tuple[Obj, ...] = (
    DEVICE_TYPE,
    VENDOR,
    PRODUCT,
    REVISION,
    SERIAL,
    SYNC_COB_ID,
    SYNC_OVERFLOW,
    HB_PRODUCER,
    ABORT_OPTION,
    QUICK_STOP,
    MODE,
    MODE_DISPLAY,
    RATED_TORQUE,
    ENCODER_INC,
    ENCODER_REV,
    GEAR_MOTOR,
    GEAR_SHAFT,
    STATUSWORD,
)


def hb_consumer(sub: int) -> Obj:
    return Obj(0x1016, sub, f"consumer heartbeat time {sub}", U32)


def pdo_name(index: int) -> str:
    """'RPDO1' for 0x1400 or 0x1600, 'TPDO4' for 0x1803 or 0x1A03."""
    kind = "RPDO" if index < TPDO_COMM else "TPDO"
    return f"{kind}{(index & 0xFF) + 1}"


def pdo_cob(comm: int) -> Obj:
    return Obj(comm, 1, f"{pdo_name(comm)} COB-ID", U32)


def pdo_type(comm: int) -> Obj:
    return Obj(comm, 2, f"{pdo_name(comm)} transmission type", U8)


def pdo_count(mapping: int) -> Obj:
    return Obj(mapping, 0, f"{pdo_name(mapping)} number of mapped objects", U8)


def pdo_entry(mapping: int, sub: int) -> Obj:
    return Obj(mapping, sub, f"{pdo_name(mapping)} mapped object {sub}", U32)


def pdo_pairs() -> list[tuple[int, int]]:
    """(communication, mapping) index of every PDO the tool handles, RPDOs first."""
    rp = [(RPDO_COMM + i, RPDO_MAP + i) for i in range(N_PDO)]
    return rp + [(TPDO_COMM + i, TPDO_MAP + i) for i in range(N_PDO)]


def configured(index: int) -> bool:
    """True for the objects whose writable entries a DCF/EDS sets at commissioning (as the firmware's
    boot-up does): heartbeat consumer and producer, PDO parameters, abort connection option, quick stop
    option, modes of operation."""
    return index in (0x1016, 0x1017, 0x6007, 0x605A, 0x6060) or 0x1400 <= index <= 0x1BFF


def decode(data: bytes, data_type: int) -> int:
    """The integer in data (little-endian), truncated to the type's size (an expedited upload with the
    size not indicated carries 4 bytes)."""
    size, signed = DATA_TYPES.get(data_type, (len(data), False))
    if len(data) < size:
        raise ValueError(f"{len(data)} bytes for a {size}-byte object")
    return int.from_bytes(data[:size], "little", signed=signed)


def encode(value: int, data_type: int) -> bytes:
    size, signed = DATA_TYPES[data_type]
    return value.to_bytes(size, "little", signed=signed)


def mapping_text(entry: int) -> str:
    """0x60400010 -> '0x6040:00/16'."""
    return f"0x{entry >> 16:04X}:{(entry >> 8) & 0xFF:02X}/{entry & 0xFF}"
