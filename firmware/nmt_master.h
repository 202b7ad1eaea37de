/* nmt_master.h - CiA 301 NMT master duties: NMT Start remote node per drive, the master's own heartbeat producer. */
#ifndef FW_NMT_MASTER_H
#define FW_NMT_MASTER_H

#include <stdint.h>

/* The master's view of one NMT slave. */
struct co_nmt_slave {
    int start_due;          /* boot-up or a non-operational heartbeat seen: start now */
    uint64_t last_start_ns; /* when NMT Start was last sent (0: never) */
};

/* 1 when NMT Start remote node is to be sent to the slave now: a start is
 * due, or the slave is not operational and retry_ns passed since the last
 * one. Marks it sent at now. */
int co_nmt_start_due(struct co_nmt_slave *n, int operational, uint64_t now, uint64_t retry_ns);

/* The master's heartbeat producer (consumed by the drives' heartbeat consumers). */
struct co_hb_producer {
    int sent;
    uint64_t last_ns;
};

/* 1 when the heartbeat is to be sent now (first cycle, then every period_ns); marks it sent. */
int co_hb_producer_due(struct co_hb_producer *p, uint64_t now, uint64_t period_ns);

#endif /* FW_NMT_MASTER_H */
