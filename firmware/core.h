/* core.h - the firmware's control core: one cycle as a pure function of (state, inputs) -> (state, outputs), no I/O. */
#ifndef FW_CORE_H
#define FW_CORE_H

#include <stdint.h>

#include "boot.h"
#include "canopen.h"
#include "cia402_master.h"
#include "config.h"
#include "control.h"
#include "dcf.h"
#include "emcy_consumer.h"
#include "ffd.h"
#include "hb_consumer.h"
#include "mailbox.h"
#include "nmt_master.h"
#include "sdo_client.h"
#include "vision.h"

enum { FW_CHECK_MODE = 0, FW_CHECK_RATED_TORQUE = 1, FW_CHECK_DONE = 2 };
enum { FW_IN_MAX_FRAMES = 64, FW_IN_MAX_DGRAMS = 8, FW_OUT_MAX_FRAMES = 24, FW_DGRAM_CAP = 80 };

struct fw_dgram {
    uint32_t len;
    uint8_t data[FW_DGRAM_CAP];
};

/* Everything the hardware seam gathered for one tick. */
struct fw_in {
    uint64_t now_ns; /* nominal time of this tick (dilation removed) */
    uint32_t n_frames;
    struct fw_can_frame frames[FW_IN_MAX_FRAMES];
    uint32_t n_dgrams;
    struct fw_dgram dgrams[FW_IN_MAX_DGRAMS];
    uint32_t overruns;  /* ticks missed before this one (0: on time) */
    uint32_t late_us;   /* nominal wake-up lateness of this tick */
    uint32_t tx_failed; /* frames the socket refused in the previous cycle */
    int signal;         /* SIGTERM/SIGINT received */
    enum fw_cmd cmd;    /* command from the mailbox, FW_CMD_NONE if none */
    uint32_t cmd_seq;
    const uint8_t *traj; /* validated trajectory image (NULL: none) */
    uint32_t traj_count;
};

/* One telemetry record per cycle of a run (docs/firmware.md, "Telemetry"). */
struct fw_telemetry {
    uint64_t cycle;
    double t_s; /* nominal time since the run's start command */
    uint32_t run_id;
    uint32_t state;
    uint32_t sample_index;
    double ref[3];  /* r_g,ref, psi_g,ref */
    double pose[3]; /* measured / propagated gripper pose */
    uint32_t vision_age_ms;
    double chaser[3];     /* chaser pose estimate */
    double theta[3];      /* measured joint angles */
    double dtheta[3];     /* measured joint rates */
    double theta_set[3];  /* integrated eq. (23) set-points */
    double dtheta_cmd[3]; /* eq. (23) joint rates */
    double torque_Nm[3];  /* PID outputs sent */
    double cond_jd;
    uint32_t faults;
    uint64_t overruns;
};

struct fw_out {
    uint32_t n_frames;
    struct fw_can_frame frames[FW_OUT_MAX_FRAMES];
    int rec_valid; /* rec holds this cycle's telemetry */
    struct fw_telemetry rec;
    int run_started; /* a new run began this cycle (rec.run_id) */
    int run_ended;   /* the current run's log is complete after rec */
    int exit_now;    /* SHUTDOWN finished: motors safe, the daemon may exit */
    int traj_locked; /* 1 while a trajectory may not be replaced */
};

/* The master's view of one drive: CiA 301 NMT slave, heartbeat and EMCY consumer, CiA 402 process data. */
struct fw_drive {
    struct co_nmt_slave nmt;
    struct co_hb_consumer hb;
    struct co_emcy_consumer emcy;
    struct cia402_drive cia;
    struct co_sdo_client sdo; /* the checks before enable (docs/can.md section 7) */
    uint8_t sdo_buf[4];
    int check;       /* next object to check before enable, FW_CHECK_DONE when passed */
    int check_tries; /* transfers of that check that timed out (a lost frame is not a failure) */
    int check_again; /* the timed-out check's request goes out next cycle, after its abort */
    int sdo_tx_due;  /* sdo_tx goes out with this cycle's frames */
    struct fw_can_frame sdo_tx;
    struct co_boot_plan plan; /* the boot-up's steps (boot.h): identity, configuration, read-back */
    struct co_boot boot;
    int boot_tx_due; /* boot_tx goes out with this cycle's frames */
    struct fw_can_frame boot_tx;
};

struct fw_core {
    const struct fw_config *cfg;
    ffd_params params;
    double dt;           /* s, 1 / rate_hz */
    uint32_t step_ticks; /* periods since the previous executed tick: 1 + missed ticks */
    double step_dt;      /* s, step_ticks * dt: integration step of this cycle */
    uint64_t period_ns;
    enum fw_state state;
    uint64_t cycle;
    uint64_t state_since_ns;
    struct fw_drive drive[FW_NJ];
    /* faults */
    uint32_t faults, first_fault, fault_node, fault_code;
    uint32_t fault_object, fault_expected, fault_abort; /* a boot-up / SDO fault: index << 8 | sub, ... */
    uint64_t fault_cycle;
    uint32_t reset_phase;
    /* commands */
    uint32_t cmd_seq_done;
    int32_t cmd_result;
    /* vision */
    struct fw_vision_rx vision_rx; /* stream ordering and resynchronisation (vision.h) */
    uint32_t vision_bad;
    fw_estimator est;
    double encoder_vision_err[2]; /* m, rad: |FK(vision chaser, encoders) - vision gripper| at the last fix */
    /* measurements */
    double theta[3], dtheta[3];
    /* run */
    const uint8_t *traj;
    uint32_t traj_count;
    uint32_t sample;
    uint32_t run_id;
    int run_active;
    uint32_t log_tail;
    uint64_t run_start_ns;
    uint32_t hold_left;
    double ref[3], err[3], cond;
    double theta_set[3], dtheta_cmd[3], torque[3];
    double settle_integral[3]; /* m s, m s, rad s: Cartesian error integral while HOLDING (fw_settle_step) */
    fw_pid pid[FW_NJ];
    uint32_t sat_cycles[FW_NJ];
    /* timing */
    uint64_t overruns;
    uint32_t overrun_streak;
    uint32_t max_late_us;
    struct co_hb_producer master_hb;
    uint32_t shutdown_cycles_done;
    uint8_t sync_counter; /* last SYNC counter sent (0: none yet, or no counter) */
    uint64_t now_ns;      /* nominal time of the last step */
    int run_new;          /* a run was started in this step */
};

/* Set up for start-up (state BOOT). 0, or -1 if cfg fails fw_config_check. */
int fw_core_init(struct fw_core *c, const struct fw_config *cfg, const ffd_params *p);
/* Drive joint is configured at boot-up from dcf (dcf.h; parsed by the daemon at start-up): checked
 * against the firmware's PDO layout and heartbeat settings (co_boot_check_dcf). 0, or -1 with err. */
int fw_core_set_dcf(struct fw_core *c, int joint, const struct co_dcf *dcf, char *err, size_t cap);
/* Run ids continue after last_run_id (the newest run log of a previous daemon). */
void fw_core_continue_runs(struct fw_core *c, uint32_t last_run_id);
/* One control cycle. No allocation, no I/O, no blocking. */
void fw_core_step(struct fw_core *c, const struct fw_in *in, struct fw_out *out);
/* Last-resort frames when the loop itself fails (e.g. the clock): quick stop with zero torque
 * to every drive, then NMT enter pre-operational. Fills out->frames only. */
void fw_core_emergency_frames(const struct fw_core *c, struct fw_out *out);
/* Status snapshot for the mailbox. */
void fw_core_status(const struct fw_core *c, const traj_header *traj, struct fw_status *s);

#endif /* FW_CORE_H */
