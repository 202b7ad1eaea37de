/* cia402_master.h - CiA 402 drives seen from the master: TPDO1 process data, its freshness, the power state it reports. */
#ifndef FW_CIA402_MASTER_H
#define FW_CIA402_MASTER_H

#include <stdint.h>

#include "canopen.h"

struct cia402_drive {
    int tpdo_seen;
    int tpdo_fresh;       /* a TPDO arrived since the previous tick */
    uint32_t tpdo_missed; /* consecutive ticks without one */
    struct co_tpdo tpdo;
    enum cia402_state state; /* decoded from the last statusword */
};

void cia402_drive_init(struct cia402_drive *d);
/* TPDO1 of this drive: 0, or -1 (wrong length: ignored, the drive state is kept). */
int cia402_drive_rx_tpdo(struct cia402_drive *d, const struct fw_can_frame *f);
/* Close one tick's input: counts the ticks without a TPDO, clears the fresh flag for the next. */
void cia402_drive_end_tick(struct cia402_drive *d);

#endif /* FW_CIA402_MASTER_H */
