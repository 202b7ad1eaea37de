/* faults.c - names of the firmware states and latched faults (faults.h). */
#include "faults.h"

const char *fw_fault_name(uint32_t bit)
{
    switch (bit) {
    case FW_FAULT_HEARTBEAT:
        return "heartbeat";
    case FW_FAULT_EMCY:
        return "emcy";
    case FW_FAULT_CAN_BUS:
        return "can_bus";
    case FW_FAULT_TPDO:
        return "tpdo";
    case FW_FAULT_VISION:
        return "vision";
    case FW_FAULT_NONFINITE:
        return "nonfinite";
    case FW_FAULT_SINGULAR:
        return "singular";
    case FW_FAULT_JOINT_POSITION:
        return "joint_position";
    case FW_FAULT_JOINT_VELOCITY:
        return "joint_velocity";
    case FW_FAULT_TORQUE:
        return "torque";
    case FW_FAULT_TRACKING:
        return "tracking";
    case FW_FAULT_SIGNAL:
        return "signal";
    case FW_FAULT_DRIVE:
        return "drive";
    case FW_FAULT_ENABLE_TIMEOUT:
        return "enable_timeout";
    case FW_FAULT_CAN_TX:
        return "can_tx";
    case FW_FAULT_OVERRUN:
        return "overrun";
    case FW_FAULT_ENCODER:
        return "encoder";
    case FW_FAULT_DRIVE_MODE:
        return "drive_mode";
    case FW_FAULT_DRIVE_CONFIG:
        return "drive_config";
    case FW_FAULT_IDENTITY:
        return "identity";
    default:
        break;
    }
    return "unknown";
}

const char *fw_state_name(enum fw_state s)
{
    switch (s) {
    case FW_STATE_BOOT:
        return "boot";
    case FW_STATE_IDLE:
        return "idle";
    case FW_STATE_ENABLING:
        return "enabling";
    case FW_STATE_RUNNING:
        return "running";
    case FW_STATE_HOLDING:
        return "holding";
    case FW_STATE_STOPPING:
        return "stopping";
    case FW_STATE_FAULT:
        return "fault";
    case FW_STATE_SHUTDOWN:
        return "shutdown";
    }
    return "unknown";
}
