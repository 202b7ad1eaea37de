/* canopen.c - CiA 301/402 frame packing, statusword decoding and joint unit scaling (docs/can.md). */
#include "canopen.h"

#include <math.h>
#include <string.h>

static const double two_pi = 6.28318530717958647692;

static const uint32_t RPDO1_MAP[] = {0x60400010u, 0x60710010u};
static const uint32_t TPDO1_MAP[] = {0x60410010u, 0x60640020u};
static const uint32_t TPDO2_MAP[] = {0x606C0020u};

uint32_t co_pdo_layout(int tx, int n, const uint32_t **map)
{
    *map = NULL;
    if (!tx && n == 0) {
        *map = RPDO1_MAP;
        return sizeof RPDO1_MAP / sizeof RPDO1_MAP[0];
    }
    if (tx && n == 0) {
        *map = TPDO1_MAP;
        return sizeof TPDO1_MAP / sizeof TPDO1_MAP[0];
    }
    if (tx && n == 1) {
        *map = TPDO2_MAP;
        return sizeof TPDO2_MAP / sizeof TPDO2_MAP[0];
    }
    return 0;
}

uint8_t co_pdo_len(int tx, int n)
{
    const uint32_t *m;
    uint32_t k = co_pdo_layout(tx, n, &m), bits = 0;
    for (uint32_t i = 0; i < k; i++)
        bits += m[i] & 0xFFu;
    return (uint8_t)(bits / 8);
}

static void put_le(uint8_t *p, uint32_t v, int bytes)
{
    for (int i = 0; i < bytes; i++)
        p[i] = (uint8_t)(v >> (8 * i));
}

static uint32_t get_le(const uint8_t *p, int bytes)
{
    uint32_t v = 0;
    for (int i = 0; i < bytes; i++)
        v |= (uint32_t)p[i] << (8 * i);
    return v;
}

void co_pack_rpdo(uint32_t cob_id, const struct co_rpdo *p, struct fw_can_frame *f)
{
    const uint32_t *m;
    uint32_t k = co_pdo_layout(0, 0, &m), at = 0;
    memset(f, 0, sizeof *f);
    f->id = cob_id;
    for (uint32_t i = 0; i < k; i++) {
        int bytes = (int)(m[i] & 0xFFu) / 8;
        uint16_t index = (uint16_t)(m[i] >> 16);
        uint32_t v = index == 0x6040   ? p->controlword
                     : index == 0x6071 ? (uint16_t)p->target_torque_pm
                     : index == 0x6060 ? (uint8_t)p->mode
                                       : 0u;
        put_le(f->data + at, v, bytes);
        at += (uint32_t)bytes;
    }
    f->len = (uint8_t)at;
}

int co_unpack_rpdo(const struct fw_can_frame *f, struct co_rpdo *p)
{
    const uint32_t *m;
    uint32_t k = co_pdo_layout(0, 0, &m), at = 0;
    if (f->len != co_pdo_len(0, 0)) return -1;
    for (uint32_t i = 0; i < k; i++) {
        int bytes = (int)(m[i] & 0xFFu) / 8;
        uint32_t v = get_le(f->data + at, bytes);
        switch (m[i] >> 16) {
        case 0x6040:
            p->controlword = (uint16_t)v;
            break;
        case 0x6071:
            p->target_torque_pm = (int16_t)v;
            break;
        case 0x6060:
            p->mode = (int8_t)v;
            break;
        default:
            break;
        }
        at += (uint32_t)bytes;
    }
    return 0;
}

void co_pack_tpdo(int n, uint32_t cob_id, const struct co_tpdo *p, struct fw_can_frame *f)
{
    const uint32_t *m;
    uint32_t k = co_pdo_layout(1, n, &m), at = 0;
    memset(f, 0, sizeof *f);
    f->id = cob_id;
    for (uint32_t i = 0; i < k; i++) {
        int bytes = (int)(m[i] & 0xFFu) / 8;
        uint16_t index = (uint16_t)(m[i] >> 16);
        uint32_t v = index == 0x6041   ? p->statusword
                     : index == 0x6064 ? (uint32_t)p->position
                     : index == 0x606C ? (uint32_t)p->velocity
                                       : 0u;
        put_le(f->data + at, v, bytes);
        at += (uint32_t)bytes;
    }
    f->len = (uint8_t)at;
}

int co_unpack_tpdo(int n, const struct fw_can_frame *f, struct co_tpdo *p)
{
    const uint32_t *m;
    uint32_t k = co_pdo_layout(1, n, &m), at = 0;
    if (k == 0 || f->len != co_pdo_len(1, n)) return -1;
    for (uint32_t i = 0; i < k; i++) {
        int bytes = (int)(m[i] & 0xFFu) / 8;
        uint32_t v = get_le(f->data + at, bytes);
        switch (m[i] >> 16) {
        case 0x6041:
            p->statusword = (uint16_t)v;
            break;
        case 0x6064:
            p->position = (int32_t)v;
            break;
        case 0x606C:
            p->velocity = (int32_t)v;
            break;
        default:
            break;
        }
        at += (uint32_t)bytes;
    }
    return 0;
}

void co_nmt(uint8_t command, uint8_t node, struct fw_can_frame *f)
{
    memset(f, 0, sizeof *f);
    f->id = CO_NMT_COB;
    f->len = 2;
    f->data[0] = command;
    f->data[1] = node;
}

void co_sync(uint32_t cob_id, uint8_t counter, struct fw_can_frame *f)
{
    memset(f, 0, sizeof *f);
    f->id = cob_id;
    if (counter) {
        f->len = 1;
        f->data[0] = counter;
    }
}

uint8_t co_sync_counter_next(uint8_t previous, uint32_t periods, uint32_t overflow)
{
    if (overflow == 0) return 0;
    if (previous == 0) return 1;
    return (uint8_t)((previous - 1u + periods % overflow) % overflow + 1u);
}

void co_heartbeat(uint8_t node, uint8_t state, struct fw_can_frame *f)
{
    memset(f, 0, sizeof *f);
    f->id = CO_HEARTBEAT_BASE + node;
    f->len = 1;
    f->data[0] = state;
}

enum cia402_state cia402_decode(uint16_t sw)
{
    if ((sw & 0x4F) == 0x00) return CIA402_NOT_READY;
    if ((sw & 0x4F) == 0x40) return CIA402_SWITCH_ON_DISABLED;
    if ((sw & 0x6F) == 0x21) return CIA402_READY_TO_SWITCH_ON;
    if ((sw & 0x6F) == 0x23) return CIA402_SWITCHED_ON;
    if ((sw & 0x6F) == 0x27) return CIA402_OPERATION_ENABLED;
    if ((sw & 0x6F) == 0x07) return CIA402_QUICK_STOP_ACTIVE;
    if ((sw & 0x4F) == 0x0F) return CIA402_FAULT_REACTION_ACTIVE;
    if ((sw & 0x4F) == 0x08) return CIA402_FAULT;
    return CIA402_UNKNOWN;
}

uint16_t cia402_enable_controlword(enum cia402_state s)
{
    switch (s) {
    case CIA402_SWITCH_ON_DISABLED:
        return CIA402_CW_SHUTDOWN;
    case CIA402_READY_TO_SWITCH_ON:
        return CIA402_CW_SWITCH_ON;
    case CIA402_SWITCHED_ON:
        return CIA402_CW_ENABLE_OPERATION;
    case CIA402_OPERATION_ENABLED:
        return CIA402_CW_ENABLE_OPERATION;
    /* Quick stop active goes to Switch on disabled with Disable voltage first. */
    case CIA402_QUICK_STOP_ACTIVE:
    case CIA402_NOT_READY:
    case CIA402_FAULT_REACTION_ACTIVE:
    case CIA402_FAULT:
    case CIA402_UNKNOWN:
        break;
    }
    return CIA402_CW_DISABLE_VOLTAGE;
}

double co_joint_angle_rad(const struct fw_joint_config *jc, int32_t position)
{
    return (double)jc->direction * two_pi * ((double)position - jc->encoder_offset_counts) / jc->encoder_counts_per_rev;
}

double co_joint_rate_rad_s(const struct fw_joint_config *jc, int32_t velocity)
{
    return (double)jc->direction * (double)velocity * jc->velocity_lsb_rpm * (two_pi / 60.0) / jc->gear_ratio;
}

static double sat(double v, double lim)
{
    return v > lim ? lim : v < -lim ? -lim : v;
}

int16_t co_torque_to_pm(const struct fw_joint_config *jc, double tau_Nm)
{
    double pm = 1000.0 * (double)jc->direction * tau_Nm / (jc->gear_ratio * jc->rated_torque_mNm / 1000.0);
    if (!isfinite(pm)) return 0;
    return (int16_t)lrint(sat(pm, 32767.0));
}

int32_t co_joint_angle_to_position(const struct fw_joint_config *jc, double theta_rad)
{
    double p = (double)jc->direction * theta_rad / two_pi * jc->encoder_counts_per_rev + jc->encoder_offset_counts;
    return (int32_t)lrint(sat(p, 2147483647.0));
}

int32_t co_joint_rate_to_velocity(const struct fw_joint_config *jc, double rate_rad_s)
{
    double v = (double)jc->direction * rate_rad_s * jc->gear_ratio / (two_pi / 60.0) / jc->velocity_lsb_rpm;
    if (!isfinite(v)) return 0;
    return (int32_t)lrint(sat(v, 2147483647.0));
}

double co_pm_to_torque_Nm(const struct fw_joint_config *jc, int16_t pm)
{
    return (double)jc->direction * (double)pm / 1000.0 * (jc->gear_ratio * jc->rated_torque_mNm / 1000.0);
}
