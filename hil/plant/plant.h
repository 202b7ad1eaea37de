/* plant.h - HIL plant core: eq. (4) through shared/ffd.h plus the drives' and the table's imperfections, one call per SYNC. */
#ifndef HILP_PLANT_H
#define HILP_PLANT_H

#include <stddef.h>
#include <stdint.h>

#include "ffd.h"

/*
 * The simulated free-floating chaser + 3-link arm of the HIL rig and of the firmware's bus-less
 * unit tests (tests/firmware/fw_sim.h), in C so that the per-SYNC work costs one foreign call. Physics never looks at the wall clock: hilp_sync()
 * advances the state by the nominal period it is given.
 *
 * Model, per joint j (all joint side, SI):
 *   command     tau_c,j = d_j * target_j * G_j * T_r,j / 1e6        (docs/can.md section 4, per mille
 *                                                                      of the rated torque 0x6076)
 *               clipped to +-torque_limit_Nm                           [HILP_TORQUE_LIMIT]
 *   delivered   tau_j' = (tau_c,j - tau_j) / current_lag_s             [HILP_CURRENT_LAG]
 *               (solved exactly over each sub-step; off: tau_j = tau_c,j)
 *   friction    f_j = coulomb_Nm * tanh(dtheta_j / friction_vel_rad_s) + viscous_Nm_s * dtheta_j
 *               (harmonic drive, opposes the joint rate)               [HILP_FRICTION]
 *   chaser      F = tilt_force_N * [cos, sin](tilt_direction_rad)     [HILP_TILT]
 *               (imperfectly levelled table: constant, inertial frame, at the chaser CoM)
 *   drag        Q += sum_b J_b^T (-c_b v_b) + J_w,b^T (-k_b omega_b)     [drag_N_s_m, drag_N_m_s]
 *               (air bearings, hilp_drag_add in mismatch.h; default coefficients 0 = off)
 *   eq. (4)     qdd = M^-1 (Q - C qd),  Q = [F, 0, tau - f]            (ffd_forward_dynamics)
 * integrated by classical RK4 with friction and the lagged torque evaluated at every stage,
 * in n equal sub-steps of at most substep_s (and short enough for the friction's stiffness).
 *   blocked     a joint in hilp_state.blocked is mechanically locked (drill): qd_j = qdd_j = 0 by
 *               an internal joint constraint torque, so momentum stays conserved; locking a moving
 *               joint is a perfectly inelastic impact (the velocity projection qd+ = qd - M^-1 e_j
 *               qd_j / (M^-1)_jj, which conserves momentum too).
 *
 * Measurement (sampled at the SYNC instant, before the plant moves on; docs/can.md section 5):
 *   position    0x6064 = offset + d_j * theta_j * counts_per_rev / 2 pi, rounded down to a multiple
 *               of encoder_step_counts [HILP_ENCODER_STEP] (off: 1 count), wrapped to int32
 *   velocity    0x606C = round(d_j * dtheta_j * G_j * 60 / 2 pi / velocity_lsb_rpm) (hilp_velocity32);
 *               0x2C01 (hilp_measure) is it saturated to +-32767
 *
 * Defaults (hilp_config_default): the paper's Table 1 / section 4.1 body (ffd_params_paper), the
 * drives' scaling from the defaults of their object dictionary (od.c, drives/ovf-drive.eds: 0x6091
 * G 100, 0x6076 T_r 100 mN m, 0x607E d +1, 0x608F 2^19 counts per joint turn, 0x6072 limit 400 per
 * mille = 4 N m; offset 0, 1 rpm/LSB), and the effects of hil/disturb.py: lag 2 ms, Coulomb
 * 0.08 N m over 0.01 rad/s, viscous 0.05 N m s, encoder step 4 counts, tilt 3 mN at 30 deg;
 * every effect on. A cleared bit in `effects` switches that effect off, whatever its value.
 *
 * No heap, no globals, no I/O.
 */

/* cffi:begin */
enum {
    HILP_CURRENT_LAG = 1,
    HILP_TORQUE_LIMIT = 2,
    HILP_FRICTION = 4,
    HILP_ENCODER_STEP = 8,
    HILP_TILT = 16,
    HILP_ALL_EFFECTS = 31
};

typedef struct {
    double gear_ratio;       /* G_j, motor turns per joint turn */
    double rated_torque_mNm; /* T_r,j, motor rated torque (object 0x6076), mN m */
    int direction;           /* d_j, +1 or -1 */
    double counts_per_rev;   /* encoder increments per joint revolution (output side) */
    double offset_counts;    /* increment count at theta_j = 0 */
    double velocity_lsb_rpm; /* motor rpm per unit of the velocity objects 0x606C / 0x2C01 */
} hilp_drive;

typedef struct {
    ffd_params body;
    hilp_drive drive[3];
    unsigned effects;          /* HILP_* bits; a cleared bit switches the effect off */
    double current_lag_s;      /* first-order current (torque) loop time constant */
    double torque_limit_Nm;    /* drive torque limit, joint side, symmetric */
    double coulomb_Nm;         /* harmonic-drive Coulomb friction, joint side */
    double viscous_Nm_s;       /* viscous friction, N m per rad/s */
    double friction_vel_rad_s; /* Coulomb term smoothed by tanh over this rate (> 0) */
    int encoder_step_counts;   /* effective encoder resolution, increments (>= 1) */
    double tilt_force_N;       /* constant force on the chaser CoM from the table tilt */
    double tilt_direction_rad; /* its direction in the inertial frame */
    double substep_s;          /* longest RK4 sub-step */
    double drag_N_s_m[4];      /* air-bearing drag (mismatch.h): linear, chaser and links 1..3; 0 = none */
    double drag_N_m_s[4];      /* rotational */
} hilp_config;

typedef struct {
    double q[6];        /* eq. (1) */
    double qd[6];       /* eq. (2) */
    double tau[3];      /* torque the current loops deliver now, joint side, N m */
    double tau_cmd[3];  /* commanded joint torque after the limit, N m */
    double t;           /* nominal time since hilp_init, s */
    long syncs;         /* hilp_sync calls */
    long substeps;      /* RK4 sub-steps taken */
    double inertia_min; /* smallest effective joint inertia 1/max_j (M^-1)_jj at init, kg m^2 */
    unsigned blocked;   /* bit j: joint j mechanically blocked (drill), set by the user */
    /* The CiA 301 SYNC counter (hilp_bus_rx): a SYNC whose counter byte says k periods have passed
     * advances the plant by k periods; k > 1 is a jump (k - 1 periods the firmware skipped), k = 0
     * a repeat (the plant does not move). Without the byte every SYNC is one period. */
    long sync_periods; /* periods advanced on SYNCs */
    long sync_jumps;   /* SYNCs whose counter skipped values */
    long sync_skipped; /* periods skipped in those jumps */
    long sync_repeats; /* SYNCs that repeated the previous counter value */
} hilp_state;

/* The documented defaults (see above). */
void hilp_config_default(hilp_config *c);
/* FFD_OK if the configuration is physical (positive ratios, counts, limits, times; direction +-1). */
ffd_status hilp_config_check(const hilp_config *c);
/* State at rest at q0, no torque. FFD_BAD_ARG for a bad config, FFD_SINGULAR/NONFINITE from M(q0). */
ffd_status hilp_init(hilp_state *s, const hilp_config *c, const double q0[6]);

/* Joint torque (N m) a drive target torque (per mille of 0x6076) stands for, before the limit. */
double hilp_torque_of_target(const hilp_config *c, int joint, int target_permille);
/* The inverse, rounded and saturated to int16, as the firmware encodes it (docs/can.md section 4). */
int hilp_target_of_torque(const hilp_config *c, int joint, double tau_Nm);
/* Encoder readings of joint (0..2) for the current state. */
void hilp_measure(const hilp_state *s, const hilp_config *c, int joint, int32_t *position, int16_t *velocity);
/* The same velocity with 32 bits (0x606C; saturated to +-2^31 - 1 instead of +-32767). */
int32_t hilp_velocity32(const hilp_state *s, const hilp_config *c, int joint);
/* Advances by h seconds with the joint torque commands tau_Nm (joint side, before the limit). */
ffd_status hilp_step(hilp_state *s, const hilp_config *c, const double tau_Nm[3], double h);

/* One SYNC of all three drives: joint j's command is target_permille[j] if enabled[j] (drive in
 * Operation enabled), else 0; the encoders are sampled (position, velocity: the TPDO contents of
 * this SYNC), then the plant advances by the nominal period h. On error the state is unchanged
 * and the readings are still those of the current state. */
ffd_status hilp_sync(hilp_state *s, const hilp_config *c, const int16_t target_permille[3], const int enabled[3],
                     double h, int32_t position[3], int16_t velocity[3]);

/* --- CiA 301/402 drive emulation on the bus (drive.c, od.c, sdo.c), drives/README.md ---
 * Three simulated drives as pure state machines: the rig hands them every frame the firmware sent,
 * in bus order, with the nominal time, and sends what they return. Each drive has an object
 * dictionary (od.c; described by drives/ovf-drive.eds, loadable from an EDS/DCF), an SDO server
 * (sdo.c: expedited and segmented, CiA 301 abort codes), 4 RPDOs and 4 TPDOs mapped through
 * 0x1600../0x1A00.., heartbeat producer 0x1017 and consumer 0x1016, EMCY, and the CiA 402 power
 * state machine on the drive's own clock: it runs whenever time passes (every hilp_bus_rx call, SYNC
 * or not) and in every NMT state; the controlword comes from an RPDO (operational) or an SDO write
 * (also pre-operational). Transitions 3 and 4 take the switch-on / enable + brake delays
 * (0x2100-0x2102); power-on spends 0x2104 ms in Not ready to switch on; quick stop follows 0x605A;
 * a fault reset succeeds only when the fault's cause is gone; NMT Reset communication restores the
 * communication objects and keeps the CiA 402 state. On a SYNC each drive applies its synchronous
 * RPDOs, samples its encoder, sends its synchronous TPDOs, and then the plant advances (by the
 * periods the SYNC counter says, see hilp_state), so one hilp_bus_rx call per SYNC does a whole
 * control cycle of the plant side. */
enum { HILP_NMT_BOOTUP = 0, HILP_NMT_STOPPED = 4, HILP_NMT_OPERATIONAL = 5, HILP_NMT_PRE_OPERATIONAL = 127 };

typedef enum {
    HILP_NOT_READY = 0,
    HILP_SWITCH_ON_DISABLED = 1,
    HILP_READY_TO_SWITCH_ON = 2,
    HILP_SWITCHED_ON = 3,
    HILP_OPERATION_ENABLED = 4,
    HILP_QUICK_STOP_ACTIVE = 5,
    HILP_FAULT_REACTION = 6,
    HILP_FAULT = 7
} hilp_cia402;

/* Fault injection / drills (hilp_drive_emu.inject bits). */
enum {
    HILP_INJ_NO_HEARTBEAT = 1,  /* NMT error control silent: no heartbeat, no boot-up message */
    HILP_INJ_NO_TPDO = 2,       /* the drive stops sending TPDOs */
    HILP_INJ_ENCODER_STUCK = 4, /* position and velocity freeze at their last values */
    HILP_INJ_REFUSE_ENABLE = 8, /* the drive ignores Shutdown / Switch on / Enable operation
                                   (e.g. its enable input is open): stays where it is */
    HILP_INJ_FAULT = 16         /* a persisting device fault (over current): Fault, and a fault
                                   reset fails while the bit is set */
};

/* Active causes of a drive's fault (hilp_drive_emu.fault_cause): a reset succeeds when none is. */
enum { HILP_CAUSE_HEARTBEAT = 1, HILP_CAUSE_INJECTED = 2 };

/* Byte for byte the layout of Linux's struct can_frame (16 bytes, data at offset 8), so a raw
 * AF_CAN socket reads into / writes from an array of these directly (recv_into a cffi buffer).
 * Frames with the EFF/RTR/ERR flag bits set in id match no COB-id and are ignored. */
typedef struct {
    uint32_t id; /* 11-bit COB-id (can_id) */
    uint8_t dlc; /* len */
    uint8_t pad;
    uint8_t res0;
    uint8_t len8_dlc;
    uint8_t data[8];
} hilp_frame;

enum { HILP_OD_SIZE = 160, HILP_SDO_BUF = 64 };

typedef struct {
    int node_id;                   /* 1..127 (switches or LSS: not an object) */
    int64_t od[HILP_OD_SIZE];      /* object values, slot = hilp_od_slot(index, sub) */
    int64_t od_init[HILP_OD_SIZE]; /* values at power-on / reset: built-in defaults or a DCF */
    int nmt;                       /* HILP_NMT_* */
    hilp_cia402 state;
    int booted;
    double clock;        /* the drive's own time: nominal time it has run up to, s */
    double ready_at;     /* end of the power-on initialisation (Not ready to switch on) */
    hilp_cia402 pending; /* transition under way (its delay), or == state */
    double pending_at;   /* when it completes */
    uint16_t cw_prev;    /* controlword of the previous evaluation (fault reset edge) */
    double torque_Nm;    /* joint torque command now (before the drive's limit) */
    int master_hb_seen;
    double last_master_hb;
    double last_hb_sent;
    double qs_started;
    double qs_torque_Nm;
    unsigned fault_cause;       /* HILP_CAUSE_* still present */
    unsigned inject;            /* HILP_INJ_* */
    uint16_t emcy_inject_code;  /* code used by hilp_bus_fault / HILP_INJ_FAULT (0x2310 over current) */
    int32_t last_position;      /* encoder sample of the last SYNC (0x6064) */
    int32_t last_velocity;      /* its velocity (0x606C; 0x2C01 is it saturated to 16 bits) */
    uint8_t rpdo_latched[4][8]; /* synchronous RPDO data waiting for the next SYNC */
    int rpdo_latched_len[4];    /* -1: none */
    int tpdo_syncs[4];          /* SYNCs since the last transmission (types 1..240) */
    uint8_t tpdo_last[4][8];    /* data of the last transmission (types 0, 254, 255: on change) */
    int tpdo_last_len[4];       /* -1: none yet */
    int sdo_mode;               /* 0 idle, 1 segmented download, 2 segmented upload */
    int sdo_slot;
    int sdo_toggle;
    int sdo_size;
    int sdo_done;
    double sdo_last; /* time of the last segment (server timeout) */
    uint8_t sdo_buf[HILP_SDO_BUF];
    int sync_counter; /* last SYNC counter value seen, -1 none */
    long emcy_sent;
    long tpdo_sent;
    long sdo_aborts; /* abort frames the server sent */
} hilp_drive_emu;

typedef struct {
    hilp_drive_emu drive[3];
    double now; /* nominal time of the last call, s */
    long syncs;
    long frames_in;
    long frames_ignored; /* not for any drive (other ids, wrong DLC SYNC...) */
    long out_overflow;   /* frames that did not fit into out */
} hilp_bus;

/* Drives of nodes 1, 2, 3 with the built-in object dictionary (= drives/ovf-drive.eds), powered off. */
void hilp_bus_default(hilp_bus *b);
/* Factory state of one drive with node id node (1..127): built-in defaults, powered off. */
void hilp_drive_init(hilp_drive_emu *d, int node_id);
/* Slot of object index:sub in hilp_drive_emu.od, -1 if the drive has no such object. */
int hilp_od_slot(uint16_t index, uint8_t sub);
/* Value of index:sub now (also the objects computed from the plant: statusword, position...); 0 if
 * there is no such object. */
int64_t hilp_od_get(const hilp_bus *b, const hilp_state *s, const hilp_config *c, int joint, uint16_t index,
                    uint8_t sub);
/* Commissions index:sub = value (as a DCF would: power-on and current value), range-checked as an
 * SDO download; returns 0 or the CiA 301 SDO abort code that a download would get. */
uint32_t hilp_drive_configure(hilp_drive_emu *d, uint16_t index, uint8_t sub, int64_t value);
/* Loads an EDS or DCF text (CiA 306 INI: [1017], [1016sub1], ParameterValue over DefaultValue,
 * $NODEID+...) into d's power-on and current values. Objects the drive lacks, data types or access
 * types other than the drive's, and (complete != 0) drive objects the file lacks are errors: -1
 * with a one-line message in err; else the number of values loaded. */
int hilp_drive_load_dcf(hilp_drive_emu *d, const char *text, int complete, char *err, size_t err_cap);
/* Describes slot i (0.. while it returns 1): index, sub, CiA 301 data type, access ("ro", "rw",
 * "const"), PDO mappable, built-in default (plus the node id if node_relative; text for a
 * VISIBLE_STRING), the object's and the entry's names. */
int hilp_od_describe(int i, uint16_t *index, uint8_t *sub, uint16_t *data_type, const char **access, int *pdo_mappable,
                     int64_t *default_value, int *node_relative, const char **text, const char **object_name,
                     const char **name);

/* Power on at nominal time now: each drive sends its boot-up message (0x700 + n, 0x00), enters
 * pre-operational and Not ready to switch on, and reaches Switch on disabled by itself after its
 * initialisation time (0x2104). Returns the number of frames written to out. */
int hilp_bus_power_on(hilp_bus *b, double now, hilp_frame *out, int max_out);
/* Processes the frames in[0..n_in) received at nominal time now (NMT, SDO, RPDOs, the firmware's
 * heartbeat, SYNC) after the drives' clocks have run up to now; on each SYNC also advances the
 * plant s (see above). Writes the drives' frames (TPDOs, SDO responses, heartbeats, EMCY, boot-up)
 * to out and returns how many (frames beyond max_out are dropped and counted in out_overflow; 32 is
 * always enough for one SYNC). *status gets the first non-OK status of the plant (left at its last
 * good state then). */
int hilp_bus_rx(hilp_bus *b, hilp_state *s, const hilp_config *c, const hilp_frame *in, int n_in, double now,
                double period, hilp_frame *out, int max_out, ffd_status *status);
/* 1 if f is a SYNC for the drives (their 0x1005, DLC 0 or 1 with the counter). */
int hilp_bus_is_sync(const hilp_bus *b, const hilp_frame *f);
/* Injects a transient drive fault in joint j (0..2): EMCY with emcy_inject_code, Fault reaction,
 * Fault; the cause is gone at once, so a fault reset clears it. */
int hilp_bus_fault(hilp_bus *b, int joint, hilp_frame *out, int max_out);
/* Statusword (0x6041) the drive of joint j shows: the state's bits 0-3, 5, 6; 4 voltage enabled;
 * 9 remote; 11 internal limit active (torque limited); 12 the drive follows the target (Operation
 * enabled in cyclic synchronous torque mode). c may be NULL (bit 11 then 0). */
uint16_t hilp_statusword(const hilp_bus *b, const hilp_config *c, int joint);
/* Name of a CiA 402 state as CiA 402 spells it, lower case ("operation enabled"); "?" if unknown. */
const char *hilp_state_name(hilp_cia402 st);

/* --- SocketCAN pump (canio.c): the whole plant side of one cycle in one call, no Python per frame ---
 * fd is a bound raw AF_CAN socket (or any socket carrying struct can_frame sized datagrams).
 * Waits up to timeout_ms for frames from the firmware and collects them until a SYNC is among
 * them (or the time is up), hands them to hilp_bus_rx at nominal time now, and sends what the
 * drives answer. Each frame, in either direction, is lost with probability loss (a xorshift
 * generator on *rng, seed it non-zero). Returns 1 if a SYNC was processed, 0 on timeout (time
 * still passed for heartbeats), -1 on a socket error (errno set). *status as hilp_bus_rx. */
int hilp_bus_pump(int fd, hilp_bus *b, hilp_state *s, const hilp_config *c, double now, double period, int timeout_ms,
                  double loss, uint64_t *rng, ffd_status *status);
/* cffi:end */

#endif /* HILP_PLANT_H */
