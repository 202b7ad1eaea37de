/* drive.c - the HIL rig's three simulated CiA 301/402 joint drives (docs/can.md): NMT, state machine, PDOs, heartbeat, EMCY. */
#include <linux/can.h>
#include <stddef.h>
#include <string.h>

#include "plant.h"

_Static_assert(sizeof(hilp_frame) == sizeof(struct can_frame), "hilp_frame must be a struct can_frame");
_Static_assert(offsetof(hilp_frame, data) == offsetof(struct can_frame, data), "hilp_frame data offset");
_Static_assert(offsetof(hilp_frame, dlc) == offsetof(struct can_frame, len), "hilp_frame dlc offset");

#define COB_NMT 0x000u
#define COB_EMCY 0x080u
#define COB_HEARTBEAT 0x700u
#define MODE_CST 10
#define EMCY_HEARTBEAT 0x8130u  /* life guard / heartbeat consumer error */
#define EMCY_PDO_LENGTH 0x8210u /* PDO not processed due to length error */
#define ERR_REG_GENERIC 0x01u
#define ERR_REG_CURRENT 0x02u
#define ERR_REG_COMMUNICATION 0x10u
#define REMOTE_BIT 0x0200u

static const uint16_t STATUSWORD[8] = {0x0000, 0x0040, 0x0021, 0x0023, 0x0027, 0x0007, 0x000F, 0x0008};

void hilp_bus_default(hilp_bus *b)
{
    memset(b, 0, sizeof *b);
    b->sync_cob_id = 0x080;
    for (int j = 0; j < 3; j++) {
        hilp_drive_emu *d = &b->drive[j];
        d->node_id = j + 1;
        d->rpdo_cob_id = 0x200u + (uint32_t)d->node_id;
        d->tpdo_cob_id = 0x180u + (uint32_t)d->node_id;
        d->heartbeat_ms = 100;
        d->consumer_node = 127;
        d->consumer_timeout_ms = 300;
        d->quick_stop_ramp_s = 0.01;
        d->emcy_inject_code = 0x2310; /* continuous over current */
        d->nmt = HILP_NMT_PRE_OPERATIONAL;
        d->state = HILP_NOT_READY;
    }
}

static void emit(hilp_bus *b, hilp_frame *out, int max_out, int *n, uint32_t id, uint8_t dlc, const uint8_t *data)
{
    if (*n >= max_out) {
        b->out_overflow++;
        return;
    }
    hilp_frame *f = &out[(*n)++];
    memset(f, 0, sizeof *f);
    f->id = id;
    f->dlc = dlc;
    if (dlc)
        memcpy(f->data, data, dlc);
}

static void boot(hilp_bus *b, hilp_drive_emu *d, double now, hilp_frame *out, int max_out, int *n)
{
    d->booted = 1;
    d->nmt = HILP_NMT_PRE_OPERATIONAL;
    d->state = HILP_SWITCH_ON_DISABLED;
    d->cw = d->cw_prev = 0;
    d->target = 0;
    d->mode = 0;
    d->torque_Nm = 0.0;
    d->master_hb_seen = 0;
    d->last_hb_sent = now;
    uint8_t zero = HILP_NMT_BOOTUP;
    if (!(d->inject & HILP_INJ_NO_HEARTBEAT))
        emit(b, out, max_out, n, COB_HEARTBEAT + (uint32_t)d->node_id, 1, &zero);
}

int hilp_bus_power_on(hilp_bus *b, double now, hilp_frame *out, int max_out)
{
    int n = 0;
    b->now = now;
    for (int j = 0; j < 3; j++)
        boot(b, &b->drive[j], now, out, max_out, &n);
    return n;
}

static void raise_fault(hilp_bus *b, hilp_drive_emu *d, uint16_t code, uint8_t reg, hilp_frame *out, int max_out,
                        int *n)
{
    if (d->state == HILP_FAULT || d->state == HILP_FAULT_REACTION)
        return;
    d->state = HILP_FAULT_REACTION;
    d->torque_Nm = 0.0;
    d->emcy_code = code;
    uint8_t data[8] = {(uint8_t)(code & 0xFF), (uint8_t)(code >> 8), reg, 0, 0, 0, 0, 0};
    emit(b, out, max_out, n, COB_EMCY + (uint32_t)d->node_id, 8, data);
    d->emcy_sent++;
}

/* One CiA 402 transition for controlword cw (cw_prev: the one applied at the previous SYNC);
 * refuse: the drive takes none of the transitions towards Operation enabled (2, 3, 4). */
static hilp_cia402 next_state(hilp_cia402 st, uint16_t cw, uint16_t cw_prev, int refuse)
{
    if (st == HILP_FAULT)
        return ((cw & 0x80) && !(cw_prev & 0x80)) ? HILP_SWITCH_ON_DISABLED : st; /* 15, rising edge */
    if (st == HILP_NOT_READY || st == HILP_FAULT_REACTION)
        return st; /* left by the drive itself */
    if (cw & 0x80)
        return st; /* fault reset bit outside Fault: nothing else evaluated */
    int disable_voltage = (cw & 0x0002) == 0;
    int quick_stop = (cw & 0x0006) == 0x0002;
    int shutdown = (cw & 0x0007) == 0x0006;
    int switch_on = (cw & 0x000F) == 0x0007;
    int enable = (cw & 0x000F) == 0x000F;
    if (refuse) { /* transitions 2, 3, 4 only; the way down stays open */
        shutdown = shutdown && st != HILP_SWITCH_ON_DISABLED;
        switch_on = switch_on && st != HILP_READY_TO_SWITCH_ON;
        enable = enable && st != HILP_READY_TO_SWITCH_ON && st != HILP_SWITCHED_ON;
    }
    switch (st) {
    case HILP_SWITCH_ON_DISABLED:
        return shutdown ? HILP_READY_TO_SWITCH_ON : st; /* 2 */
    case HILP_READY_TO_SWITCH_ON:
        if (disable_voltage || quick_stop)
            return HILP_SWITCH_ON_DISABLED; /* 7 */
        if (switch_on)
            return HILP_SWITCHED_ON; /* 3 */
        if (enable)
            return HILP_OPERATION_ENABLED; /* 3 + 4, as EPOS drives accept */
        return st;
    case HILP_SWITCHED_ON:
        if (disable_voltage || quick_stop)
            return HILP_SWITCH_ON_DISABLED; /* 10 */
        if (shutdown)
            return HILP_READY_TO_SWITCH_ON; /* 6 */
        if (enable)
            return HILP_OPERATION_ENABLED; /* 4 */
        return st;
    case HILP_OPERATION_ENABLED:
        if (disable_voltage)
            return HILP_SWITCH_ON_DISABLED; /* 9 */
        if (quick_stop)
            return HILP_QUICK_STOP_ACTIVE; /* 11 */
        if (shutdown)
            return HILP_READY_TO_SWITCH_ON; /* 8 */
        if (switch_on)
            return HILP_SWITCHED_ON; /* 5 */
        return st;
    case HILP_QUICK_STOP_ACTIVE:
        return disable_voltage ? HILP_SWITCH_ON_DISABLED : st; /* 12 */
    default:
        return st;
    }
}

uint16_t hilp_statusword(const hilp_bus *b, int joint)
{
    if (joint < 0 || joint > 2)
        return 0;
    const hilp_drive_emu *d = &b->drive[joint];
    unsigned st = (unsigned)d->state;
    return (uint16_t)((st < 8 ? STATUSWORD[st] : 0) | REMOTE_BIT);
}

const char *hilp_state_name(hilp_cia402 st)
{
    static const char *const NAMES[8] = {"not ready to switch on", "switch on disabled", "ready to switch on",
                                         "switched on", "operation enabled", "quick stop active",
                                         "fault reaction active", "fault"};
    unsigned i = (unsigned)st;
    return i < 8 ? NAMES[i] : "?";
}

/* Time-driven duties: heartbeat production and the consumer of the firmware's heartbeat. */
static void tick(hilp_bus *b, hilp_drive_emu *d, double now, hilp_frame *out, int max_out, int *n)
{
    if (!d->booted)
        return;
    if (d->master_hb_seen && d->consumer_timeout_ms > 0 &&
        now - d->last_master_hb > (double)d->consumer_timeout_ms / 1000.0 && d->state != HILP_FAULT &&
        d->state != HILP_FAULT_REACTION) {
        d->master_hb_seen = 0; /* one event per loss */
        raise_fault(b, d, EMCY_HEARTBEAT, ERR_REG_COMMUNICATION, out, max_out, n);
    }
    if (!(d->inject & HILP_INJ_NO_HEARTBEAT) && d->heartbeat_ms > 0 &&
        now - d->last_hb_sent >= (double)d->heartbeat_ms / 1000.0 - 1e-9) {
        d->last_hb_sent = now;
        uint8_t st = (uint8_t)d->nmt;
        emit(b, out, max_out, n, COB_HEARTBEAT + (uint32_t)d->node_id, 1, &st);
    }
}

/* A SYNC: apply the latched RPDO (state machine, torque), then sample and send TPDO1. */
static void on_sync(hilp_bus *b, hilp_drive_emu *d, const hilp_state *s, const hilp_config *c, int j, double now,
                    double period, hilp_frame *out, int max_out, int *n)
{
    if (!d->booted || d->nmt != HILP_NMT_OPERATIONAL) {
        d->torque_Nm = 0.0;
        return;
    }
    if (d->state == HILP_FAULT_REACTION) {
        d->state = HILP_FAULT; /* the reaction (torque off) takes one cycle */
    } else {
        hilp_cia402 prev = d->state;
        d->state = next_state(d->state, d->cw, d->cw_prev, (d->inject & HILP_INJ_REFUSE_ENABLE) != 0);
        if (d->state == HILP_QUICK_STOP_ACTIVE && prev != HILP_QUICK_STOP_ACTIVE) {
            d->qs_started = now;
            d->qs_torque_Nm = d->torque_Nm;
        }
        if (prev == HILP_FAULT && d->state == HILP_SWITCH_ON_DISABLED) {
            d->emcy_code = 0;
            uint8_t data[8] = {0};
            emit(b, out, max_out, n, COB_EMCY + (uint32_t)d->node_id, 8, data); /* error reset */
            d->emcy_sent++;
        }
    }
    d->cw_prev = d->cw;
    if (d->state == HILP_OPERATION_ENABLED && d->mode == MODE_CST) {
        d->torque_Nm = hilp_torque_of_target(c, j, d->target);
    } else if (d->state == HILP_QUICK_STOP_ACTIVE) {
        double ramp = d->quick_stop_ramp_s;
        double frac = ramp <= 0.0 ? 0.0 : 1.0 - (now - d->qs_started + period) / ramp;
        if (frac <= 0.0) {
            frac = 0.0;
            d->state = HILP_SWITCH_ON_DISABLED; /* option code 2 */
        }
        d->torque_Nm = d->qs_torque_Nm * frac;
    } else {
        d->torque_Nm = 0.0;
    }
    if (d->inject & HILP_INJ_NO_TPDO)
        return;
    if (!(d->inject & HILP_INJ_ENCODER_STUCK))
        hilp_measure(s, c, j, &d->last_position, &d->last_velocity);
    uint16_t sw = hilp_statusword(b, j);
    uint32_t pos = (uint32_t)d->last_position;
    uint16_t vel = (uint16_t)d->last_velocity;
    uint8_t data[8] = {(uint8_t)(sw & 0xFF), (uint8_t)(sw >> 8),           (uint8_t)(pos & 0xFF),
                       (uint8_t)((pos >> 8) & 0xFF), (uint8_t)((pos >> 16) & 0xFF), (uint8_t)(pos >> 24),
                       (uint8_t)(vel & 0xFF), (uint8_t)(vel >> 8)};
    emit(b, out, max_out, n, d->tpdo_cob_id, 8, data);
    d->tpdo_sent++;
}

static void on_nmt(hilp_bus *b, hilp_drive_emu *d, const hilp_frame *f, double now, hilp_frame *out, int max_out,
                   int *n)
{
    if (!d->booted || f->dlc != 2 || (f->data[1] != 0 && f->data[1] != d->node_id))
        return;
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
    case 0x82:
        boot(b, d, now, out, max_out, n);
        break;
    default:
        break;
    }
}

int hilp_bus_rx(hilp_bus *b, hilp_state *s, const hilp_config *c, const hilp_frame *in, int n_in, double now,
                double period, hilp_frame *out, int max_out, ffd_status *status)
{
    int n = 0;
    *status = FFD_OK;
    b->now = now;
    for (int i = 0; i < n_in; i++) {
        const hilp_frame *f = &in[i];
        int used = 0;
        b->frames_in++;
        if (f->id == COB_NMT) {
            for (int j = 0; j < 3; j++)
                on_nmt(b, &b->drive[j], f, now, out, max_out, &n);
            used = 1;
        } else if (f->id == b->sync_cob_id && f->dlc <= 1) {
            for (int j = 0; j < 3; j++)
                tick(b, &b->drive[j], now, out, max_out, &n);
            double tau[3];
            for (int j = 0; j < 3; j++) {
                on_sync(b, &b->drive[j], s, c, j, now, period, out, max_out, &n);
                tau[j] = b->drive[j].torque_Nm;
            }
            ffd_status st = hilp_step(s, c, tau, period);
            if (st != FFD_OK && *status == FFD_OK)
                *status = st;
            if (st == FFD_OK)
                s->syncs++;
            b->syncs++;
            used = 1;
        }
        for (int j = 0; j < 3 && !used; j++) {
            hilp_drive_emu *d = &b->drive[j];
            if (f->id != d->rpdo_cob_id)
                continue;
            used = 1;
            if (!d->booted || d->nmt != HILP_NMT_OPERATIONAL)
                break; /* PDOs only in NMT operational */
            if (f->dlc != 5) {
                raise_fault(b, d, EMCY_PDO_LENGTH, ERR_REG_COMMUNICATION, out, max_out, &n);
                break;
            }
            d->cw = (uint16_t)(f->data[0] | (f->data[1] << 8));
            d->target = (int16_t)(uint16_t)(f->data[2] | (f->data[3] << 8));
            d->mode = (int8_t)f->data[4];
        }
        for (int j = 0; j < 3; j++) {
            hilp_drive_emu *d = &b->drive[j];
            if (f->id != COB_HEARTBEAT + (uint32_t)d->consumer_node)
                continue;
            used = 1; /* every drive consumes the firmware's heartbeat */
            if (f->dlc >= 1) {
                d->master_hb_seen = 1;
                d->last_master_hb = now;
            }
        }
        if (!used)
            b->frames_ignored++;
    }
    for (int j = 0; j < 3; j++)
        tick(b, &b->drive[j], now, out, max_out, &n);
    return n;
}

int hilp_bus_fault(hilp_bus *b, int joint, hilp_frame *out, int max_out)
{
    int n = 0;
    if (joint < 0 || joint > 2)
        return 0;
    hilp_drive_emu *d = &b->drive[joint];
    raise_fault(b, d, d->emcy_inject_code, ERR_REG_GENERIC | ERR_REG_CURRENT, out, max_out, &n);
    return n;
}
