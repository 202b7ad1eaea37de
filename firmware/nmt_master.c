/* nmt_master.c - CiA 301 NMT master duties: when to send NMT Start to a slave, when to send the master heartbeat. */
#include "nmt_master.h"

int co_nmt_start_due(struct co_nmt_slave *n, int operational, uint64_t now, uint64_t retry_ns)
{
    int want = n->start_due || !operational;
    if (!want || !(n->last_start_ns == 0 || n->start_due || now - n->last_start_ns >= retry_ns)) return 0;
    n->last_start_ns = now ? now : 1;
    n->start_due = 0;
    return 1;
}

int co_hb_producer_due(struct co_hb_producer *p, uint64_t now, uint64_t period_ns)
{
    if (p->sent && now - p->last_ns < period_ns) return 0;
    p->last_ns = now;
    p->sent = 1;
    return 1;
}
