/* hb_consumer.h - CiA 301 heartbeat consumer: one per drive, the last NMT state received and its age. */
#ifndef FW_HB_CONSUMER_H
#define FW_HB_CONSUMER_H

#include <stdint.h>

#include "canopen.h"

struct co_hb_consumer {
    int seen;
    uint8_t state; /* NMT state of the last heartbeat (CO_HB_*; CO_HB_BOOTUP for a boot-up message) */
    uint64_t last_ns;
};

/* A heartbeat or boot-up frame (COB-ID 0x700 + node) of this consumer's node.
 * Returns the NMT state it carries, or -1 for a frame without data. */
int co_hb_consumer_rx(struct co_hb_consumer *h, const struct fw_can_frame *f, uint64_t now);
/* The producer's last heartbeat said Operational. */
int co_hb_consumer_operational(const struct co_hb_consumer *h);
/* No heartbeat yet, or the last one is older than timeout_ns (heartbeat consumer time). */
int co_hb_consumer_expired(const struct co_hb_consumer *h, uint64_t now, uint64_t timeout_ns);

#endif /* FW_HB_CONSUMER_H */
