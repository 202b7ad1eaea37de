/* cia402_master.h - CiA 402 drives seen from the master: the TPDOs' process data, their freshness, the power state it reports. */
#ifndef FW_CIA402_MASTER_H
#define FW_CIA402_MASTER_H

#include <stdint.h>

#include "canopen.h"

struct cia402_drive {
    int tpdo_seen;                  /* every TPDO of the layout has arrived at least once */
    unsigned seen_mask, fresh_mask; /* bit n: TPDO n+1 arrived ever / since the previous tick */
    uint32_t missed[CO_N_TPDO];     /* consecutive ticks without TPDO n+1 */
    uint32_t tpdo_missed;           /* the largest of them */
    struct co_tpdo tpdo;
    enum cia402_state state; /* decoded from the last statusword */
};

void cia402_drive_init(struct cia402_drive *d);
/* TPDO n (0 = TPDO1) of this drive: 0, or -1 (wrong length: ignored, the drive state is kept). */
int cia402_drive_rx_tpdo(struct cia402_drive *d, int n, const struct fw_can_frame *f);
/* Close one tick's input: counts the ticks without each TPDO, clears the fresh flags for the next. */
void cia402_drive_end_tick(struct cia402_drive *d);

#endif /* FW_CIA402_MASTER_H */
