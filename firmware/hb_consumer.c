/* hb_consumer.c - CiA 301 heartbeat consumer: NMT state of each producer and heartbeat timeouts. */
#include "hb_consumer.h"

int co_hb_consumer_rx(struct co_hb_consumer *h, const struct fw_can_frame *f, uint64_t now)
{
    if (f->len < 1) return -1;
    h->seen = 1;
    h->state = f->data[0] & 0x7F; /* bit 7 is the toggle bit of node guarding, not part of the state */
    h->last_ns = now;
    return h->state;
}

int co_hb_consumer_operational(const struct co_hb_consumer *h)
{
    return h->seen && h->state == CO_HB_OPERATIONAL;
}

int co_hb_consumer_expired(const struct co_hb_consumer *h, uint64_t now, uint64_t timeout_ns)
{
    return !h->seen || now - h->last_ns > timeout_ns;
}
