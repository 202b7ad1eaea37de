/* od.c - the simulated CiA 402 drive's object dictionary: entries, value checks, computed objects, EDS/DCF loader. */
#include <ctype.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>

#include "od.h"

#define RO      OD_RO
#define RW      OD_RW
#define CO      OD_CONST
#define U8      OD_UNSIGNED8
#define U16     OD_UNSIGNED16
#define U32     OD_UNSIGNED32
#define I8      OD_INTEGER8
#define I16     OD_INTEGER16
#define I32     OD_INTEGER32
#define VS      OD_VISIBLE_STRING
#define P       OD_PDO
#define N       OD_NODE
#define C       (OD_COMPUTED | OD_PDO)
#define HIGHEST "Highest sub-index supported"

/* Every object but the PDO parameters (generated below), sorted by index and sub-index.
 * drives/README.md documents each; drives/ovf-drive.eds is generated from this table. */
static const od_desc FIXED[] = {
    {0x1000, 0, U32, RO, 0, 0x00020192, NULL, "Device type", "Device type"}, /* CiA 402, servo drive */
    {0x1001, 0, U8, RO, P, 0, NULL, "Error register", "Error register"},
    {0x1003, 0, U8, RW, 0, 0, NULL, "Pre-defined error field", "Number of errors"},
    {0x1003, 1, U32, RO, 0, 0, NULL, "Pre-defined error field", "Standard error field 1"},
    {0x1003, 2, U32, RO, 0, 0, NULL, "Pre-defined error field", "Standard error field 2"},
    {0x1003, 3, U32, RO, 0, 0, NULL, "Pre-defined error field", "Standard error field 3"},
    {0x1003, 4, U32, RO, 0, 0, NULL, "Pre-defined error field", "Standard error field 4"},
    {0x1005, 0, U32, RW, 0, 0x80, NULL, "COB-ID SYNC", "COB-ID SYNC"},
    {0x1008, 0, VS, CO, 0, 0, "OVF joint drive", "Manufacturer device name", "Manufacturer device name"},
    {0x100A, 0, VS, CO, 0, 0, "hil/plant 2", "Manufacturer software version", "Manufacturer software version"},
    {0x1014, 0, U32, RW, N, 0x80, NULL, "COB-ID EMCY", "COB-ID EMCY"},
    {0x1016, 0, U8, RO, 0, 1, NULL, "Consumer heartbeat time", HIGHEST},
    {0x1016, 1, U32, RW, 0, 0x007F012C, NULL, "Consumer heartbeat time", "Consumer heartbeat time 1"},
    {0x1017, 0, U16, RW, 0, 100, NULL, "Producer heartbeat time", "Producer heartbeat time"},
    {0x1018, 0, U8, RO, 0, 4, NULL, "Identity object", HIGHEST},
    {0x1018, 1, U32, RO, 0, 0x004F5646, NULL, "Identity object", "Vendor-ID"},
    {0x1018, 2, U32, RO, 0, 0x00000402, NULL, "Identity object", "Product code"},
    {0x1018, 3, U32, RO, 0, 0x00020000, NULL, "Identity object", "Revision number"},
    {0x1018, 4, U32, RO, N, 0, NULL, "Identity object", "Serial number"},
    {0x1019, 0, U8, RW, 0, 0, NULL, "Synchronous counter overflow value", "Synchronous counter overflow value"},
    {0x1200, 0, U8, RO, 0, 2, NULL, "SDO server parameter", HIGHEST},
    {0x1200, 1, U32, RO, N, 0x600, NULL, "SDO server parameter", "COB-ID client to server"},
    {0x1200, 2, U32, RO, N, 0x580, NULL, "SDO server parameter", "COB-ID server to client"},
    /* PDO parameters 0x1400-0x1403, 0x1600-0x1603, 0x1800-0x1803, 0x1A00-0x1A03 here */
    {0x2100, 0, U16, RW, 0, 0, NULL, "Switch-on delay", "Switch-on delay"},
    {0x2101, 0, U16, RW, 0, 0, NULL, "Enable delay", "Enable delay"},
    {0x2102, 0, U16, RW, 0, 0, NULL, "Brake release delay", "Brake release delay"},
    {0x2103, 0, U16, RW, 0, 10, NULL, "Quick stop ramp time", "Quick stop ramp time"},
    {0x2104, 0, U16, RW, 0, 20, NULL, "Initialisation time", "Initialisation time"},
    {0x2C01, 0, I16, RO, C, 0, NULL, "Velocity actual value 16 bit", "Velocity actual value 16 bit"},
    {0x6007, 0, I16, RW, 0, 1, NULL, "Abort connection option code", "Abort connection option code"},
    {0x603F, 0, U16, RO, P, 0, NULL, "Error code", "Error code"},
    {0x6040, 0, U16, RW, P, 0, NULL, "Controlword", "Controlword"},
    {0x6041, 0, U16, RO, C, 0, NULL, "Statusword", "Statusword"},
    {0x605A, 0, I16, RW, 0, 2, NULL, "Quick stop option code", "Quick stop option code"},
    {0x6060, 0, I8, RW, P, 0, NULL, "Modes of operation", "Modes of operation"},
    {0x6061, 0, I8, RO, P, 0, NULL, "Modes of operation display", "Modes of operation display"},
    {0x6064, 0, I32, RO, C, 0, NULL, "Position actual value", "Position actual value"},
    {0x606C, 0, I32, RO, C, 0, NULL, "Velocity actual value", "Velocity actual value"},
    {0x6071, 0, I16, RW, P, 0, NULL, "Target torque", "Target torque"},
    {0x6072, 0, U16, RO, OD_COMPUTED, 400, NULL, "Max torque", "Max torque"},
    {0x6076, 0, U32, RO, OD_COMPUTED, 100, NULL, "Motor rated torque", "Motor rated torque"},
    {0x6077, 0, I16, RO, C, 0, NULL, "Torque actual value", "Torque actual value"},
    {0x607E, 0, U8, RO, OD_COMPUTED, 0, NULL, "Polarity", "Polarity"},
    {0x608F, 0, U8, RO, 0, 2, NULL, "Position encoder resolution", HIGHEST},
    {0x608F, 1, U32, RO, OD_COMPUTED, 524288, NULL, "Position encoder resolution", "Encoder increments"},
    {0x608F, 2, U32, RO, OD_COMPUTED, 100, NULL, "Position encoder resolution", "Motor revolutions"},
    {0x6091, 0, U8, RO, 0, 2, NULL, "Gear ratio", HIGHEST},
    {0x6091, 1, U32, RO, OD_COMPUTED, 100, NULL, "Gear ratio", "Motor revolutions"},
    {0x6091, 2, U32, RO, OD_COMPUTED, 1, NULL, "Gear ratio", "Shaft revolutions"},
    {0x6502, 0, U32, RO, 0, 0x00000280, NULL, "Supported drive modes", "Supported drive modes"}, /* CSP, CST */
};
#define NFIXED ((int)(sizeof FIXED / sizeof FIXED[0]))
#define NLOW   23                /* FIXED entries below 0x1400 */
#define NPDO   (4 * (3 + 9) * 2) /* 4 RPDOs and 4 TPDOs: communication (3 subs) + mapping (9 subs) */
#define NSLOTS (NFIXED + NPDO)
_Static_assert(NSLOTS <= HILP_OD_SIZE, "HILP_OD_SIZE too small for the object dictionary");

static const char *const PDO_NAMES[2][2][4] = {
    {{"RPDO1 communication parameter", "RPDO2 communication parameter", "RPDO3 communication parameter",
      "RPDO4 communication parameter"},
     {"RPDO1 mapping parameter", "RPDO2 mapping parameter", "RPDO3 mapping parameter", "RPDO4 mapping parameter"}},
    {{"TPDO1 communication parameter", "TPDO2 communication parameter", "TPDO3 communication parameter",
      "TPDO4 communication parameter"},
     {"TPDO1 mapping parameter", "TPDO2 mapping parameter", "TPDO3 mapping parameter", "TPDO4 mapping parameter"}},
};
static const char *const MAP_NAMES[9] = {"Number of mapped objects", "Mapped object 1", "Mapped object 2",
                                         "Mapped object 3",          "Mapped object 4", "Mapped object 5",
                                         "Mapped object 6",          "Mapped object 7", "Mapped object 8"};
/* RPDO1: controlword, target torque; TPDO1: statusword, position; TPDO2: velocity (docs/can.md
 * sections 4-5, the firmware's layout: firmware/canopen.c co_pdo_layout). The others are disabled and
 * unmapped. MAP_COUNT[tx][n] entries of MAP_DEFAULT[tx][n]. */
static const int64_t MAP_DEFAULT[2][2][2] = {{{0x60400010, 0x60710010}, {0, 0}},
                                             {{0x60410010, 0x60640020}, {0x606C0020, 0}}};
static const int MAP_COUNT[2][4] = {{2, 0, 0, 0}, {2, 1, 0, 0}};

/* Descriptor of PDO slot p (0..NPDO): RPDO communication, RPDO mapping, TPDO communication, TPDO
 * mapping, 4 of each. */
static void pdo_desc(int p, od_desc *e)
{
    int tx = p >= NPDO / 2, q = p % (NPDO / 2), map = q >= 12, n, sub;
    if (!map) {
        n = q / 3;
        sub = q % 3;
    } else {
        n = (q - 12) / 9;
        sub = (q - 12) % 9;
    }
    memset(e, 0, sizeof *e);
    e->index = (uint16_t)((tx ? 0x1800 : 0x1400) + (map ? 0x200 : 0) + n);
    e->sub = (uint8_t)sub;
    e->object_name = PDO_NAMES[tx][map][n];
    if (!map) {
        static const char *const COMM[3] = {HIGHEST, "COB-ID", "Transmission type"};
        e->name = COMM[sub];
        e->type = sub == 1 ? U32 : U8;
        e->access = sub == 0 ? RO : RW;
        if (sub == 0)
            e->def = 2;
        else if (sub == 1) {
            static const int64_t BASE[2][4] = {{0x200, 0x300, 0x400, 0x500}, {0x180, 0x280, 0x380, 0x480}};
            e->def = BASE[tx][n] | (MAP_COUNT[tx][n] ? 0 : 0x80000000);
            e->flags = N;
        } else
            e->def = 1; /* synchronous, every SYNC */
    } else {
        e->name = MAP_NAMES[sub];
        e->type = sub == 0 ? U8 : U32;
        e->access = RW;
        if (MAP_COUNT[tx][n])
            e->def = sub == 0 ? MAP_COUNT[tx][n] : sub <= MAP_COUNT[tx][n] ? MAP_DEFAULT[tx][n][sub - 1] : 0;
    }
}

int od_desc_of(int k, od_desc *out)
{
    if (k < 0 || k >= NSLOTS) return 0;
    if (k < NLOW)
        *out = FIXED[k];
    else if (k < NLOW + NPDO)
        pdo_desc(k - NLOW, out);
    else
        *out = FIXED[k - NPDO];
    return 1;
}

int hilp_od_slot(uint16_t index, uint8_t sub)
{
    int tx = index >= 0x1800 && index <= 0x1A03, rx = index >= 0x1400 && index <= 0x1603;
    if (tx || rx) {
        int base = NLOW + (tx ? NPDO / 2 : 0), off = index - (tx ? 0x1800 : 0x1400);
        if (off <= 3 && sub <= 2) return base + off * 3 + sub;
        if (off >= 0x200 && off <= 0x203 && sub <= 8) return base + 12 + (off - 0x200) * 9 + sub;
        return -1;
    }
    uint32_t key = (uint32_t)index << 8 | sub;
    int lo = 0, hi = NFIXED - 1; /* FIXED is sorted (test_drive.c checks the slot order) */
    while (lo <= hi) {
        int mid = (lo + hi) / 2;
        uint32_t k = (uint32_t)FIXED[mid].index << 8 | FIXED[mid].sub;
        if (k == key) return mid < NLOW ? mid : mid + NPDO;
        if (k < key)
            lo = mid + 1;
        else
            hi = mid - 1;
    }
    return -1;
}

int od_index_exists(uint16_t index)
{
    for (int sub = 0; sub < 9; sub++)
        if (hilp_od_slot(index, (uint8_t)sub) >= 0) return 1;
    return 0;
}

int od_size(const od_desc *e)
{
    switch (e->type) {
    case OD_BOOLEAN:
    case OD_INTEGER8:
    case OD_UNSIGNED8:
        return 1;
    case OD_INTEGER16:
    case OD_UNSIGNED16:
        return 2;
    case OD_VISIBLE_STRING:
        return e->text ? (int)strlen(e->text) : 0;
    default:
        return 4;
    }
}

static int64_t type_min(uint16_t t)
{
    return t == I8 ? -128 : t == I16 ? -32768 : t == I32 ? -2147483647 - 1 : 0;
}

static int64_t type_max(uint16_t t)
{
    switch (t) {
    case OD_BOOLEAN:
        return 1;
    case OD_INTEGER8:
        return 127;
    case OD_INTEGER16:
        return 32767;
    case OD_INTEGER32:
        return 2147483647;
    case OD_UNSIGNED8:
        return 255;
    case OD_UNSIGNED16:
        return 65535;
    default:
        return 4294967295;
    }
}

/* CiA 301 restricted COB-ids (NMT, SYNC/EMCY range, TIME, SDO, heartbeat, LSS): not for a PDO. */
static int cob_restricted(uint32_t id)
{
    return id == 0 || (id >= 0x001 && id <= 0x07F) || (id >= 0x101 && id <= 0x180) || (id >= 0x581 && id <= 0x5FF) ||
           (id >= 0x601 && id <= 0x67F) || (id >= 0x6E0 && id <= 0x6FF) || (id >= 0x701 && id <= 0x7FF);
}

/* Checks a PDO mapping of count entries starting at slot first + 1 (count from sub 0). */
static uint32_t check_mapping(const hilp_drive_emu *d, int first, int64_t count, int rx)
{
    if (count > 8) return SDO_MAP_LEN;
    int bits = 0;
    for (int i = 1; i <= count; i++) {
        uint32_t m = (uint32_t)d->od[first + i];
        int k = hilp_od_slot((uint16_t)(m >> 16), (uint8_t)(m >> 8));
        od_desc e;
        if (k < 0 || !od_desc_of(k, &e) || !(e.flags & OD_PDO) || (rx && e.access != RW) ||
            (int)(m & 0xFF) != 8 * od_size(&e))
            return SDO_NO_MAP;
        bits += (int)(m & 0xFF);
    }
    return bits > 64 ? SDO_MAP_LEN : 0;
}

/* The checks of a value v for slot k beyond its type's range; sdo: also the order CiA 301 asks of a
 * PDO reconfiguration over SDO (a DCF or commissioning sets the final values at once). */
static uint32_t check_value(const hilp_drive_emu *d, int k, const od_desc *e, int64_t v, int sdo)
{
    if (e->index >= 0x1400 && e->index <= 0x1A03) {
        int rx = e->index < 0x1800, map = (e->index & 0x0200) != 0;
        int comm = hilp_od_slot((uint16_t)(e->index & ~0x0200), 1);
        int valid = !((uint32_t)d->od[comm] & 0x80000000u);
        if (!map && e->sub == 1) {
            uint32_t id = (uint32_t)v & 0x1FFFFFFFu;
            if (((uint32_t)v & 0x20000000u) || id > 0x7FF || cob_restricted(id))
                return SDO_BAD_VALUE; /* 29-bit ids are not supported */
            if (sdo && valid && !((uint32_t)v & 0x80000000u) && id != ((uint32_t)d->od[k] & 0x7FF))
                return SDO_BAD_VALUE; /* a valid PDO's COB-id changes only through invalid */
        } else if (!map && e->sub == 2) {
            if (v > 240 && v < 254) return SDO_BAD_VALUE; /* reserved, and RTR-only types 252/253 are not supported */
        } else if (map && !sdo) {
            return e->sub == 0 && v > 8 ? SDO_MAP_LEN : 0; /* entries checked by od_check_mappings */
        } else if (map) {
            if (valid) return SDO_UNSUPPORTED; /* mapping changes only while the PDO is invalid */
            int first = k - e->sub;
            if (e->sub == 0) return check_mapping(d, first, v, rx);
            if (d->od[first] != 0) return SDO_UNSUPPORTED; /* entries only while sub 0 is 0 */
        }
        return 0;
    }
    switch (e->index) {
    case 0x1003:
        return v == 0 ? 0 : SDO_BAD_VALUE; /* only 0: clear the history */
    case 0x1005:
        return ((uint32_t)v & 0x60000000u) || ((uint32_t)v & 0x1FFFFFFFu) > 0x7FF ? SDO_BAD_VALUE : 0;
    case 0x1019:
        return v == 1 || v > 240 ? SDO_BAD_VALUE : 0;
    case 0x6007:
        return v < 0 || v > 3 ? SDO_BAD_VALUE : 0;
    case 0x605A:
        return v < 0 || v > 8 ? SDO_BAD_VALUE : 0;
    case 0x6060:
        return v == 0 || v == 8 || v == 10 ? 0 : SDO_BAD_VALUE; /* 0x6502: CSP, CST */
    default:
        return 0;
    }
}

static uint32_t store(hilp_drive_emu *d, int k, int64_t v, int sdo)
{
    od_desc e;
    if (!od_desc_of(k, &e)) return SDO_NO_OBJECT;
    if (e.access != RW) return SDO_READ_ONLY;
    if (v > type_max(e.type)) return SDO_VALUE_HIGH;
    if (v < type_min(e.type)) return SDO_VALUE_LOW;
    uint32_t abort = check_value(d, k, &e, v, sdo);
    if (abort) return abort;
    d->od[k] = v;
    if (e.index == 0x1003)
        for (int i = 1; i <= 4; i++)
            d->od[k + i] = 0;
    if (e.index == 0x6060) d->od[hilp_od_slot(0x6061, 0)] = v;
    return 0;
}

uint32_t od_write(hilp_drive_emu *d, int k, int64_t v)
{
    return store(d, k, v, 1);
}

uint32_t od_check_mappings(const hilp_drive_emu *d)
{
    for (int n = 0; n < 8; n++) {
        int first = hilp_od_slot((uint16_t)((n < 4 ? 0x1600 : 0x1A00) + n % 4), 0);
        uint32_t abort = check_mapping(d, first, d->od[first], n < 4);
        if (abort) return abort;
    }
    return 0;
}

/* Integral ratio num / den of x (den a power of ten up to 1000, reduced). */
static void ratio(double x, uint32_t *num, uint32_t *den)
{
    uint32_t d = 1;
    while (d < 1000 && fabs(x * d - round(x * d)) > 1e-9)
        d *= 10;
    uint32_t n = (uint32_t)fmax(0.0, fmin(4294967295.0, round(x * d)));
    while (d > 1 && n % 10 == 0) {
        n /= 10;
        d /= 10;
    }
    *num = n;
    *den = d;
}

int64_t od_read(const hilp_bus *b, const hilp_state *s, const hilp_config *c, int joint, int k)
{
    od_desc e;
    if (!od_desc_of(k, &e) || joint < 0 || joint > 2) return 0;
    const hilp_drive_emu *d = &b->drive[joint];
    if (!(e.flags & OD_COMPUTED)) return d->od[k];
    const hilp_drive *dr = &c->drive[joint];
    uint32_t num, den;
    switch (e.index) {
    case 0x6041:
        return hilp_statusword(b, c, joint);
    case 0x6064:
        return d->last_position;
    case 0x606C:
        return d->last_velocity;
    case 0x2C01:
        return d->last_velocity > 32767 ? 32767 : d->last_velocity < -32767 ? -32767 : d->last_velocity;
    case 0x6077:
        return s ? hilp_target_of_torque(c, joint, s->tau[joint]) : 0;
    case 0x6076:
        return (int64_t)round(dr->rated_torque_mNm);
    case 0x6072: /* the torque limit in per mille of 0x6076 (65535: none) */
        if (!(c->effects & HILP_TORQUE_LIMIT)) return 65535;
        return (int64_t)fmin(65535.0, round(c->torque_limit_Nm / (dr->gear_ratio * dr->rated_torque_mNm * 1e-6)));
    case 0x607E:
        return dr->direction < 0 ? 0xC0 : 0x00; /* position and velocity polarity */
    case 0x608F:                                /* increments per joint turn = per gear_ratio motor revolutions */
        ratio(dr->gear_ratio, &num, &den);
        return e.sub == 1 ? (int64_t)round(dr->counts_per_rev * den) : (int64_t)num;
    case 0x6091:
        ratio(dr->gear_ratio, &num, &den);
        return e.sub == 1 ? (int64_t)num : (int64_t)den;
    default:
        return 0;
    }
}

void hilp_drive_init(hilp_drive_emu *d, int node_id)
{
    memset(d, 0, sizeof *d);
    d->node_id = node_id;
    od_desc e;
    for (int k = 0; od_desc_of(k, &e); k++)
        d->od_init[k] = d->od[k] = e.def + ((e.flags & OD_NODE) ? node_id : 0);
    d->nmt = HILP_NMT_PRE_OPERATIONAL;
    d->state = d->pending = HILP_NOT_READY;
    d->emcy_inject_code = 0x2310; /* continuous over current */
    d->sync_counter = -1;
    for (int n = 0; n < 4; n++)
        d->rpdo_latched_len[n] = d->tpdo_last_len[n] = -1;
}

uint32_t hilp_drive_configure(hilp_drive_emu *d, uint16_t index, uint8_t sub, int64_t value)
{
    int k = hilp_od_slot(index, sub);
    if (k < 0) return od_index_exists(index) ? SDO_NO_SUB : SDO_NO_OBJECT;
    hilp_drive_emu work = *d;
    uint32_t abort = store(&work, k, value, 0);
    if (!abort && index >= 0x1600 && index <= 0x1A03 && sub == 0) abort = od_check_mappings(&work);
    if (abort) return abort;
    for (int i = 0; i < HILP_OD_SIZE; i++)
        if (work.od[i] != d->od[i])
            work.od_init[i] = work.od[i]; /* with what od_write touched beside k (0x6061, 0x1003) */
    *d = work;
    return 0;
}

static const char *access_name(uint8_t a)
{
    return a == OD_RW ? "rw" : a == OD_CONST ? "const" : "ro";
}

int hilp_od_describe(int i, uint16_t *index, uint8_t *sub, uint16_t *data_type, const char **access, int *pdo_mappable,
                     int64_t *default_value, int *node_relative, const char **text, const char **object_name,
                     const char **name)
{
    od_desc e;
    if (!od_desc_of(i, &e)) return 0;
    *index = e.index;
    *sub = e.sub;
    *data_type = e.type;
    *access = access_name(e.access);
    *pdo_mappable = (e.flags & OD_PDO) != 0;
    *default_value = e.def;
    *node_relative = (e.flags & OD_NODE) != 0;
    *text = e.text;
    *object_name = e.object_name;
    *name = e.name;
    return 1;
}

/* --- EDS / DCF (CiA 306) loader --- */

static void trim(char *s)
{
    size_t n = strlen(s);
    while (n && isspace((unsigned char)s[n - 1]))
        s[--n] = 0;
    size_t i = 0;
    while (s[i] && isspace((unsigned char)s[i]))
        i++;
    memmove(s, s + i, n - i + 1);
}

/* An integer of CiA 306: decimal, 0x hex or 0 octal, optionally with $NODEID added. */
static int parse_value(const char *text, int node, int64_t *out)
{
    char buf[64];
    size_t n = 0;
    int64_t add = 0;
    for (const char *p = text; *p && n + 1 < sizeof buf; p++) {
        if (strncmp(p, "$NODEID", 7) == 0) {
            add += node;
            p += 6;
        } else if (!isspace((unsigned char)*p)) {
            buf[n++] = *p;
        }
    }
    buf[n] = 0;
    char *s = buf;
    while (*s == '+')
        s++;
    size_t len = strlen(s);
    while (len && s[len - 1] == '+')
        s[--len] = 0;
    if (!*s) {
        *out = add;
        return add != 0 || strstr(text, "$NODEID") != NULL;
    }
    char *end;
    long long v = strtoll(s, &end, 0);
    if (*end) return 0;
    *out = v + add;
    return 1;
}

typedef struct {
    int slot; /* -1: not an entry section */
    char data_type[16], access[16], def[80], param[80];
    int has_def, has_param;
} section;

static int fail(char *err, size_t cap, int line, const char *what, unsigned index, unsigned sub)
{
    if (cap) snprintf(err, cap, "line %d: %s (object 0x%04X sub %u)", line, what, index, sub);
    return -1;
}

/* Applies one finished section; 0, or -1 with err. */
static int apply(hilp_drive_emu *d, const section *sec, int line, int *seen, char *err, size_t cap)
{
    if (sec->slot < 0) return 0;
    od_desc e;
    od_desc_of(sec->slot, &e);
    int64_t type = 0;
    if (!parse_value(sec->data_type, 0, &type) || type != e.type)
        return fail(err, cap, line, "DataType differs from the drive's", e.index, e.sub);
    char acc[16];
    size_t i = 0;
    for (; sec->access[i] && i + 1 < sizeof acc; i++)
        acc[i] = (char)tolower((unsigned char)sec->access[i]);
    acc[i] = 0;
    if (strcmp(acc, access_name(e.access)) != 0)
        return fail(err, cap, line, "AccessType differs from the drive's", e.index, e.sub);
    seen[sec->slot] = 1;
    const char *value = sec->has_param ? sec->param : sec->has_def ? sec->def : NULL;
    if (!value || (e.flags & OD_COMPUTED)) return 0;
    if (e.type == OD_VISIBLE_STRING)
        return strcmp(value, e.text) == 0 ? 0 : fail(err, cap, line, "not this drive's string", e.index, e.sub);
    int64_t v;
    if (!parse_value(value, d->node_id, &v))
        return fail(err, cap, line, "value is not a CiA 306 integer", e.index, e.sub);
    if (e.access != OD_RW) {
        if (v != d->od[sec->slot]) return fail(err, cap, line, "read-only value is not this drive's", e.index, e.sub);
        return 0;
    }
    uint32_t abort = store(d, sec->slot, v, 0);
    if (abort) {
        char what[64];
        snprintf(what, sizeof what, "value refused, SDO abort 0x%08X", (unsigned)abort);
        return fail(err, cap, line, what, e.index, e.sub);
    }
    return 0;
}

int hilp_drive_load_dcf(hilp_drive_emu *d, const char *text, int complete, char *err, size_t err_cap)
{
    int seen[HILP_OD_SIZE] = {0};
    section sec = {.slot = -1};
    int line = 0, loaded = 0;
    hilp_drive_emu work = *d; /* all or nothing */
    const char *p = text;
    while (*p) {
        char buf[256];
        size_t n = 0;
        while (*p && *p != '\n') {
            if (n + 1 < sizeof buf) buf[n++] = *p;
            p++;
        }
        if (*p) p++;
        buf[n] = 0;
        line++;
        trim(buf);
        if (!buf[0] || buf[0] == ';') continue;
        if (buf[0] == '[') {
            if (apply(&work, &sec, line, seen, err, err_cap) != 0) return -1;
            loaded += sec.slot >= 0;
            memset(&sec, 0, sizeof sec);
            sec.slot = -1;
            unsigned index = 0, sub = 0;
            int hex4 = strlen(buf) >= 6;
            for (int i = 1; i <= 4 && hex4; i++)
                hex4 = isxdigit((unsigned char)buf[i]) != 0;
            if (hex4 && (buf[5] == ']' || strncasecmp(buf + 5, "sub", 3) == 0)) {
                index = (unsigned)strtoul((char[5]){buf[1], buf[2], buf[3], buf[4], 0}, NULL, 16);
                int is_sub = buf[5] != ']';
                char *end = NULL;
                if (is_sub) {
                    sub = (unsigned)strtoul(buf + 8, &end, 16);
                    if (end == buf + 8 || *end != ']' || sub > 255)
                        return fail(err, err_cap, line, "bad section name", index, 0);
                }
                sec.slot = hilp_od_slot((uint16_t)index, (uint8_t)sub);
                if (sec.slot < 0) return fail(err, err_cap, line, "the drive has no such object", index, sub);
            }
            continue;
        }
        char *eq = strchr(buf, '=');
        if (!eq || sec.slot < 0) continue;
        *eq = 0;
        char *key = buf, *val = eq + 1;
        trim(key);
        trim(val);
        if (strcasecmp(key, "DataType") == 0)
            snprintf(sec.data_type, sizeof sec.data_type, "%s", val);
        else if (strcasecmp(key, "AccessType") == 0)
            snprintf(sec.access, sizeof sec.access, "%s", val);
        else if (strcasecmp(key, "DefaultValue") == 0) {
            snprintf(sec.def, sizeof sec.def, "%s", val);
            sec.has_def = 1;
        } else if (strcasecmp(key, "ParameterValue") == 0) {
            snprintf(sec.param, sizeof sec.param, "%s", val);
            sec.has_param = 1;
        } else if (strcasecmp(key, "ObjectType") == 0 && sec.slot >= 0) {
            int64_t ot = 0;
            if (parse_value(val, 0, &ot) && ot != 7)
                sec.slot = -1; /* ARRAY / RECORD header: its entries are the [....subN] sections */
        }
    }
    if (apply(&work, &sec, line, seen, err, err_cap) != 0) return -1;
    loaded += sec.slot >= 0;
    uint32_t abort = od_check_mappings(&work);
    if (abort) {
        if (err_cap) snprintf(err, err_cap, "a PDO mapping is refused (SDO abort 0x%08X)", (unsigned)abort);
        return -1;
    }
    od_desc e;
    for (int k = 0; complete && od_desc_of(k, &e); k++)
        if (!seen[k]) return fail(err, err_cap, line, "missing in the file", e.index, e.sub);
    for (int k = 0; k < HILP_OD_SIZE; k++)
        work.od_init[k] = work.od[k];
    *d = work;
    return loaded;
}
