/* canopen.h - CANopen CiA 301/402 frames of docs/can.md: PDO pack/unpack, NMT, SYNC, EMCY, heartbeat, CiA 402 states. */
#ifndef FW_CANOPEN_H
#define FW_CANOPEN_H

#include <stdint.h>

#include "config.h"

/* A classic CAN frame as the control core sees it (the seam converts
 * struct can_frame). flags: FW_CAN_ERROR for a SocketCAN error frame, whose
 * id then holds the error class bits and data[] the details (linux/can/error.h). */
struct fw_can_frame {
    uint32_t id;
    uint8_t len;
    uint8_t flags;
    uint8_t data[8];
};
enum { FW_CAN_ERROR = 1 };

/* SocketCAN error-frame bits used (same values as linux/can/error.h; the seam asserts it). */
enum {
    FW_CAN_ERR_TX_TIMEOUT = 0x001,
    FW_CAN_ERR_CRTL = 0x004,
    FW_CAN_ERR_BUSOFF = 0x040,
    FW_CAN_ERR_RESTARTED = 0x100,
    FW_CAN_ERR_CRTL_RX_PASSIVE = 0x10,
    FW_CAN_ERR_CRTL_TX_PASSIVE = 0x20
};

/* CiA 301 */
enum {
    CO_NMT_COB = 0x000,
    CO_EMCY_BASE = 0x080,
    CO_HEARTBEAT_BASE = 0x700,
    CO_NMT_START = 0x01,
    CO_NMT_STOP = 0x02,
    CO_NMT_PRE_OPERATIONAL = 0x80,
    CO_NMT_RESET_COMMUNICATION = 0x82,
    CO_HB_BOOTUP = 0x00,
    CO_HB_STOPPED = 0x04,
    CO_HB_OPERATIONAL = 0x05,
    CO_HB_PRE_OPERATIONAL = 0x7F
};

/* CiA 402 controlwords (docs/can.md, section 7) */
enum {
    CIA402_CW_DISABLE_VOLTAGE = 0x0000,
    CIA402_CW_QUICK_STOP = 0x0002,
    CIA402_CW_SHUTDOWN = 0x0006,
    CIA402_CW_SWITCH_ON = 0x0007,
    CIA402_CW_ENABLE_OPERATION = 0x000F,
    CIA402_CW_FAULT_RESET = 0x0080,
    CIA402_MODE_CST = 10
};
enum {
    CIA402_SW_TARGET_REACHED = 0x0400, /* statusword bit 10 (in Quick stop active: standstill reached) */
    CIA402_SW_FOLLOWS_TARGET = 0x1000  /* bit 12 in the cyclic synchronous modes: the target (in CST the
                                          target torque) is used; clear in another mode or when ignored */
};

enum cia402_state {
    CIA402_NOT_READY = 0,
    CIA402_SWITCH_ON_DISABLED,
    CIA402_READY_TO_SWITCH_ON,
    CIA402_SWITCHED_ON,
    CIA402_OPERATION_ENABLED,
    CIA402_QUICK_STOP_ACTIVE,
    CIA402_FAULT_REACTION_ACTIVE,
    CIA402_FAULT,
    CIA402_UNKNOWN
};

/* The firmware's process data (docs/can.md sections 4-5): the one declaration of its PDO layout,
 * which the packing below, the boot-up's checks and the DCF check follow.
 *   RPDO1 (0x1400/0x1600): 0x6040 controlword, 0x6071 target torque
 *   TPDO1 (0x1800/0x1A00): 0x6041 statusword, 0x6064 position actual value
 *   TPDO2 (0x1801/0x1A01): 0x606C velocity actual value
 * Mapping entries are index << 16 | sub << 8 | bits (CiA 301). */
enum { CO_N_RPDO = 1, CO_N_TPDO = 2 };
/* Mapping of the firmware's PDO (tx 0: RPDO, 1: TPDO; n 0 = PDO1) in *map: the entry count, 0 for a
 * PDO the firmware does not use. */
uint32_t co_pdo_layout(int tx, int n, const uint32_t **map);
/* Bytes of that PDO. */
uint8_t co_pdo_len(int tx, int n);
/* COB-ID the firmware uses for it (jointN_rpdo_cob_id, _tpdo_cob_id, _tpdo2_cob_id), 0 if none. */
static inline uint32_t co_pdo_cob_id(const struct fw_joint_config *jc, int tx, int n)
{
    if (!tx) return n == 0 ? jc->rpdo_cob_id : 0;
    return n == 0 ? jc->tpdo_cob_id : n == 1 ? jc->tpdo2_cob_id : 0;
}

/* RPDO1: controlword, target torque (per mille of rated torque); mode: 0x6060 where mapped (the
 * firmware's layout does not: the boot-up writes 10 by SDO). */
struct co_rpdo {
    uint16_t controlword;
    int16_t target_torque_pm;
    int8_t mode;
};
/* The drive's TPDO contents: statusword, position actual (increments), velocity actual
 * (velocity_lsb_rpm units, 0x606C). */
struct co_tpdo {
    uint16_t statusword;
    int32_t position;
    int32_t velocity;
};

void co_pack_rpdo(uint32_t cob_id, const struct co_rpdo *p, struct fw_can_frame *f);
/* 0, or -1 if the frame's length is not RPDO1's. */
int co_unpack_rpdo(const struct fw_can_frame *f, struct co_rpdo *p);
/* TPDO n (0, 1) with the objects it maps from p. */
void co_pack_tpdo(int n, uint32_t cob_id, const struct co_tpdo *p, struct fw_can_frame *f);
/* The objects TPDO n maps into p (the others are left alone): 0, or -1 if the length is not TPDO n's. */
int co_unpack_tpdo(int n, const struct fw_can_frame *f, struct co_tpdo *p);
void co_nmt(uint8_t command, uint8_t node, struct fw_can_frame *f);
/* SYNC; counter 0: no data (DLC 0), else the CiA 301 counter byte (DLC 1). */
void co_sync(uint32_t cob_id, uint8_t counter, struct fw_can_frame *f);
/* The SYNC counter after `periods` control periods: 1 on the first SYNC (previous 0), then counting
 * 1..overflow and wrapping to 1 (CiA 301, 0x1019); 0 when overflow is 0 (no counter). */
uint8_t co_sync_counter_next(uint8_t previous, uint32_t periods, uint32_t overflow);
void co_heartbeat(uint8_t node, uint8_t state, struct fw_can_frame *f);

enum cia402_state cia402_decode(uint16_t statusword);
/* Controlword that moves a drive in state s one transition towards
 * Operation enabled (docs/can.md section 7); fault states get Disable voltage
 * (a fault needs the explicit reset). */
uint16_t cia402_enable_controlword(enum cia402_state s);

/* Scaling of docs/can.md sections 4-5 for joint j's config. */
double co_joint_angle_rad(const struct fw_joint_config *jc, int32_t position);
double co_joint_rate_rad_s(const struct fw_joint_config *jc, int32_t velocity);
/* Joint torque [N m] to target torque per mille, rounded and saturated to INTEGER16. */
int16_t co_torque_to_pm(const struct fw_joint_config *jc, double tau_Nm);
/* Inverses, for the simulated drives and the tests. */
int32_t co_joint_angle_to_position(const struct fw_joint_config *jc, double theta_rad);
int32_t co_joint_rate_to_velocity(const struct fw_joint_config *jc, double rate_rad_s);
double co_pm_to_torque_Nm(const struct fw_joint_config *jc, int16_t pm);

#endif /* FW_CANOPEN_H */
