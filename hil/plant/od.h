/* od.h - the simulated drive's object dictionary (od.c) and SDO server (sdo.c): internal interface of hil/plant. */
#ifndef HILP_OD_H
#define HILP_OD_H

#include "plant.h"

/* CiA 301 data types (DataType of an EDS). */
enum {
    OD_BOOLEAN = 0x0001,
    OD_INTEGER8 = 0x0002,
    OD_INTEGER16 = 0x0003,
    OD_INTEGER32 = 0x0004,
    OD_UNSIGNED8 = 0x0005,
    OD_UNSIGNED16 = 0x0006,
    OD_UNSIGNED32 = 0x0007,
    OD_VISIBLE_STRING = 0x0009
};
enum { OD_RO, OD_RW, OD_CONST };
enum { OD_PDO = 1, OD_NODE = 2, OD_COMPUTED = 4 }; /* mappable; default + node id; value from the plant */

/* CiA 301 SDO abort codes used here. */
#define SDO_TOGGLE      0x05030000u
#define SDO_TIMEOUT     0x05040000u
#define SDO_BAD_COMMAND 0x05040001u
#define SDO_UNSUPPORTED 0x06010000u
#define SDO_READ_ONLY   0x06010002u
#define SDO_NO_OBJECT   0x06020000u
#define SDO_NO_MAP      0x06040041u
#define SDO_MAP_LEN     0x06040042u
#define SDO_TYPE_LEN    0x06070010u
#define SDO_TOO_LONG    0x06070012u
#define SDO_TOO_SHORT   0x06070013u
#define SDO_NO_SUB      0x06090011u
#define SDO_BAD_VALUE   0x06090030u
#define SDO_VALUE_HIGH  0x06090031u
#define SDO_VALUE_LOW   0x06090032u

typedef struct {
    uint16_t index;
    uint8_t sub;
    uint16_t type;
    uint8_t access;
    uint8_t flags;
    int64_t def;
    const char *text;        /* VISIBLE_STRING value */
    const char *object_name; /* the index's ParameterName */
    const char *name;        /* this entry's */
} od_desc;

/* Descriptor of slot k; 0 when k is past the last. */
int od_desc_of(int k, od_desc *out);
/* Size in bytes of an entry's value. */
int od_size(const od_desc *e);
/* The slot of the index's sub 0 exists, i.e. the object exists (for SDO_NO_OBJECT vs SDO_NO_SUB). */
int od_index_exists(uint16_t index);
/* Validates and stores v into slot k (as an SDO download or a mapped RPDO would); 0 or an abort code.
 * Pure data effects included (0x6060 -> 0x6061, 0x1003 sub 0 = 0 clears the history). */
uint32_t od_write(hilp_drive_emu *d, int k, int64_t v);
/* 0, or the abort code of the first PDO mapping that maps what cannot be mapped. */
uint32_t od_check_mappings(const hilp_drive_emu *d);
/* The value of slot k now, computed ones from the plant and the drive's state. */
int64_t od_read(const hilp_bus *b, const hilp_state *s, const hilp_config *c, int joint, int k);

/* Frames the drives send, in the context of one hilp_bus_rx call. */
/* SDO server of joint's drive for request f at time now: writes the response to *resp, returns 1 if
 * there is one. Downloads go through drive_write (drive.c), which also reacts to them. */
typedef struct {
    hilp_bus *b;
    hilp_state *s;
    const hilp_config *c;
    hilp_frame *out;
    int max_out;
    int n;
} drive_ctx;
static inline hilp_drive_emu *drive_of(drive_ctx *x, int joint)
{
    return &x->b->drive[joint];
}
int sdo_server(drive_ctx *x, int joint, const hilp_frame *f, double now, hilp_frame *resp);
/* Server-side timeout of a segmented transfer: 1 and the abort in *resp when it has expired. */
int sdo_expired(hilp_drive_emu *d, double now, hilp_frame *resp);
uint32_t drive_write(drive_ctx *x, int joint, int k, int64_t v, double now);
int64_t drive_read(drive_ctx *x, int joint, int k);

#endif /* HILP_OD_H */
