/* cia402_master.c - CiA 402 drives seen from the master: TPDO reception, the freshness of each TPDO, the decoded power state. */
#include "cia402_master.h"

#include <string.h>

void cia402_drive_init(struct cia402_drive *d)
{
    memset(d, 0, sizeof *d);
    d->state = CIA402_UNKNOWN;
}

int cia402_drive_rx_tpdo(struct cia402_drive *d, int n, const struct fw_can_frame *f)
{
    if (n < 0 || n >= CO_N_TPDO || co_unpack_tpdo(n, f, &d->tpdo) != 0) return -1;
    d->seen_mask |= 1u << n;
    d->fresh_mask |= 1u << n;
    d->tpdo_seen = d->seen_mask == (1u << CO_N_TPDO) - 1u;
    d->state = cia402_decode(d->tpdo.statusword);
    return 0;
}

void cia402_drive_end_tick(struct cia402_drive *d)
{
    d->tpdo_missed = 0;
    for (int n = 0; n < CO_N_TPDO; n++) {
        d->missed[n] = (d->fresh_mask & (1u << n)) ? 0 : d->missed[n] + 1;
        if (d->missed[n] > d->tpdo_missed) d->tpdo_missed = d->missed[n];
    }
    d->fresh_mask = 0;
}
