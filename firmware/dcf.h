/* dcf.h - CiA 306 device configuration file (DCF / EDS INI) reader: the values the boot-up writes to a drive, in fixed-size tables. */
#ifndef FW_DCF_H
#define FW_DCF_H

#include <stddef.h>
#include <stdint.h>

/*
 * Of a DCF (or an EDS) only the objects the boot-up configures are kept (co_dcf_configured): the
 * heartbeat consumer 0x1016 and producer 0x1017, the PDO communication and mapping parameters
 * 0x1400-0x1BFF, the abort connection option 0x6007 and the quick stop option 0x605A (0x6060 is
 * not taken from the file: the boot-up always writes 10, cyclic synchronous torque). Writable entries only (AccessType rw, rww, rwr, wo); the value is the
 * ParameterValue, else the DefaultValue (CiA 306: decimal, 0x hex, 0 octal, $NODEID + ...). No heap:
 * parsed once at start-up into the table.
 */
enum { CO_DCF_MAX = 160 };

struct co_dcf_entry {
    uint16_t index;
    uint8_t sub;
    uint8_t size;   /* bytes of the data type: 1, 2 or 4 */
    uint32_t value; /* little-endian bytes of the value, two's complement for the INTEGERs */
};

struct co_dcf {
    uint32_t n;
    struct co_dcf_entry e[CO_DCF_MAX]; /* sorted by index, then sub */
};

/* 1 if the boot-up writes object index from a DCF. */
int co_dcf_configured(uint16_t index);
/* Parse text for node id node. 0, or -1 with "line N: ..." in err (a section without a data type,
 * a value that is not a CiA 306 integer, a data type other than BOOLEAN/INTEGER8..32/UNSIGNED8..32 in
 * a configured object, more than CO_DCF_MAX entries). */
int co_dcf_parse(struct co_dcf *d, const char *text, uint8_t node, char *err, size_t cap);
/* Read and parse the file at path (start-up only; lines of at most 255 characters). err names the file. */
int co_dcf_load(struct co_dcf *d, const char *path, uint8_t node, char *err, size_t cap);
/* The entry index:sub, or NULL. */
const struct co_dcf_entry *co_dcf_find(const struct co_dcf *d, uint16_t index, uint8_t sub);

#endif /* FW_DCF_H */
