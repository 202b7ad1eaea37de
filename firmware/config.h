/* config.h - firmware configuration: defaults, "key = value" file parser, range and consistency checks. */
#ifndef FW_CONFIG_H
#define FW_CONFIG_H

#include <stddef.h>
#include <stdint.h>

#include "ffd.h"
#include "traj.h"

/*
 * Between cffi:begin and cffi:end: plain declarations, bound by the host
 * (host/_ffi_build.py) so that every reader of the configuration (the HIL
 * rig, `host upload`) uses this parser and these defaults. Literal array
 * sizes only (3 = FW_NJ).
 */

/* cffi:begin */
enum { FW_NJ = 3 };

/* One joint drive (CiA 402 node) and its joint controller. */
struct fw_joint_config {
    uint32_t node_id;              /* CANopen node id 1..127 */
    uint32_t rpdo_cob_id;          /* RPDO1 COB-id (default 0x200 + node) */
    uint32_t tpdo_cob_id;          /* TPDO1 COB-id (default 0x180 + node) */
    uint32_t tpdo2_cob_id;         /* TPDO2 COB-id (default 0x280 + node) */
    char dcf[256];                 /* CiA 306 DCF/EDS the boot-up configures the drive from ("": none) */
    uint32_t device_type;          /* expected 0x1000 (0: not checked) */
    uint32_t vendor_id;            /* expected 0x1018 sub 1 (0: not checked) */
    uint32_t product_code;         /* expected 0x1018 sub 2 (0: not checked) */
    double encoder_counts_per_rev; /* absolute joint encoder increments per revolution */
    double encoder_offset_counts;  /* position actual value at theta = 0 */
    int32_t direction;             /* +1 or -1: sign between drive and joint (theta of eq. 1) */
    double gear_ratio;             /* harmonic drive ratio, motor turns per joint turn */
    double rated_torque_mNm;       /* motor rated torque (drive 0x6076), mN m */
    double velocity_lsb_rpm;       /* motor rpm per LSB of the velocity actual value 0x606C */
    double min_rad, max_rad;       /* joint position limits */
    double rate_max_rad_s;         /* measured joint rate limit (fault) */
    double rate_cmd_max_rad_s;     /* saturation of the eq. (23) joint rate command */
    double torque_max_Nm;          /* joint torque output limit of the PID */
    double kp_Nm_per_rad;          /* PID gains */
    double ki_Nm_per_rad_s;
    double kd_Nm_s_per_rad;
    double integral_max_Nm;  /* anti-windup: |ki * integral| limit */
    double track_max_rad;    /* |theta_set - theta| limit (fault) */
    double accel_max_rad_s2; /* joint acceleration limit of a stored trajectory */
};

struct fw_config {
    uint32_t rate_hz;            /* control rate, 1..600 (bus load, docs/can.md) */
    double time_dilation;        /* wall-clock period = dilation / rate_hz (HIL under qemu), >= 1 */
    int32_t sched_fifo_priority; /* 0: normal scheduling, 1..99: SCHED_FIFO priority */
    int32_t lockstep;            /* 1: simulator-released ticks (seam.h), virtual CAN only; 0 on a board */
    char can_interface[32];
    uint32_t master_node_id; /* firmware heartbeat producer node id */
    uint32_t sync_cob_id;
    uint32_t sync_counter_overflow; /* CiA 301 0x1019: 0 = SYNC without counter, else 2..240 */
    uint32_t master_heartbeat_ms;
    uint32_t heartbeat_timeout_ms; /* drive heartbeat consumer time */
    uint32_t boot_timeout_ms;
    int32_t nmt_reset_communication; /* 1: boot-up starts with NMT Reset communication of each drive */
    uint32_t enable_timeout_ms;
    uint32_t stop_timeout_ms;
    uint32_t tpdo_max_missed_cycles;
    uint32_t shutdown_cycles;
    uint32_t overrun_max_consecutive;
    uint32_t vision_udp_port;
    char vision_bind_address[64];
    char vision_sender_address[64]; /* datagrams only from this IPv4 address ("0.0.0.0": any) */
    uint32_t vision_sender_port;    /* ... and this source port (0: any) */
    uint32_t vision_stale_ms;
    uint32_t vision_timeout_ms;
    double gc_per_s;               /* g_c of eq. (23) */
    int32_t feedforward;           /* 1: add the reference gripper velocity to eq. (23) */
    int32_t hold_integral;         /* 1: integral on the Cartesian error while holding the final pose */
    int32_t joint_decoupling;      /* 1: joint torques through H* diag(H*)^-1 (fw_joint_decouple) */
    double drift_observer_s;       /* time constant of the estimator's drift observer (fw_estimator), 0: off */
    double jd_cond_max;            /* condition number limit of J_D */
    double tracking_pos_max_m;     /* |r_g,ref - r_g| limit (fault) */
    double tracking_psi_max_rad;   /* |psi_g,ref - psi_g| limit (fault) */
    double encoder_vision_max_m;   /* |FK(vision chaser, encoders) - vision gripper| limit at each fix (fault) */
    double encoder_vision_max_rad; /* same for the gripper orientation (fault) */
    double start_pos_max_m;        /* start refused when farther from sample 0 */
    double start_psi_max_rad;
    uint32_t torque_saturation_max_cycles;
    double hold_after_end_s; /* hold the final reference after the last sample */
    double traj_fk_max_m;    /* stored trajectory: |gripper reference - FK(chaser, joints)| limit */
    double traj_fk_max_rad;
    double traj_rest_max_rad_s;    /* stored trajectory: joint rates of the first step (starts at rest) */
    uint32_t status_period_cycles; /* status snapshot publication period */
    char traj_path[256];
    char log_dir[256];
    char serial_device[128];         /* empty: no link server */
    struct fw_joint_config joint[3]; /* FW_NJ */
    ffd_params robot;                /* mass properties for J_D and the momentum model (default: paper, Table 1) */
};

/* Defaults documented in docs/firmware.md and firmware/ovf-fw.conf. */
void fw_config_defaults(struct fw_config *c);

/* Parse text (a whole config file) over the defaults already in c; then check.
 * Syntax (docs/firmware.md, "Configuration"): one "key = value" per line;
 * a '#' at the start of a line, at the start of a value or after a blank
 * starts a comment (inside a value, as in "runs#1", it is kept); integers are decimal (leading zeros
 * too) or 0x-hex; a key given twice is an error.
 * 0 on success; -1 with a message "line N: ..." in err (range and
 * consistency errors name the line that set the offending key). */
int fw_config_parse(struct fw_config *c, const char *text, char *err, size_t err_cap);

/* Read and parse the file at path (max 64 KiB). 0 or -1 with err. */
int fw_config_load(struct fw_config *c, const char *path, char *err, size_t err_cap);

/* Ranges and cross-field consistency. 0 or -1 with err. */
int fw_config_check(const struct fw_config *c, char *err, size_t err_cap);

/* What a stored trajectory must mean under this configuration (traj_check_meaning). */
void fw_config_traj_limits(const struct fw_config *c, traj_limits *out);

/* The i-th key name (0, 1, ... until -1), e.g. "rate_hz", "joint2_min_rad". */
int fw_config_key(size_t i, char *out, size_t cap);

/* The value of a key as text that parses back to the same value
 * (integers decimal, reals in the fewest of 15..17 digits that read back exactly). 0, or -1 for an
 * unknown key or a too small buffer. */
int fw_config_value(const struct fw_config *c, const char *key, char *out, size_t cap);
/* cffi:end */

#endif /* FW_CONFIG_H */
