/* drive.c - the HIL rig's three simulated CiA 301/402 joint drives (drives/README.md): NMT, power state machine, PDOs, heartbeat, EMCY, SYNC. */
#include <linux/can.h>
#include <math.h>
#include <stddef.h>
#include <string.h>

#include "od.h"

_Static_assert(sizeof(hilp_frame) == sizeof(struct can_frame), "hilp_frame must be a struct can_frame");
_Static_assert(offsetof(hilp_frame, data) == offsetof(struct can_frame, data), "hilp_frame data offset");
_Static_assert(offsetof(hilp_frame, dlc) == offsetof(struct can_frame, len), "hilp_frame dlc offset");

#define COB_NMT                  0x000u
#define COB_HEARTBEAT            0x700u
#define MODE_CST                 10
#define EMCY_HEARTBEAT           0x8130u /* life guard error or heartbeat error */
#define EMCY_PDO_LENGTH          0x8210u /* PDO not processed due to length error */
#define EMCY_PDO_LENGTH_EXCEEDED 0x8220u
#define ERR_REG_GENERIC          0x01u
#define ERR_REG_CURRENT          0x02u
#define ERR_REG_COMMUNICATION    0x10u
#define SW_VOLTAGE_ENABLED       0x0010u
#define SW_REMOTE                0x0200u
#define SW_INTERNAL_LIMIT        0x0800u
#define SW_FOLLOWS_TARGET        0x1000u /* cyclic synchronous modes: the drive follows the target */
#define FAULT_REACTION_S         0.001   /* torque off, brake applied: one cycle of the drive's 1 kHz loop */

/* Bits 0-3, 5, 6 of the statusword per state (CiA 402 table 30). */
static const uint16_t STATUSWORD[8] = {0x0000, 0x0040, 0x0021, 0x0023, 0x0027, 0x0007, 0x000F, 0x0008};

static int slot(uint16_t index, uint8_t sub)
{
    return hilp_od_slot(index, sub);
}
static int64_t od(const hilp_drive_emu *d, uint16_t index, uint8_t sub)
{
    return d->od[slot(index, sub)];
}
static double ms(const hilp_drive_emu *d, uint16_t index)
{
    return (double)od(d, index, 0) / 1000.0;
}

void hilp_bus_default(hilp_bus *b)
{
    memset(b, 0, sizeof *b);
    for (int j = 0; j < 3; j++)
        hilp_drive_init(&b->drive[j], j + 1);
}

static void emit(drive_ctx *x, uint32_t id, uint8_t dlc, const uint8_t *data)
{
    if (x->n >= x->max_out) {
        x->b->out_overflow++;
        return;
    }
    hilp_frame *f = &x->out[x->n++];
    memset(f, 0, sizeof *f);
    f->id = id;
    f->dlc = dlc;
    if (dlc) memcpy(f->data, data, dlc);
}

/* EMCY (CiA 301 7.2.7): error code, error register 0x1001, 5 manufacturer bytes; recorded in 0x1003. */
static void emcy(drive_ctx *x, hilp_drive_emu *d, uint16_t code)
{
    if (code) {
        int k = slot(0x1003, 0);
        for (int i = 4; i > 1; i--)
            d->od[k + i] = d->od[k + i - 1];
        d->od[k + 1] = code;
        if (d->od[k] < 4) d->od[k]++;
    }
    uint32_t cob = (uint32_t)od(d, 0x1014, 0);
    if (d->nmt == HILP_NMT_STOPPED || (cob & 0x80000000u)) return;
    uint8_t data[8] = {(uint8_t)code, (uint8_t)(code >> 8), (uint8_t)od(d, 0x1001, 0), 0, 0, 0, 0, 0};
    emit(x, cob & 0x7FF, 8, data);
    d->emcy_sent++;
}

static void raise_fault(drive_ctx *x, hilp_drive_emu *d, double t, uint16_t code, unsigned reg)
{
    d->od[slot(0x1001, 0)] |= (int64_t)(reg | ERR_REG_GENERIC);
    if (d->state == HILP_FAULT || d->state == HILP_FAULT_REACTION) return;
    d->state = d->pending = HILP_FAULT_REACTION;
    d->pending_at = t + FAULT_REACTION_S;
    d->torque_Nm = 0.0;
    d->od[slot(0x603F, 0)] = code;
    emcy(x, d, code);
}

uint16_t hilp_statusword(const hilp_bus *b, const hilp_config *c, int joint)
{
    if (joint < 0 || joint > 2) return 0;
    const hilp_drive_emu *d = &b->drive[joint];
    unsigned st = (unsigned)d->state;
    uint16_t sw = (uint16_t)((st < 8 ? STATUSWORD[st] : 0) | SW_REMOTE);
    if (d->state != HILP_NOT_READY)
        sw |= SW_VOLTAGE_ENABLED; /* the power stage's supply is on once the drive is initialised */
    if (d->state == HILP_OPERATION_ENABLED && od(d, 0x6061, 0) == MODE_CST) sw |= SW_FOLLOWS_TARGET;
    if (c && d->state == HILP_OPERATION_ENABLED && (c->effects & HILP_TORQUE_LIMIT) &&
        fabs(d->torque_Nm) > c->torque_limit_Nm)
        sw |= SW_INTERNAL_LIMIT;
    return sw;
}

const char *hilp_state_name(hilp_cia402 st)
{
    static const char *const NAMES[8] = {
        "not ready to switch on", "switch on disabled", "ready to switch on",    "switched on",
        "operation enabled",      "quick stop active",  "fault reaction active", "fault"};
    unsigned i = (unsigned)st;
    return i < 8 ? NAMES[i] : "?";
}

/* The transition the controlword cw asks for in state st (CiA 402 figure 7 and table 29), with its
 * delay; returns st if none. Fault reset is the rising edge of bit 7 and needs the cause gone. */
static hilp_cia402 transition(const hilp_drive_emu *d, uint16_t cw, double *delay)
{
    hilp_cia402 st = d->state;
    *delay = 0.0;
    if (st == HILP_FAULT)
        return ((cw & 0x80) && !(d->cw_prev & 0x80) && d->fault_cause == 0) ? HILP_SWITCH_ON_DISABLED : st; /* 15 */
    if (st == HILP_NOT_READY || st == HILP_FAULT_REACTION || (cw & 0x80))
        return st; /* left by the drive itself; bit 7 outside Fault: nothing else evaluated */
    int disable_voltage = (cw & 0x0002) == 0;
    int quick_stop = (cw & 0x0006) == 0x0002;
    int shutdown = (cw & 0x0007) == 0x0006;
    int switch_on = (cw & 0x0007) == 0x0007; /* "switch on" and "switch on + enable operation" */
    int enable = (cw & 0x000F) == 0x000F;
    int refuse = (d->inject & HILP_INJ_REFUSE_ENABLE) != 0; /* transitions 2, 3, 4 only */
    int64_t qs_option = od(d, 0x605A, 0);
    switch (st) {
    case HILP_SWITCH_ON_DISABLED:
        return shutdown && !refuse ? HILP_READY_TO_SWITCH_ON : st; /* 2 */
    case HILP_READY_TO_SWITCH_ON:
        if (disable_voltage || quick_stop) return HILP_SWITCH_ON_DISABLED; /* 7 */
        if (switch_on && !refuse) {
            *delay = ms(d, 0x2100);
            return HILP_SWITCHED_ON; /* 3; with bit 3 set, 4 follows by itself */
        }
        return st;
    case HILP_SWITCHED_ON:
        if (disable_voltage || quick_stop) return HILP_SWITCH_ON_DISABLED; /* 10 */
        if (shutdown) return HILP_READY_TO_SWITCH_ON;                      /* 6 */
        if (enable && !refuse) {
            *delay = ms(d, 0x2101) + ms(d, 0x2102); /* the holding brake opens before torque is on */
            return HILP_OPERATION_ENABLED;          /* 4 */
        }
        return st;
    case HILP_OPERATION_ENABLED:
        if (disable_voltage) return HILP_SWITCH_ON_DISABLED; /* 9 */
        if (quick_stop) return HILP_QUICK_STOP_ACTIVE;       /* 11 */
        if (shutdown) return HILP_READY_TO_SWITCH_ON;        /* 8 */
        if (!enable) return HILP_SWITCHED_ON;                /* 5: disable operation */
        return st;
    case HILP_QUICK_STOP_ACTIVE:
        if (qs_option < 5) return st; /* 0-4: the drive leaves by itself when the quick stop is done (12) */
        if (disable_voltage) return HILP_SWITCH_ON_DISABLED;      /* 12 */
        if (enable && !quick_stop) return HILP_OPERATION_ENABLED; /* 16 */
        return st;
    default:
        return st;
    }
}

/* The state machine enters st at time t. */
static void enter(drive_ctx *x, hilp_drive_emu *d, hilp_cia402 st, double t)
{
    hilp_cia402 prev = d->state;
    d->state = d->pending = st;
    if (st == HILP_QUICK_STOP_ACTIVE && prev != st) {
        d->qs_started = t;
        d->qs_torque_Nm = d->torque_Nm;
        if (od(d, 0x605A, 0) == 0) { /* disable drive function: no ramp */
            d->state = d->pending = HILP_SWITCH_ON_DISABLED;
            d->torque_Nm = 0.0;
        }
    }
    if (prev == HILP_FAULT && st == HILP_SWITCH_ON_DISABLED) {
        d->od[slot(0x1001, 0)] = 0;
        d->od[slot(0x603F, 0)] = 0;
        emcy(x, d, 0x0000); /* error reset */
    }
    if (st != HILP_OPERATION_ENABLED && st != HILP_QUICK_STOP_ACTIVE) d->torque_Nm = 0.0;
}

/* The state machine at time t with the current controlword: the drive's own transitions (1, 14),
 * a transition whose delay has run out, or the next one (at once if it has no delay); a changed
 * command cancels a transition under way. */
static void evaluate(drive_ctx *x, hilp_drive_emu *d, double t)
{
    uint16_t cw = (uint16_t)od(d, 0x6040, 0);
    for (int guard = 0; guard < 8; guard++) {
        if (d->state == HILP_NOT_READY || d->state == HILP_FAULT_REACTION) {
            double at = d->state == HILP_NOT_READY ? d->ready_at : d->pending_at;
            if (!d->booted || t < at - 1e-12) break;
            enter(x, d, d->state == HILP_NOT_READY ? HILP_SWITCH_ON_DISABLED : HILP_FAULT, t); /* 1, 14 */
            continue;
        }
        double delay;
        hilp_cia402 next = transition(d, cw, &delay);
        d->cw_prev = cw;
        if (d->pending != d->state) {
            if (next == d->pending) {
                if (t < d->pending_at - 1e-12) break;
                enter(x, d, next, t);
                continue;
            }
            d->pending = d->state; /* the command changed: cancelled */
        }
        if (next == d->state) break;
        if (delay > 0.0) {
            d->pending = next;
            d->pending_at = t + delay;
            break;
        }
        enter(x, d, next, t);
    }
}

/* The quick stop ramp (option codes 1-8) at time t for the period ahead; done: 12 for 1-4. */
static void quick_stop_ramp(drive_ctx *x, hilp_drive_emu *d, double t, double ahead)
{
    if (d->state != HILP_QUICK_STOP_ACTIVE) return;
    double ramp = ms(d, 0x2103);
    double frac = ramp <= 0.0 ? 0.0 : 1.0 - (t - d->qs_started + ahead) / ramp;
    if (frac <= 0.0) {
        frac = 0.0;
        if (od(d, 0x605A, 0) < 5) enter(x, d, HILP_SWITCH_ON_DISABLED, t); /* 12 */
    }
    d->torque_Nm = d->qs_torque_Nm * frac;
}

/* The loss of the firmware's heartbeat: EMCY 0x8130 and the CiA 402 reaction of 0x6007. */
static void connection_lost(drive_ctx *x, hilp_drive_emu *d, double t)
{
    d->fault_cause |= HILP_CAUSE_HEARTBEAT;
    int64_t option = od(d, 0x6007, 0);
    if (option == 1) {
        raise_fault(x, d, t, EMCY_HEARTBEAT, ERR_REG_COMMUNICATION);
        return;
    }
    d->od[slot(0x1001, 0)] |= ERR_REG_COMMUNICATION | ERR_REG_GENERIC;
    emcy(x, d, EMCY_HEARTBEAT);
    int on = d->state == HILP_READY_TO_SWITCH_ON || d->state == HILP_SWITCHED_ON ||
             d->state == HILP_OPERATION_ENABLED || d->state == HILP_QUICK_STOP_ACTIVE;
    if (option == 2 && on)
        enter(x, d, HILP_SWITCH_ON_DISABLED, t); /* disable voltage */
    else if (option == 3 && d->state == HILP_OPERATION_ENABLED)
        enter(x, d, HILP_QUICK_STOP_ACTIVE, t);
    else if (option == 3 && on)
        enter(x, d, HILP_SWITCH_ON_DISABLED, t);
}

/* The drive's own clock runs up to t: initialisation, delays, fault reaction, quick stop ramp,
 * injected fault, heartbeat consumer and producer, SDO server timeout. */
static void run_clock(drive_ctx *x, int joint, double t)
{
    hilp_drive_emu *d = drive_of(x, joint);
    if (!d->booted) return;
    if ((d->inject & HILP_INJ_FAULT) && d->state != HILP_NOT_READY) {
        d->fault_cause |= HILP_CAUSE_INJECTED;
        raise_fault(x, d, t, d->emcy_inject_code, ERR_REG_CURRENT);
    } else if (!(d->inject & HILP_INJ_FAULT)) {
        d->fault_cause &= ~(unsigned)HILP_CAUSE_INJECTED;
    }
    uint32_t consumer = (uint32_t)od(d, 0x1016, 1);
    double timeout = (double)(consumer & 0xFFFF) / 1000.0;
    if (d->master_hb_seen && timeout > 0.0 && t - d->last_master_hb > timeout) {
        d->master_hb_seen = 0; /* one event per loss */
        connection_lost(x, d, t);
    }
    evaluate(x, d, t);
    quick_stop_ramp(x, d, t, 0.0);
    double hb = ms(d, 0x1017);
    if (!(d->inject & HILP_INJ_NO_HEARTBEAT) && hb > 0.0 && t - d->last_hb_sent >= hb - 1e-9) {
        d->last_hb_sent = t;
        uint8_t st = (uint8_t)d->nmt;
        emit(x, COB_HEARTBEAT + (uint32_t)d->node_id, 1, &st);
    }
    hilp_frame r;
    if (sdo_expired(d, t, &r)) emit(x, r.id, r.dlc, r.data);
    d->clock = t;
}

uint32_t drive_write(drive_ctx *x, int joint, int k, int64_t v, double now)
{
    hilp_drive_emu *d = drive_of(x, joint);
    uint32_t abort = od_write(d, k, v);
    if (!abort && k == slot(0x6040, 0)) evaluate(x, d, now);
    return abort;
}

int64_t drive_read(drive_ctx *x, int joint, int k)
{
    return od_read(x->b, x->s, x->c, joint, k);
}

int64_t hilp_od_get(const hilp_bus *b, const hilp_state *s, const hilp_config *c, int joint, uint16_t index,
                    uint8_t sub)
{
    int k = slot(index, sub);
    return k < 0 ? 0 : od_read(b, s, c, joint, k);
}

/* Bytes of PDO n (0-3, tx or rx) mapped, or -1 if the PDO is invalid. */
static int pdo_length(const hilp_drive_emu *d, int tx, int n)
{
    uint16_t comm = (uint16_t)((tx ? 0x1800 : 0x1400) + n);
    if ((uint32_t)od(d, comm, 1) & 0x80000000u) return -1;
    int first = slot((uint16_t)(comm + 0x200), 0), bytes = 0;
    for (int i = 1; i <= d->od[first]; i++)
        bytes += (int)(d->od[first + i] & 0xFF) / 8;
    return bytes;
}

/* Writes the objects RPDO n maps from data (mapping checked when it was written). */
static void rpdo_apply(drive_ctx *x, int joint, int n, const uint8_t *data, double now)
{
    hilp_drive_emu *d = drive_of(x, joint);
    int first = slot((uint16_t)(0x1600 + n), 0), at = 0;
    for (int i = 1; i <= d->od[first]; i++) {
        uint32_t m = (uint32_t)d->od[first + i];
        int k = slot((uint16_t)(m >> 16), (uint8_t)(m >> 8)), bytes = (int)(m & 0xFF) / 8;
        od_desc e;
        od_desc_of(k, &e);
        uint32_t u = 0;
        for (int b = 0; b < bytes; b++)
            u |= (uint32_t)data[at + b] << (8 * b);
        at += bytes;
        int64_t v = e.type == OD_INTEGER8    ? (int8_t)u
                    : e.type == OD_INTEGER16 ? (int16_t)u
                    : e.type == OD_INTEGER32 ? (int32_t)u
                                             : (int64_t)u;
        (void)drive_write(x, joint, k, v, now); /* a refused value (unsupported mode) is ignored */
    }
}

static void on_rpdo(drive_ctx *x, int joint, int n, const hilp_frame *f, double now)
{
    hilp_drive_emu *d = drive_of(x, joint);
    int len = pdo_length(d, 0, n);
    if (len <= 0) return;
    if (f->dlc < len) {
        d->od[slot(0x1001, 0)] |= ERR_REG_COMMUNICATION | ERR_REG_GENERIC;
        emcy(x, d, EMCY_PDO_LENGTH); /* not processed */
        return;
    }
    if (f->dlc > len) {
        d->od[slot(0x1001, 0)] |= ERR_REG_COMMUNICATION | ERR_REG_GENERIC;
        emcy(x, d, EMCY_PDO_LENGTH_EXCEEDED); /* processed: the mapped bytes are there */
    }
    int64_t type = od(d, (uint16_t)(0x1400 + n), 2);
    if (type <= 240) {
        memcpy(d->rpdo_latched[n], f->data, 8);
        d->rpdo_latched_len[n] = len; /* synchronous: takes effect at the next SYNC */
    } else {
        rpdo_apply(x, joint, n, f->data, now);
    }
}

/* Packs TPDO n; its length, or -1 if invalid. */
static int tpdo_pack(drive_ctx *x, int joint, int n, uint8_t data[8])
{
    hilp_drive_emu *d = drive_of(x, joint);
    int len = pdo_length(d, 1, n);
    if (len < 0) return -1;
    int first = slot((uint16_t)(0x1A00 + n), 0), at = 0;
    memset(data, 0, 8);
    for (int i = 1; i <= d->od[first]; i++) {
        uint32_t m = (uint32_t)d->od[first + i];
        int k = slot((uint16_t)(m >> 16), (uint8_t)(m >> 8)), bytes = (int)(m & 0xFF) / 8;
        uint32_t u = (uint32_t)drive_read(x, joint, k);
        for (int b = 0; b < bytes; b++)
            data[at + b] = (uint8_t)(u >> (8 * b));
        at += bytes;
    }
    return len;
}

static void tpdo_send(drive_ctx *x, int joint, int n, const uint8_t *data, int len)
{
    hilp_drive_emu *d = drive_of(x, joint);
    emit(x, (uint32_t)od(d, (uint16_t)(0x1800 + n), 1) & 0x7FF, (uint8_t)len, data);
    memcpy(d->tpdo_last[n], data, 8);
    d->tpdo_last_len[n] = len;
    d->tpdo_sent++;
}

/* TPDOs due: at a SYNC (sync != 0) the synchronous ones, else the event-driven ones that changed. */
static void tpdos(drive_ctx *x, int joint, int sync)
{
    hilp_drive_emu *d = drive_of(x, joint);
    if (d->nmt != HILP_NMT_OPERATIONAL || (d->inject & HILP_INJ_NO_TPDO)) return;
    for (int n = 0; n < 4; n++) {
        uint8_t data[8];
        int len = tpdo_pack(x, joint, n, data);
        if (len < 0) continue;
        int64_t type = od(d, (uint16_t)(0x1800 + n), 2);
        int changed = d->tpdo_last_len[n] != len || memcmp(d->tpdo_last[n], data, 8) != 0;
        if (sync && type >= 1 && type <= 240) {
            if (++d->tpdo_syncs[n] >= type) {
                d->tpdo_syncs[n] = 0;
                tpdo_send(x, joint, n, data, len);
            }
        } else if ((sync && type == 0 && changed) || (!sync && type >= 254 && changed)) {
            tpdo_send(x, joint, n, data, len);
        }
    }
}

/* A SYNC at t for the period ahead: synchronous RPDOs take effect, the state machine runs, the
 * torque for the period is set, the encoder is sampled, the synchronous TPDOs go out. */
static void on_sync(drive_ctx *x, int joint, double t, double ahead)
{
    hilp_drive_emu *d = drive_of(x, joint);
    if (!d->booted) return;
    for (int n = 0; n < 4 && d->nmt == HILP_NMT_OPERATIONAL; n++)
        if (d->rpdo_latched_len[n] >= 0) {
            rpdo_apply(x, joint, n, d->rpdo_latched[n], t);
            d->rpdo_latched_len[n] = -1;
        }
    evaluate(x, d, t);
    if (d->state == HILP_OPERATION_ENABLED && od(d, 0x6061, 0) == MODE_CST)
        d->torque_Nm = hilp_torque_of_target(x->c, joint, (int)od(d, 0x6071, 0));
    else if (d->state == HILP_OPERATION_ENABLED)
        d->torque_Nm = 0.0; /* another mode (CSP): this model does not follow its target */
    quick_stop_ramp(x, d, t, ahead);
    if (!(d->inject & HILP_INJ_ENCODER_STUCK)) {
        int16_t v16;
        hilp_measure(x->s, x->c, joint, &d->last_position, &v16);
        d->last_velocity = hilp_velocity32(x->s, x->c, joint);
    }
    tpdos(x, joint, 1);
}

static void boot(drive_ctx *x, hilp_drive_emu *d, double now, int reset_application)
{
    if (reset_application) {
        memcpy(d->od, d->od_init, sizeof d->od);
        d->state = d->pending = HILP_NOT_READY;
        d->ready_at = now + ms(d, 0x2104);
        d->torque_Nm = 0.0;
        d->fault_cause &= ~(unsigned)HILP_CAUSE_HEARTBEAT;
    } else {
        for (int k = slot(0x1005, 0); k < slot(0x2100, 0); k++)
            d->od[k] = d->od_init[k]; /* communication parameters; the CiA 402 state stays */
    }
    d->booted = 1;
    d->nmt = HILP_NMT_PRE_OPERATIONAL;
    d->master_hb_seen = 0;
    d->last_hb_sent = now;
    d->sdo_mode = 0;
    d->sync_counter = -1;
    for (int n = 0; n < 4; n++) {
        d->rpdo_latched_len[n] = d->tpdo_last_len[n] = -1;
        d->tpdo_syncs[n] = 0;
    }
    uint8_t zero = HILP_NMT_BOOTUP;
    if (!(d->inject & HILP_INJ_NO_HEARTBEAT)) emit(x, COB_HEARTBEAT + (uint32_t)d->node_id, 1, &zero);
}

int hilp_bus_power_on(hilp_bus *b, double now, hilp_frame *out, int max_out)
{
    drive_ctx x = {b, NULL, NULL, out, max_out, 0};
    b->now = now;
    for (int j = 0; j < 3; j++) {
        b->drive[j].clock = now;
        boot(&x, &b->drive[j], now, 1);
    }
    return x.n;
}

static void on_nmt(drive_ctx *x, hilp_drive_emu *d, const hilp_frame *f, double now)
{
    if (!d->booted || f->dlc != 2 || (f->data[1] != 0 && f->data[1] != d->node_id)) return;
    switch (f->data[0]) {
    case 0x01:
        d->nmt = HILP_NMT_OPERATIONAL;
        break;
    case 0x02:
        d->nmt = HILP_NMT_STOPPED;
        break;
    case 0x80:
        d->nmt = HILP_NMT_PRE_OPERATIONAL;
        break;
    case 0x81:
        boot(x, d, now, 1);
        break;
    case 0x82:
        boot(x, d, now, 0);
        break;
    default:
        break;
    }
}

int hilp_bus_is_sync(const hilp_bus *b, const hilp_frame *f)
{
    for (int j = 0; j < 3; j++)
        if (f->id == ((uint32_t)od(&b->drive[j], 0x1005, 0) & 0x7FF) && f->dlc <= 1) return 1;
    return 0;
}

/* Periods a SYNC stands for (CiA 301 7.2.5.3: the counter runs 1..0x1019 and wraps), counted into s. */
static int sync_periods(hilp_drive_emu *d, hilp_state *s, const hilp_frame *f, int count)
{
    int64_t overflow = od(d, 0x1019, 0);
    if (f->dlc != 1 || overflow < 2) {
        d->sync_counter = -1;
        return 1; /* no counter (or not configured to use it) */
    }
    int counter = f->data[0], prev = d->sync_counter, k = 1;
    d->sync_counter = counter;
    if (prev >= 1 && prev <= overflow && counter >= 1 && counter <= overflow) {
        k = (int)((counter - prev + overflow) % overflow);
        if (count && k == 0) s->sync_repeats++;
        if (count && k > 1) {
            s->sync_jumps++;
            s->sync_skipped += k - 1;
        }
    }
    return k;
}

static void on_frame(drive_ctx *x, const hilp_frame *f, double now, double period, ffd_status *status)
{
    hilp_bus *b = x->b;
    int used = 0;
    b->frames_in++;
    if (f->id == COB_NMT) {
        for (int j = 0; j < 3; j++)
            on_nmt(x, &b->drive[j], f, now);
        used = 1;
    } else if (hilp_bus_is_sync(b, f)) {
        int periods = -1;
        for (int j = 0; j < 3; j++) {
            hilp_drive_emu *d = &b->drive[j];
            if (!d->booted || f->id != ((uint32_t)od(d, 0x1005, 0) & 0x7FF)) continue;
            int k = sync_periods(d, x->s, f, periods < 0);
            if (periods < 0) periods = k;
            on_sync(x, j, now, period * (k > 0 ? k : 1));
        }
        if (periods < 0) periods = 1;
        double tau[3] = {b->drive[0].torque_Nm, b->drive[1].torque_Nm, b->drive[2].torque_Nm};
        ffd_status st = periods > 0 ? hilp_step(x->s, x->c, tau, period * periods) : FFD_OK;
        if (st != FFD_OK && *status == FFD_OK) *status = st;
        if (st == FFD_OK) {
            x->s->syncs++;
            x->s->sync_periods += periods;
        }
        b->syncs++;
        used = 1;
    }
    for (int j = 0; j < 3 && !used; j++) {
        hilp_drive_emu *d = &b->drive[j];
        if (!d->booted) continue;
        if (f->id == ((uint32_t)od(d, 0x1200, 1) & 0x7FF)) {
            hilp_frame r;
            if (d->nmt != HILP_NMT_STOPPED && sdo_server(x, j, f, now, &r)) emit(x, r.id, r.dlc, r.data);
            used = 1;
        }
        for (int n = 0; n < 4 && !used; n++) {
            uint32_t cob = (uint32_t)od(d, (uint16_t)(0x1400 + n), 1);
            if (!(cob & 0x80000000u) && f->id == (cob & 0x7FF)) {
                if (d->nmt == HILP_NMT_OPERATIONAL) on_rpdo(x, j, n, f, now); /* PDOs only in NMT operational */
                used = 1;
            }
        }
    }
    for (int j = 0; j < 3; j++) {
        hilp_drive_emu *d = &b->drive[j];
        uint32_t consumer = (uint32_t)od(d, 0x1016, 1);
        if ((consumer & 0xFFFF) == 0 || f->id != COB_HEARTBEAT + ((consumer >> 16) & 0x7F)) continue;
        used = 1; /* every drive consumes the firmware's heartbeat */
        if (f->dlc >= 1) {
            d->master_hb_seen = 1;
            d->last_master_hb = now;
            d->fault_cause &= ~(unsigned)HILP_CAUSE_HEARTBEAT;
        }
    }
    if (!used) b->frames_ignored++;
}

int hilp_bus_rx(hilp_bus *b, hilp_state *s, const hilp_config *c, const hilp_frame *in, int n_in, double now,
                double period, hilp_frame *out, int max_out, ffd_status *status)
{
    drive_ctx x = {b, s, c, out, max_out, 0};
    *status = FFD_OK;
    b->now = now;
    for (int j = 0; j < 3; j++)
        run_clock(&x, j, now);
    for (int i = 0; i < n_in; i++)
        on_frame(&x, &in[i], now, period, status);
    for (int j = 0; j < 3; j++)
        tpdos(&x, j, 0);
    return x.n;
}

int hilp_bus_fault(hilp_bus *b, int joint, hilp_frame *out, int max_out)
{
    drive_ctx x = {b, NULL, NULL, out, max_out, 0};
    if (joint < 0 || joint > 2) return 0;
    hilp_drive_emu *d = &b->drive[joint];
    raise_fault(&x, d, d->clock, d->emcy_inject_code, ERR_REG_CURRENT);
    return x.n;
}
