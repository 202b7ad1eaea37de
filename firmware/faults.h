/* faults.h - the firmware's states and latched fault bits with their names: the one declaration firmware and host share. */
#ifndef FW_FAULTS_H
#define FW_FAULTS_H

#include <stdint.h>

/* Bound by cffi (host/_ffi_build.py): the host's status, log and HIL report
 * decode states and faults through these, never through a copy. */
/* cffi:begin */
/* Firmware (RT loop) state, reported in fw_status.state. */
enum fw_state {
    FW_STATE_BOOT = 0,     /* boot-up: drives reset, checked and configured by SDO, started, first TPDOs */
    FW_STATE_IDLE = 1,     /* drives switched on disabled, zero torque; trajectories may be replaced */
    FW_STATE_ENABLING = 2, /* CiA 402 sequence towards Operation enabled (start command accepted) */
    FW_STATE_RUNNING = 3,  /* tracking the stored trajectory, eq. (23) + PID */
    FW_STATE_HOLDING = 4,  /* trajectory ended: holding the final reference for hold_after_end_s */
    FW_STATE_STOPPING = 5, /* quick stop then disable voltage, back to IDLE */
    FW_STATE_FAULT = 6,    /* fault reaction: quick stop + zero torque, latched until reset */
    FW_STATE_SHUTDOWN = 7  /* SIGTERM/SIGINT: motors made safe, daemon exiting */
};

/* Latched fault bits (fw_status.faults). The reaction to every one is the
 * same: every drive gets quick stop + zero target torque, the run ends,
 * and the bit stays set until FW_CMD_RESET_FAULTS. */
enum fw_fault {
    FW_FAULT_HEARTBEAT = 1u << 0,       /* drive heartbeat missing > heartbeat_timeout_ms, or not operational */
    FW_FAULT_EMCY = 1u << 1,            /* EMCY frame with error code != 0 from a drive */
    FW_FAULT_CAN_BUS = 1u << 2,         /* controller bus-off or error-passive (CAN error frame) */
    FW_FAULT_TPDO = 1u << 3,            /* TPDO missing for more than tpdo_max_missed_cycles */
    FW_FAULT_VISION = 1u << 4,          /* vision stale beyond vision_timeout_ms */
    FW_FAULT_NONFINITE = 1u << 5,       /* NaN/inf anywhere in the loop */
    FW_FAULT_SINGULAR = 1u << 6,        /* cond(J_D) above jd_cond_max */
    FW_FAULT_JOINT_POSITION = 1u << 7,  /* joint outside [jointN_min_rad, jointN_max_rad] */
    FW_FAULT_JOINT_VELOCITY = 1u << 8,  /* |joint rate| above jointN_rate_max_rad_s */
    FW_FAULT_TORQUE = 1u << 9,          /* torque demand saturated > torque_saturation_max_cycles */
    FW_FAULT_TRACKING = 1u << 10,       /* gripper or joint tracking error beyond its limit */
    FW_FAULT_SIGNAL = 1u << 11,         /* SIGTERM / SIGINT received */
    FW_FAULT_DRIVE = 1u << 12,          /* drive statusword reports Fault, or left Operation enabled */
    FW_FAULT_ENABLE_TIMEOUT = 1u << 13, /* drive did not reach Operation enabled within enable_timeout_ms */
    FW_FAULT_CAN_TX = 1u << 14,         /* a frame could not be queued on the CAN socket */
    FW_FAULT_OVERRUN = 1u << 15,        /* more than overrun_max_consecutive deadline overruns in a row */
    FW_FAULT_ENCODER = 1u << 16,        /* encoders disagree with vision: |FK(vision chaser, encoders) - vision
                                          gripper| above encoder_vision_max_m / _rad (stuck or slipped encoder) */
    FW_FAULT_DRIVE_MODE = 1u << 17,     /* a drive not in cyclic synchronous torque mode: 0x6061 != 10 before
                                          enable, or Operation enabled with statusword bit 12 clear */
    FW_FAULT_DRIVE_CONFIG = 1u << 18,   /* boot-up: a configuration write refused, a PDO layout or a scaling
                                          object (0x6076, 0x6091, 0x608F) differs from the configuration; before
                                          enable, 0x6076 differs, or an SDO check got no valid answer */
    FW_FAULT_IDENTITY = 1u << 19        /* boot-up: 0x1000 / 0x1018 differ from jointN_device_type, _vendor_id,
                                          _product_code */
};
enum { FW_FAULT_COUNT = 20 };

/* Short names ("heartbeat", "tracking", ...; "unknown" for anything else). */
const char *fw_fault_name(uint32_t bit);
const char *fw_state_name(enum fw_state s);
/* cffi:end */

#endif
