/* boot.c - CiA 302-style boot-up of one drive (boot.h): the plan of SDO steps and the state machine that runs it. */
#include "boot.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

static const uint64_t ms_ns = 1000000ull;

static void errf(char *err, size_t cap, const char *what, unsigned index, unsigned sub, const char *detail)
{
    if (cap) snprintf(err, cap, "0x%04X sub %u: %s%s", index, sub, what, detail ? detail : "");
}

/* ---- the DCF against the firmware ---- */

static int check_pdo(const struct co_dcf *dcf, const struct fw_joint_config *jc, int tx, int n, char *err, size_t cap)
{
    const uint32_t *map;
    uint32_t k = co_pdo_layout(tx, n, &map);
    uint16_t comm = (uint16_t)((tx ? 0x1800 : 0x1400) + n), mapping = (uint16_t)(comm + 0x200);
    char d[96];
    const struct co_dcf_entry *e = co_dcf_find(dcf, comm, 1);
    uint32_t cob = co_pdo_cob_id(jc, tx, n);
    if (!e) {
        snprintf(d, sizeof d, " (the firmware uses it with COB-ID 0x%03X)", (unsigned)cob);
        errf(err, cap, "missing", comm, 1, d);
        return -1;
    }
    if ((e->value & 0x800007FFu) != cob) {
        snprintf(d, sizeof d, "0x%08X, the firmware uses 0x%03X (valid)", (unsigned)e->value, (unsigned)cob);
        errf(err, cap, "COB-ID is ", comm, 1, d);
        return -1;
    }
    e = co_dcf_find(dcf, comm, 2);
    if (tx && (!e || e->value != 1)) {
        errf(err, cap, "the firmware needs transmission type 1 (every SYNC)", comm, 2, NULL);
        return -1;
    }
    if (!tx && e && e->value > 240) {
        errf(err, cap, "the firmware needs a synchronous RPDO (transmission type 0..240)", comm, 2, NULL);
        return -1;
    }
    e = co_dcf_find(dcf, mapping, 0);
    if (!e || e->value != k) {
        snprintf(d, sizeof d, "%u (docs/can.md sections 4-5)", (unsigned)k);
        errf(err, cap, "the firmware's mapping count is ", mapping, 0, d);
        return -1;
    }
    for (uint32_t i = 0; i < k; i++) {
        e = co_dcf_find(dcf, mapping, (uint8_t)(i + 1));
        if (!e || e->value != map[i]) {
            snprintf(d, sizeof d, "0x%08X (docs/can.md sections 4-5)", (unsigned)map[i]);
            errf(err, cap, "the firmware maps ", mapping, i + 1, d);
            return -1;
        }
    }
    return 0;
}

int co_boot_check_dcf(const struct co_dcf *dcf, const struct fw_config *cfg, int joint, char *err, size_t cap)
{
    const struct fw_joint_config *jc = &cfg->joint[joint];
    for (int n = 0; n < CO_N_RPDO; n++)
        if (check_pdo(dcf, jc, 0, n, err, cap) != 0) return -1;
    for (int n = 0; n < CO_N_TPDO; n++)
        if (check_pdo(dcf, jc, 1, n, err, cap) != 0) return -1;
    const struct co_dcf_entry *e = co_dcf_find(dcf, 0x1017, 0);
    if (e && (e->value == 0 || e->value >= cfg->heartbeat_timeout_ms)) {
        errf(err, cap, "producer heartbeat time must be 1 .. heartbeat_timeout_ms - 1", 0x1017, 0, NULL);
        return -1;
    }
    int consumers = 0, guards = 0;
    for (uint32_t i = 0; i < dcf->n; i++) {
        if (dcf->e[i].index != 0x1016 || dcf->e[i].sub == 0) continue;
        uint32_t v = dcf->e[i].value;
        consumers++;
        if (((v >> 16) & 0x7F) == cfg->master_node_id && (v & 0xFFFF) > cfg->master_heartbeat_ms) guards = 1;
    }
    if (consumers && !guards) {
        errf(err, cap, "no heartbeat consumer entry guards master_node_id longer than master_heartbeat_ms", 0x1016, 1,
             NULL);
        return -1;
    }
    return 0;
}

/* ---- the plan ---- */

static int add(struct co_boot_plan *p, struct co_boot_step s)
{
    if (p->n >= CO_BOOT_MAX_STEPS) return -1;
    p->s[p->n++] = s;
    return 0;
}

static int write_step(struct co_boot_plan *p, uint16_t index, uint8_t sub, uint8_t size, uint32_t value)
{
    return add(p, (struct co_boot_step){index, sub, CO_BOOT_WRITE, size, 0, 0, value, 0});
}

static int expect_step(struct co_boot_plan *p, uint16_t index, uint8_t sub, uint32_t value, uint32_t mask, int what)
{
    return add(p, (struct co_boot_step){index, sub, CO_BOOT_EXPECT, 0, (uint8_t)what, 0, value, mask});
}

static int read_step(struct co_boot_plan *p, uint16_t index, uint8_t sub, int slot, int optional)
{
    return add(p, (struct co_boot_step){index, sub, CO_BOOT_READ, 0, (uint8_t)slot, (uint8_t)optional, 0, 0});
}

/* One PDO of the DCF by the CiA 301 procedure. */
static int configure_pdo(struct co_boot_plan *p, const struct co_dcf *dcf, uint16_t comm, char *err, size_t cap)
{
    const struct co_dcf_entry *cob = co_dcf_find(dcf, comm, 1);
    uint16_t mapping = (uint16_t)(comm + 0x200);
    const struct co_dcf_entry *count = co_dcf_find(dcf, mapping, 0);
    if (!cob) {
        errf(err, cap, "a PDO without its COB-ID (sub 1) cannot be configured", comm, 1, NULL);
        return -1;
    }
    int bad = write_step(p, comm, 1, cob->size, cob->value | 0x80000000u);
    for (uint32_t i = 0; i < dcf->n; i++)
        if (dcf->e[i].index == comm && dcf->e[i].sub >= 2)
            bad |= write_step(p, comm, dcf->e[i].sub, dcf->e[i].size, dcf->e[i].value);
    if (count) {
        bad |= write_step(p, mapping, 0, count->size, 0);
        for (uint32_t s = 1; s <= count->value; s++) {
            const struct co_dcf_entry *m = co_dcf_find(dcf, mapping, (uint8_t)s);
            if (!m) {
                errf(err, cap, "mapping entry missing (sub 0 counts it)", mapping, s, NULL);
                return -1;
            }
            bad |= write_step(p, mapping, (uint8_t)s, m->size, m->value);
        }
        if (count->value) bad |= write_step(p, mapping, 0, count->size, count->value);
    }
    if (!(cob->value & 0x80000000u)) bad |= write_step(p, comm, 1, cob->size, cob->value);
    if (bad) {
        errf(err, cap, "more configuration steps than the boot-up holds", comm, 1, NULL);
        return -1;
    }
    return 0;
}

static int pdo_comm(uint16_t index)
{
    return (index >= 0x1400 && index <= 0x15FF) || (index >= 0x1800 && index <= 0x19FF);
}
static int pdo_mapping(uint16_t index)
{
    return (index >= 0x1600 && index <= 0x17FF) || (index >= 0x1A00 && index <= 0x1BFF);
}

int co_boot_plan_build(struct co_boot_plan *p, const struct fw_config *cfg, int joint, const struct co_dcf *dcf,
                       char *err, size_t cap)
{
    const struct fw_joint_config *jc = &cfg->joint[joint];
    memset(p, 0, sizeof *p);
    p->rated_torque_mNm = jc->rated_torque_mNm;
    p->gear_ratio = jc->gear_ratio;
    p->counts_per_rev = jc->encoder_counts_per_rev;
    int bad = 0;
    if (jc->device_type) bad |= expect_step(p, 0x1000, 0, jc->device_type, 0xFFFFFFFFu, CO_BOOT_F_IDENTITY);
    if (jc->vendor_id) bad |= expect_step(p, 0x1018, 1, jc->vendor_id, 0xFFFFFFFFu, CO_BOOT_F_IDENTITY);
    if (jc->product_code) bad |= expect_step(p, 0x1018, 2, jc->product_code, 0xFFFFFFFFu, CO_BOOT_F_IDENTITY);
    if (dcf) {
        for (uint32_t i = 0; i < dcf->n; i++) {
            const struct co_dcf_entry *e = &dcf->e[i];
            if (!pdo_comm(e->index) && !pdo_mapping(e->index))
                bad |= write_step(p, e->index, e->sub, e->size, e->value);
        }
        for (uint32_t i = 0; i < dcf->n; i++) {
            const struct co_dcf_entry *e = &dcf->e[i];
            if (pdo_comm(e->index) && e->sub == 1 && configure_pdo(p, dcf, e->index, err, cap) != 0) return -1;
            if (pdo_mapping(e->index) && e->sub == 0 && !co_dcf_find(dcf, (uint16_t)(e->index - 0x200), 1)) {
                errf(err, cap, "a PDO mapping without its COB-ID (sub 1) cannot be configured",
                     (unsigned)(e->index - 0x200), 1, NULL);
                return -1;
            }
        }
    } else {
        for (int tx = 0; tx < 2; tx++)
            for (int n = 0; n < (tx ? CO_N_TPDO : CO_N_RPDO); n++) {
                const uint32_t *map;
                uint32_t k = co_pdo_layout(tx, n, &map);
                uint16_t comm = (uint16_t)((tx ? 0x1800 : 0x1400) + n), mapping = (uint16_t)(comm + 0x200);
                bad |= expect_step(p, comm, 1, co_pdo_cob_id(jc, tx, n), 0x800007FFu, CO_BOOT_F_CONFIG);
                if (tx) bad |= expect_step(p, comm, 2, 1, 0xFFu, CO_BOOT_F_CONFIG);
                bad |= expect_step(p, mapping, 0, k, 0xFFu, CO_BOOT_F_CONFIG);
                for (uint32_t i = 0; i < k; i++)
                    bad |= expect_step(p, mapping, (uint8_t)(i + 1), map[i], 0xFFFFFFFFu, CO_BOOT_F_CONFIG);
            }
    }
    bad |= write_step(p, 0x6060, 0, 1, CIA402_MODE_CST);
    bad |= read_step(p, 0x6076, 0, CO_RB_RATED_TORQUE, 0);
    bad |= read_step(p, 0x6091, 1, CO_RB_GEAR_MOTOR, 1);
    bad |= read_step(p, 0x6091, 2, CO_RB_GEAR_SHAFT, 1);
    bad |= read_step(p, 0x608F, 1, CO_RB_ENC_INC, 1);
    bad |= read_step(p, 0x608F, 2, CO_RB_ENC_REV, 1);
    if (bad) {
        errf(err, cap, "more configuration steps than the boot-up holds", 0x1000, 0, NULL);
        return -1;
    }
    return 0;
}

/* ---- running it ---- */

void co_boot_restart(struct co_boot *b, uint8_t node, int reset, uint64_t now)
{
    memset(b, 0, sizeof *b);
    b->node = node;
    b->phase = reset ? CO_BOOT_RESET : CO_BOOT_SDO;
    b->since_ns = now;
}

void co_boot_heartbeat(struct co_boot *b, int state, uint64_t now)
{
    int bootup = state == CO_HB_BOOTUP;
    if ((b->phase == CO_BOOT_WAIT_BOOTUP && (bootup || state == CO_HB_PRE_OPERATIONAL)) ||
        (b->phase == CO_BOOT_DONE && bootup)) {
        uint8_t node = b->node;
        co_boot_restart(b, node, 0, now); /* its communication objects are the stored ones again */
    }
}

int co_boot_done(const struct co_boot *b)
{
    return b->phase == CO_BOOT_DONE;
}

static enum co_boot_event fail(struct co_boot *b, int failure, uint16_t index, uint8_t sub, uint32_t expected,
                               uint32_t actual, uint32_t abort)
{
    b->phase = CO_BOOT_FAILED;
    b->failure = failure;
    b->fail_index = index;
    b->fail_sub = sub;
    b->fail_expected = expected;
    b->fail_actual = actual;
    b->fail_abort = abort;
    return CO_BOOT_FAILED_NOW;
}

static uint32_t le32(const uint8_t *p, uint32_t n)
{
    uint32_t v = 0;
    for (uint32_t i = 0; i < n && i < 4; i++)
        v |= (uint32_t)p[i] << (8 * i);
    return v;
}

/* The read-back against the configuration (boot.h, step 5). */
static enum co_boot_event scaling(struct co_boot *b, const struct co_boot_plan *p)
{
    uint32_t rated = (uint32_t)lround(p->rated_torque_mNm);
    if (b->rb[CO_RB_RATED_TORQUE] != rated)
        return fail(b, CO_BOOT_F_CONFIG, 0x6076, 0, rated, b->rb[CO_RB_RATED_TORQUE], 0);
    double gear = p->gear_ratio;
    if (b->rb_have[CO_RB_GEAR_MOTOR] && b->rb_have[CO_RB_GEAR_SHAFT]) {
        uint32_t motor = b->rb[CO_RB_GEAR_MOTOR], shaft = b->rb[CO_RB_GEAR_SHAFT];
        if (shaft == 0 || fabs((double)motor / shaft - p->gear_ratio) > 1e-9 * p->gear_ratio)
            return fail(b, CO_BOOT_F_CONFIG, 0x6091, 1, (uint32_t)lround(p->gear_ratio * shaft), motor, 0);
        gear = (double)motor / shaft;
    }
    if (b->rb_have[CO_RB_ENC_INC] && b->rb_have[CO_RB_ENC_REV]) {
        uint32_t inc = b->rb[CO_RB_ENC_INC], rev = b->rb[CO_RB_ENC_REV];
        /* increments per motor revolutions; the joint turns once per gear motor revolutions */
        double per_joint = rev ? (double)inc / rev * gear : 0.0;
        if (fabs(per_joint - p->counts_per_rev) > 1e-9 * p->counts_per_rev)
            return fail(b, CO_BOOT_F_CONFIG, 0x608F, 1, (uint32_t)lround(p->counts_per_rev * rev / gear), inc, 0);
    }
    b->phase = CO_BOOT_DONE;
    return CO_BOOT_FINISHED;
}

/* Start step b->step (or finish). */
static enum co_boot_event next(struct co_boot *b, const struct co_boot_plan *p, uint64_t now, struct fw_can_frame *tx,
                               int *have_tx)
{
    if (b->step >= p->n) return scaling(b, p);
    const struct co_boot_step *s = &p->s[b->step];
    uint64_t timeout = CO_BOOT_SDO_TIMEOUT_MS * ms_ns;
    int rc;
    if (s->op == CO_BOOT_WRITE) {
        uint8_t v[4];
        for (int i = 0; i < 4; i++)
            v[i] = (uint8_t)(s->value >> (8 * i));
        memcpy(b->buf, v, sizeof v);
        rc = co_sdo_download(&b->sdo, b->node, s->index, s->sub, b->buf, s->size, timeout, now, tx);
    } else {
        memset(b->buf, 0, sizeof b->buf);
        rc = co_sdo_upload(&b->sdo, b->node, s->index, s->sub, b->buf, sizeof b->buf, timeout, now, tx);
    }
    if (rc != 0) return fail(b, CO_BOOT_F_CONFIG, s->index, s->sub, s->value, 0, CO_SDO_ABORT_COMMAND);
    b->started = 1;
    *have_tx = 1;
    return CO_BOOT_BUSY;
}

/* The current step's transfer ended with r. */
static enum co_boot_event step_done(struct co_boot *b, const struct co_boot_plan *p, enum co_sdo_result r, uint64_t now,
                                    struct fw_can_frame *tx, int *have_tx)
{
    const struct co_boot_step *s = &p->s[b->step];
    b->started = 0;
    if (r == CO_SDO_ABORTED) {
        uint32_t code = b->sdo.abort_code;
        int missing = code == 0x06020000u || code == 0x06090011u; /* no such object / sub-index */
        if (s->op == CO_BOOT_READ && s->optional && missing && b->sdo.abort_by_server) {
            b->step++;
            b->tries = 0;
            return next(b, p, now, tx, have_tx);
        }
        int failure = s->op == CO_BOOT_EXPECT ? s->what : CO_BOOT_F_CONFIG;
        return fail(b, failure, s->index, s->sub, s->value, 0, code);
    }
    uint32_t v = le32(b->buf, co_sdo_uploaded(&b->sdo));
    if (s->op == CO_BOOT_EXPECT && (v & s->mask) != (s->value & s->mask))
        return fail(b, s->what, s->index, s->sub, s->value, v, 0);
    if (s->op == CO_BOOT_READ) {
        b->rb[s->what] = v;
        b->rb_have[s->what] = 1;
    }
    b->step++;
    b->tries = 0;
    return next(b, p, now, tx, have_tx);
}

enum co_boot_event co_boot_rx(struct co_boot *b, const struct co_boot_plan *p, const struct fw_can_frame *f,
                              uint64_t now, struct fw_can_frame *tx, int *have_tx)
{
    *have_tx = 0;
    if (b->phase != CO_BOOT_SDO || !b->started) return CO_BOOT_BUSY;
    enum co_sdo_result r = co_sdo_rx(&b->sdo, f, now, tx, have_tx);
    if (r == CO_SDO_BUSY) return CO_BOOT_BUSY;
    if (r == CO_SDO_ABORTED && *have_tx) { /* this client aborted: the abort frame goes out, then the failure */
        const struct co_boot_step *s = &p->s[b->step];
        b->started = 0;
        return fail(b, s->op == CO_BOOT_EXPECT ? s->what : CO_BOOT_F_CONFIG, s->index, s->sub, s->value, 0,
                    b->sdo.abort_code);
    }
    return step_done(b, p, r, now, tx, have_tx);
}

enum co_boot_event co_boot_poll(struct co_boot *b, const struct co_boot_plan *p, uint64_t now,
                                uint64_t bootup_timeout_ns, struct fw_can_frame *tx, int *have_tx)
{
    *have_tx = 0;
    switch (b->phase) {
    case CO_BOOT_RESET:
        co_nmt(CO_NMT_RESET_COMMUNICATION, b->node, tx);
        *have_tx = 1;
        b->phase = CO_BOOT_WAIT_BOOTUP;
        b->since_ns = now;
        return CO_BOOT_BUSY;
    case CO_BOOT_WAIT_BOOTUP:
        if (now - b->since_ns > bootup_timeout_ns) return fail(b, CO_BOOT_F_NO_BOOTUP, 0, 0, 0, 0, 0);
        return CO_BOOT_BUSY;
    case CO_BOOT_SDO:
        if (!b->started) return next(b, p, now, tx, have_tx);
        {
            enum co_sdo_result r = co_sdo_tick(&b->sdo, now, tx, have_tx);
            if (r != CO_SDO_ABORTED) return CO_BOOT_BUSY;
            const struct co_boot_step *s = &p->s[b->step];
            b->started = 0;
            if (++b->tries < CO_BOOT_SDO_TRIES)
                return CO_BOOT_BUSY; /* the abort goes out now, the request again next */
            return fail(b, s->op == CO_BOOT_EXPECT ? s->what : CO_BOOT_F_CONFIG, s->index, s->sub, s->value, 0,
                        b->sdo.abort_code);
        }
    default:
        return CO_BOOT_BUSY;
    }
}
