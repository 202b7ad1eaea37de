/* cia402_master.c - CiA 402 drives seen from the master: TPDO1 reception, its freshness, the decoded power state. */
#include "cia402_master.h"

#include <string.h>

void cia402_drive_init(struct cia402_drive *d)
{
    memset(d, 0, sizeof *d);
    d->state = CIA402_UNKNOWN;
}

int cia402_drive_rx_tpdo(struct cia402_drive *d, const struct fw_can_frame *f)
{
    struct co_tpdo t;
    if (co_unpack_tpdo(f, &t) != 0) return -1;
    d->tpdo = t;
    d->tpdo_seen = 1;
    d->tpdo_fresh = 1;
    d->state = cia402_decode(t.statusword);
    return 0;
}

void cia402_drive_end_tick(struct cia402_drive *d)
{
    d->tpdo_missed = d->tpdo_fresh ? 0 : d->tpdo_missed + 1;
    d->tpdo_fresh = 0;
}
