/* core.c - one firmware cycle: CANopen/vision input handling, fault detection and latching, state machine, eq. (23) + PID. */
#include "core.h"

#include <math.h>
#include <string.h>

#include "traj.h"
#include "vision.h"

static const uint64_t ms_ns = 1000000ull;

int fw_core_init(struct fw_core *c, const struct fw_config *cfg, const ffd_params *p)
{
    if (fw_config_check(cfg, NULL, 0) != 0 || ffd_params_check(p) != FFD_OK) return -1;
    memset(c, 0, sizeof *c);
    c->cfg = cfg;
    c->params = *p;
    c->dt = 1.0 / (double)cfg->rate_hz;
    c->period_ns = 1000000000ull / cfg->rate_hz;
    c->state = FW_STATE_BOOT;
    for (int j = 0; j < FW_NJ; j++) {
        struct fw_drive *d = &c->drive[j];
        cia402_drive_init(&d->cia);
        d->nmt.start_due = 1;
        const struct fw_joint_config *jc = &cfg->joint[j];
        if (co_boot_plan_build(&d->plan, cfg, j, NULL, NULL, 0) != 0) return -1;
        co_boot_restart(&d->boot, (uint8_t)jc->node_id, cfg->nmt_reset_communication, 0);
        c->pid[j] = (fw_pid){jc->kp_Nm_per_rad,   jc->ki_Nm_per_rad_s, jc->kd_Nm_s_per_rad,
                             jc->integral_max_Nm, jc->torque_max_Nm,   0.0};
    }
    return 0;
}

int fw_core_set_dcf(struct fw_core *c, int joint, const struct co_dcf *dcf, char *err, size_t cap)
{
    if (joint < 0 || joint >= FW_NJ) return -1;
    struct fw_drive *d = &c->drive[joint];
    if (co_boot_check_dcf(dcf, c->cfg, joint, err, cap) != 0 ||
        co_boot_plan_build(&d->plan, c->cfg, joint, dcf, err, cap) != 0)
        return -1;
    co_boot_restart(&d->boot, (uint8_t)c->cfg->joint[joint].node_id, c->cfg->nmt_reset_communication, 0);
    return 0;
}

void fw_core_continue_runs(struct fw_core *c, uint32_t last_run_id)
{
    c->run_id = last_run_id;
}

static int is_active(enum fw_state s)
{
    return s == FW_STATE_ENABLING || s == FW_STATE_RUNNING || s == FW_STATE_HOLDING;
}

static void set_state(struct fw_core *c, enum fw_state s, uint64_t now)
{
    c->state = s;
    c->state_since_ns = now;
}

/* Latch a fault: the reaction (quick stop, zero torque) is applied by the
 * output stage of this same cycle. */
static void latch_detail(struct fw_core *c, uint32_t bit, uint32_t node, uint32_t code, uint32_t object,
                         uint32_t expected, uint32_t abort, uint64_t now)
{
    if (!(c->faults & bit) && c->first_fault == 0) {
        c->first_fault = bit;
        c->fault_node = node;
        c->fault_code = code;
        c->fault_object = object;
        c->fault_expected = expected;
        c->fault_abort = abort;
        c->fault_cycle = c->cycle;
    }
    c->faults |= bit;
    c->reset_phase = 0;
    if (c->state != FW_STATE_SHUTDOWN && c->state != FW_STATE_FAULT) {
        if (c->run_active) c->log_tail = 250;
        set_state(c, FW_STATE_FAULT, now);
    }
}

static void latch(struct fw_core *c, uint32_t bit, uint32_t node, uint32_t code, uint64_t now)
{
    latch_detail(c, bit, node, code, 0, 0, 0, now);
}

/* Drive j's boot-up (boot.h) reported ev: a failure latches its fault with the object, the expected
 * and the actual value (or the SDO abort code); the end lets NMT Start go out. */
static void boot_event(struct fw_core *c, int j, enum co_boot_event ev, uint64_t now)
{
    struct fw_drive *d = &c->drive[j];
    if (ev == CO_BOOT_FINISHED) {
        d->nmt.start_due = 1;
        return;
    }
    if (ev != CO_BOOT_FAILED_NOW) return;
    const struct co_boot *b = &d->boot;
    uint32_t bit = b->failure == CO_BOOT_F_NO_BOOTUP  ? FW_FAULT_HEARTBEAT
                   : b->failure == CO_BOOT_F_IDENTITY ? FW_FAULT_IDENTITY
                                                      : FW_FAULT_DRIVE_CONFIG;
    uint32_t object = b->failure == CO_BOOT_F_NO_BOOTUP ? 0 : (uint32_t)b->fail_index << 8 | b->fail_sub;
    latch_detail(c, bit, c->cfg->joint[j].node_id, b->fail_abort ? b->fail_abort : b->fail_actual, object,
                 b->fail_expected, b->fail_abort, now);
}

/* Before enable, per drive by SDO (docs/can.md section 7): the mode 0x6061 is cyclic synchronous
 * torque, and the rated torque 0x6076 that the torque scaling uses is the configured one. */
static const uint64_t sdo_timeout_ns = CO_BOOT_SDO_TIMEOUT_MS * 1000000ull; /* as in the boot-up */

static void check_request(struct fw_core *c, int j, uint64_t now)
{
    struct fw_drive *d = &c->drive[j];
    uint16_t index = d->check == FW_CHECK_MODE ? 0x6061 : 0x6076;
    d->sdo_tx_due = co_sdo_upload(&d->sdo, (uint8_t)c->cfg->joint[j].node_id, index, 0, d->sdo_buf, sizeof d->sdo_buf,
                                  sdo_timeout_ns, now, &d->sdo_tx) == 0;
}

static void begin_checks(struct fw_core *c, uint64_t now)
{
    for (int j = 0; j < FW_NJ; j++) {
        memset(&c->drive[j].sdo, 0, sizeof c->drive[j].sdo); /* a stale transfer's answer is ignored */
        c->drive[j].check = FW_CHECK_MODE;
        c->drive[j].check_tries = 0;
        c->drive[j].check_again = 0;
        check_request(c, j, now);
    }
}

static int checks_passed(const struct fw_core *c)
{
    for (int j = 0; j < FW_NJ; j++)
        if (c->drive[j].check != FW_CHECK_DONE) return 0;
    return 1;
}

/* An SDO transfer of drive j ended (r): the value checked, or the abort latched with its code. */
static void check_result(struct fw_core *c, int j, enum co_sdo_result r, uint64_t now)
{
    struct fw_drive *d = &c->drive[j];
    const struct fw_joint_config *jc = &c->cfg->joint[j];
    uint32_t bit = d->check == FW_CHECK_MODE ? FW_FAULT_DRIVE_MODE : FW_FAULT_DRIVE_CONFIG;
    if (r == CO_SDO_ABORTED) {
        latch(c, bit, jc->node_id, d->sdo.abort_code, now);
        return;
    }
    const uint8_t *b = d->sdo_buf;
    if (d->check == FW_CHECK_MODE) { /* INTEGER8 */
        if (co_sdo_uploaded(&d->sdo) != 1 || (int8_t)b[0] != CIA402_MODE_CST) {
            latch(c, bit, jc->node_id, (uint32_t)(int8_t)b[0], now);
            return;
        }
    } else { /* UNSIGNED32, mN m */
        uint32_t v = (uint32_t)b[0] | (uint32_t)b[1] << 8 | (uint32_t)b[2] << 16 | (uint32_t)b[3] << 24;
        if (co_sdo_uploaded(&d->sdo) != 4 || v != (uint32_t)lround(jc->rated_torque_mNm)) {
            latch(c, bit, jc->node_id, v, now);
            return;
        }
    }
    d->check++;
    d->check_tries = 0;
    if (d->check != FW_CHECK_DONE) check_request(c, j, now);
}

static void check_frame(struct fw_core *c, int j, const struct fw_can_frame *f, uint64_t now)
{
    struct fw_drive *d = &c->drive[j];
    int have_tx = 0;
    enum co_sdo_result r = co_sdo_rx(&d->sdo, f, now, &d->sdo_tx, &have_tx);
    d->sdo_tx_due |= have_tx;
    if (r != CO_SDO_BUSY && c->state == FW_STATE_ENABLING) check_result(c, j, r, now);
}

/* ENABLING: no answer within the SDO timeout aborts the transfer; it is tried CO_BOOT_SDO_TRIES times,
 * as in the boot-up (the abort goes out this cycle, the request again the next), then latched. */
static void check_timeouts(struct fw_core *c, uint64_t now)
{
    for (int j = 0; j < FW_NJ; j++) {
        struct fw_drive *d = &c->drive[j];
        int have_tx = 0;
        if (d->check == FW_CHECK_DONE) continue;
        if (d->check_again) {
            d->check_again = 0;
            check_request(c, j, now);
            continue;
        }
        enum co_sdo_result r = co_sdo_tick(&d->sdo, now, &d->sdo_tx, &have_tx);
        d->sdo_tx_due |= have_tx;
        if (r != CO_SDO_ABORTED) continue;
        if (++d->check_tries < CO_BOOT_SDO_TRIES)
            d->check_again = 1;
        else
            check_result(c, j, r, now);
    }
}

/* Drive j's TPDO, EMCY or heartbeat (docs/can.md sections 3, 8); -1 if the frame is none of them. */
static int drive_frame(struct fw_core *c, int j, const struct fw_can_frame *f, uint64_t now)
{
    const struct fw_joint_config *jc = &c->cfg->joint[j];
    struct fw_drive *d = &c->drive[j];
    for (int n = 0; n < CO_N_TPDO; n++)
        if (f->id == co_pdo_cob_id(jc, 1, n)) {
            (void)cia402_drive_rx_tpdo(&d->cia, n, f); /* a wrong length is ignored: missing TPDOs are supervised */
            return 0;
        }
    if (f->id == CO_EMCY_BASE + jc->node_id) {
        uint16_t code = co_emcy_consumer_rx(&d->emcy, f);
        if (code != 0) latch(c, FW_FAULT_EMCY, jc->node_id, code, now);
        return 0;
    }
    if (f->id == CO_SDO_RX_BASE + jc->node_id) {
        if (co_boot_done(&d->boot)) {
            check_frame(c, j, f, now);
        } else {
            int have_tx = 0;
            enum co_boot_event ev = co_boot_rx(&d->boot, &d->plan, f, now, &d->boot_tx, &have_tx);
            d->boot_tx_due |= have_tx;
            boot_event(c, j, ev, now);
        }
        return 0;
    }
    if (f->id == CO_HEARTBEAT_BASE + jc->node_id) {
        int st = co_hb_consumer_rx(&d->hb, f, now);
        if (st >= 0) co_boot_heartbeat(&d->boot, st, now); /* configured (again) before NMT Start */
        if (st >= 0 && st != CO_HB_OPERATIONAL) {          /* boot-up (drive reset), stopped or pre-operational */
            d->nmt.start_due = 1;
            if (c->state != FW_STATE_BOOT) latch(c, FW_FAULT_HEARTBEAT, jc->node_id, (uint32_t)st, now);
        }
        return 0;
    }
    return -1;
}

static void handle_frame(struct fw_core *c, const struct fw_can_frame *f, uint64_t now)
{
    if (f->flags & FW_CAN_ERROR) {
        int passive =
            (f->id & FW_CAN_ERR_CRTL) && (f->data[1] & (FW_CAN_ERR_CRTL_RX_PASSIVE | FW_CAN_ERR_CRTL_TX_PASSIVE));
        if ((f->id & FW_CAN_ERR_BUSOFF) || passive) latch(c, FW_FAULT_CAN_BUS, 0, f->id, now);
        return;
    }
    for (int j = 0; j < FW_NJ; j++)
        if (drive_frame(c, j, f, now) == 0) return;
}

/* Accept a vision datagram: valid and continuing the stream, or completing a
 * resynchronisation to a restarted one (docs/can.md section 9, vision.h). */
static int accept_vision(struct fw_core *c, const struct fw_dgram *g, struct fw_vision_sample *s, uint64_t now)
{
    if (fw_vision_parse(g->data, g->len, s) != FW_VISION_OK) return 0;
    return fw_vision_rx_offer(&c->vision_rx, s, now) != FW_VISION_REJECTED;
}

static int all_drives(const struct fw_core *c, enum cia402_state s)
{
    for (int j = 0; j < FW_NJ; j++)
        if (c->drive[j].cia.state != s) return 0;
    return 1;
}

/* The drive's quick stop is over per its quick stop option code 0x605A: it left Operation enabled
 * and either left Quick stop active (codes 1-3: ramp, then Switch on disabled by itself) or stands
 * still in it (codes 5-7: target reached, statusword bit 10). Only then may Disable voltage follow:
 * on some drives 0x0000 in Quick stop active releases the motor before the ramp has ended. */
static int quick_stop_over(const struct cia402_drive *d)
{
    if (d->state == CIA402_OPERATION_ENABLED) return 0;
    return d->state != CIA402_QUICK_STOP_ACTIVE || (d->tpdo.statusword & CIA402_SW_TARGET_REACHED);
}

static int all_quick_stops_over(const struct fw_core *c)
{
    for (int j = 0; j < FW_NJ; j++)
        if (!quick_stop_over(&c->drive[j].cia)) return 0;
    return 1;
}

/* Operation enabled and using the torque target (CST): only then does a torque command act. */
static int follows_torque(const struct cia402_drive *d)
{
    return d->state == CIA402_OPERATION_ENABLED && (d->tpdo.statusword & CIA402_SW_FOLLOWS_TARGET);
}

/* The first drive in Operation enabled that ignores the torque target (-1: none). */
static int drive_not_following(const struct fw_core *c)
{
    for (int j = 0; j < FW_NJ; j++)
        if (c->drive[j].cia.state == CIA402_OPERATION_ENABLED && !follows_torque(&c->drive[j].cia)) return j;
    return -1;
}

/* What a drive in Fault reports: its last EMCY error code (0x603F), else its statusword. */
static uint32_t drive_fault_code(const struct fw_drive *d)
{
    return d->emcy.code ? d->emcy.code : d->cia.tpdo.statusword;
}

static uint32_t vision_age_ms(const struct fw_core *c, uint64_t now)
{
    if (!c->vision_rx.have) return UINT32_MAX;
    uint64_t ns = now - c->vision_rx.rx_ns;
    if (ns <= UINT32_MAX) return (uint32_t)ns / (uint32_t)ms_ns; /* a 32-bit core divides this without a call */
    uint64_t age = ns / ms_ns;
    return age > UINT32_MAX ? UINT32_MAX : (uint32_t)age;
}

/* Reference pose and velocity at sample i (velocity by forward difference). */
static void reference(const struct fw_core *c, uint32_t i, int hold, double ref[3], double vel[3])
{
    ref[0] = traj_value(c->traj, i, TRAJ_COL_X);
    ref[1] = traj_value(c->traj, i, TRAJ_COL_Y);
    ref[2] = traj_value(c->traj, i, TRAJ_COL_PSI);
    vel[0] = vel[1] = vel[2] = 0.0;
    if (!hold && i + 1 < c->traj_count) {
        double rate = (double)c->cfg->rate_hz;
        vel[0] = (traj_value(c->traj, i + 1, TRAJ_COL_X) - ref[0]) * rate;
        vel[1] = (traj_value(c->traj, i + 1, TRAJ_COL_Y) - ref[1]) * rate;
        vel[2] = ffd_wrap_angle(traj_value(c->traj, i + 1, TRAJ_COL_PSI) - ref[2]) * rate;
    }
}

static void start_command(struct fw_core *c, const struct fw_in *in)
{
    const struct fw_config *cfg = c->cfg;
    if (c->faults) {
        c->cmd_result = FW_CMD_E_FAULTS;
        return;
    }
    if (c->state != FW_STATE_IDLE || c->reset_phase) {
        c->cmd_result = FW_CMD_E_STATE;
        return;
    }
    if (!in->traj || in->traj_count < 2) {
        c->cmd_result = FW_CMD_E_NO_TRAJ;
        return;
    }
    if (!c->vision_rx.have || vision_age_ms(c, in->now_ns) > cfg->vision_stale_ms || !c->est.have_fix) {
        c->cmd_result = FW_CMD_E_VISION;
        return;
    }
    c->traj = in->traj;
    c->traj_count = in->traj_count;
    double ref[3], vel[3];
    reference(c, 0, 1, ref, vel);
    double ex = ref[0] - c->est.gripper[0], ey = ref[1] - c->est.gripper[1];
    double ep = ffd_wrap_angle(ref[2] - c->est.gripper[2]);
    if (!(hypot(ex, ey) <= cfg->start_pos_max_m && fabs(ep) <= cfg->start_psi_max_rad)) {
        c->cmd_result = FW_CMD_E_START_POSE;
        return;
    }
    c->cmd_result = FW_CMD_OK;
    c->run_id++;
    c->run_active = 1;
    c->run_new = 1;
    c->log_tail = 0;
    c->run_start_ns = in->now_ns;
    c->sample = 0;
    begin_checks(c, in->now_ns);
    set_state(c, FW_STATE_ENABLING, in->now_ns);
}

static void handle_command(struct fw_core *c, const struct fw_in *in)
{
    if (in->cmd == FW_CMD_NONE || in->cmd_seq == c->cmd_seq_done) return;
    c->cmd_seq_done = in->cmd_seq;
    switch (in->cmd) {
    case FW_CMD_START:
        start_command(c, in);
        break;
    case FW_CMD_STOP:
        c->cmd_result = FW_CMD_OK;
        if (is_active(c->state)) set_state(c, FW_STATE_STOPPING, in->now_ns);
        break;
    case FW_CMD_RESET_FAULTS:
        if (c->state == FW_STATE_FAULT || (c->state == FW_STATE_BOOT && c->faults)) {
            c->faults = c->first_fault = c->fault_node = c->fault_code = 0;
            c->fault_object = c->fault_expected = c->fault_abort = 0;
            c->fault_cycle = 0;
            c->reset_phase = 1;
            c->log_tail = 0;
            int booted = 1;
            for (int j = 0; j < FW_NJ; j++) { /* a failed boot-up starts again */
                struct fw_drive *d = &c->drive[j];
                if (d->boot.phase == CO_BOOT_FAILED)
                    co_boot_restart(&d->boot, (uint8_t)c->cfg->joint[j].node_id, c->cfg->nmt_reset_communication,
                                    in->now_ns);
                if (!co_boot_done(&d->boot)) booted = 0;
            }
            set_state(c, booted ? FW_STATE_IDLE : FW_STATE_BOOT, in->now_ns);
            c->cmd_result = FW_CMD_OK;
        } else if (c->state == FW_STATE_IDLE) {
            /* Nothing latched, but a drive may still be in Fault (e.g. it faulted while the
             * firmware was down): the edge is sent anyway (docs/can.md section 7). */
            c->reset_phase = 1;
            c->cmd_result = FW_CMD_OK;
        } else {
            c->cmd_result = c->faults ? FW_CMD_E_STATE : FW_CMD_OK;
        }
        break;
    case FW_CMD_NONE:
        break;
    default:
        c->cmd_result = FW_CMD_E_UNKNOWN;
        break;
    }
}

static void begin_running(struct fw_core *c, uint64_t now)
{
    for (int j = 0; j < FW_NJ; j++) {
        c->theta_set[j] = c->theta[j];
        c->settle_integral[j] = 0.0;
        c->pid[j].integral = 0.0;
        c->sat_cycles[j] = 0;
        c->dtheta_cmd[j] = 0.0;
    }
    c->sample = 0;
    set_state(c, FW_STATE_RUNNING, now);
}

/* Eq. (23) -> integrated set-points -> PID (section 3.5), and the checks that go with it. zm: the
 * zero-momentum context of (chaser estimate, theta) if the estimator prepared it this cycle, else NULL. */
static void track(struct fw_core *c, int hold, const ffd_zero_momentum *zm, uint64_t now)
{
    const struct fw_config *cfg = c->cfg;
    double vel[3];
    reference(c, c->sample, hold, c->ref, vel);
    ffd_zero_momentum here;
    if (!zm) {
        double q[6];
        ffd_q_from_pose(c->est.chaser, c->theta, q);
        ffd_status ps = ffd_zero_momentum_prepare(&c->params, q, &here);
        if (ps != FFD_OK) {
            c->cond = 0.0;
            latch(c, ps == FFD_SINGULAR ? FW_FAULT_SINGULAR : FW_FAULT_NONFINITE, 0, ps == FFD_SINGULAR ? 0 : 1, now);
            return;
        }
        zm = &here;
    }
    if (hold && cfg->hold_integral) {
        /* Settling on the held final reference: the integral on the Cartesian error takes the
         * place of the (zero) reference velocity; its correction stays below 5 mm/s, 0.5 deg/s. */
        static const double settle_max[3] = {0.005, 0.005, 0.0087};
        double e[3] = {c->ref[0] - c->est.gripper[0], c->ref[1] - c->est.gripper[1],
                       ffd_wrap_angle(c->ref[2] - c->est.gripper[2])};
        fw_settle_step(c->settle_integral, e, cfg->gc_per_s, c->step_dt, settle_max, vel);
    }
    /* The drift the joints do not cause (fw_estimator): the joints take it out of their velocity. */
    int ff = hold || cfg->feedforward;
    for (int i = 0; i < 3; i++)
        vel[i] = (ff ? vel[i] : 0.0) - c->est.drift[i];
    ffd_status s = fw_control_law_at(zm, c->est.gripper, c->ref, vel, cfg->gc_per_s, 1, cfg->jd_cond_max, c->dtheta_cmd,
                                     &c->cond, c->err);
    if (s == FFD_SINGULAR) {
        latch(c, FW_FAULT_SINGULAR, 0, (uint32_t)fmin(c->cond, 4e9), now);
        return;
    }
    if (s != FFD_OK) {
        latch(c, FW_FAULT_NONFINITE, 0, 1, now);
        return;
    }
    if (hypot(c->err[0], c->err[1]) > cfg->tracking_pos_max_m || fabs(c->err[2]) > cfg->tracking_psi_max_rad) {
        latch(c, FW_FAULT_TRACKING, 0, 0, now);
        return;
    }
    int sat_j[FW_NJ] = {0};
    double damp[FW_NJ] = {0.0, 0.0, 0.0};
    for (int j = 0; j < FW_NJ; j++) {
        const struct fw_joint_config *jc = &cfg->joint[j];
        double w = c->dtheta_cmd[j];
        if (w > jc->rate_cmd_max_rad_s) w = jc->rate_cmd_max_rad_s;
        if (w < -jc->rate_cmd_max_rad_s) w = -jc->rate_cmd_max_rad_s;
        c->dtheta_cmd[j] = w;
        c->theta_set[j] += w * c->step_dt;
        double e = c->theta_set[j] - c->theta[j];
        if (fabs(e) > jc->track_max_rad) {
            latch(c, FW_FAULT_TRACKING, jc->node_id, (uint32_t)(j + 1), now);
            return;
        }
        int sat = 0;
        /* Damping from the zero-momentum joint inertia of this configuration. */
        c->pid[j].kd =
            fw_joint_damping(jc->kp_Nm_per_rad, jc->kd_Nm_s_per_rad, zm->joint_inertia[4 * j], FW_JOINT_ZETA_MIN);
        c->torque[j] = fw_pid_step(&c->pid[j], e, w - c->dtheta[j], c->step_dt, &sat);
        if (!isfinite(c->torque[j])) {
            latch(c, FW_FAULT_NONFINITE, jc->node_id, 2, now);
            return;
        }
        sat_j[j] = sat;
        damp[j] = c->pid[j].kd * (w - c->dtheta[j]);
    }
    if (cfg->joint_decoupling) {
        double u[3] = {c->torque[0], c->torque[1], c->torque[2]}, tmax[3];
        for (int j = 0; j < FW_NJ; j++)
            tmax[j] = cfg->joint[j].torque_max_Nm;
        unsigned clipped = fw_joint_decouple(zm->joint_inertia, u, damp, tmax, c->torque);
        for (int j = 0; j < FW_NJ; j++)
            sat_j[j] |= (int)((clipped >> j) & 1u);
    }
    for (int j = 0; j < FW_NJ; j++) {
        c->sat_cycles[j] = sat_j[j] ? c->sat_cycles[j] + 1 : 0;
        if (c->sat_cycles[j] > cfg->torque_saturation_max_cycles) {
            latch(c, FW_FAULT_TORQUE, cfg->joint[j].node_id, (uint32_t)(j + 1), now);
            return;
        }
    }
}

static void emit(struct fw_out *out, const struct fw_can_frame *f)
{
    if (out->n_frames < FW_OUT_MAX_FRAMES) out->frames[out->n_frames++] = *f;
}

/* Controlword of RPDO1 for drive j in the current state (docs/can.md section 7). */
static struct co_rpdo rpdo_of(const struct fw_core *c, int j)
{
    struct co_rpdo r = {CIA402_CW_DISABLE_VOLTAGE, 0, CIA402_MODE_CST};
    switch (c->state) {
    case FW_STATE_BOOT:
    case FW_STATE_IDLE:
        /* The cycles before sent 0x0002 (bit 7 low): 0x0080 here is the rising edge. */
        if (c->reset_phase == 1) r.controlword = CIA402_CW_FAULT_RESET;
        break;
    case FW_STATE_ENABLING: /* Disable voltage until the checks by SDO have passed */
        if (checks_passed(c)) r.controlword = cia402_enable_controlword(c->drive[j].cia.state);
        break;
    case FW_STATE_RUNNING:
    case FW_STATE_HOLDING:
        r.controlword = CIA402_CW_ENABLE_OPERATION;
        r.target_torque_pm = co_torque_to_pm(&c->cfg->joint[j], c->torque[j]);
        break;
    case FW_STATE_STOPPING:
    case FW_STATE_FAULT:
        r.controlword = CIA402_CW_QUICK_STOP;
        break;
    case FW_STATE_SHUTDOWN:
        r.controlword = c->shutdown_cycles_done == UINT32_MAX ? CIA402_CW_DISABLE_VOLTAGE : CIA402_CW_QUICK_STOP;
        break;
    }
    return r;
}

/* Stage 0. Timing: overrun counting, fault on a streak (the loop cannot keep its period). After
 * missed ticks the integration step and the trajectory index advance by the elapsed periods, so
 * the reference stays on time. */
static void stage_timing(struct fw_core *c, const struct fw_in *in)
{
    c->step_ticks = 1u + (in->overruns < 1000u ? in->overruns : 1000u);
    c->step_dt = c->dt * (double)c->step_ticks;
    c->overruns += in->overruns;
    c->overrun_streak = in->overruns ? c->overrun_streak + 1 : 0;
    if (in->late_us > c->max_late_us) c->max_late_us = in->late_us;
    if (c->overrun_streak > c->cfg->overrun_max_consecutive)
        latch(c, FW_FAULT_OVERRUN, 0, c->overrun_streak, in->now_ns);
    if (in->tx_failed) latch(c, FW_FAULT_CAN_TX, 0, in->tx_failed, in->now_ns);
}

/* Stages 1-3. CAN input, drive supervision (TPDO freshness, heartbeat consumer), joint
 * measurements (docs/can.md section 5). */
static void stage_drives(struct fw_core *c, const struct fw_in *in)
{
    const struct fw_config *cfg = c->cfg;
    uint64_t now = in->now_ns;
    for (uint32_t i = 0; i < in->n_frames && i < FW_IN_MAX_FRAMES; i++)
        handle_frame(c, &in->frames[i], now);
    for (int j = 0; j < FW_NJ; j++) { /* boot-up: one SDO transfer at a time per drive, none once done */
        struct fw_drive *d = &c->drive[j];
        if (co_boot_done(&d->boot) || d->boot.phase == CO_BOOT_FAILED) continue;
        int have_tx = 0;
        enum co_boot_event ev =
            co_boot_poll(&d->boot, &d->plan, now, (uint64_t)cfg->boot_timeout_ms * ms_ns, &d->boot_tx, &have_tx);
        d->boot_tx_due |= have_tx;
        boot_event(c, j, ev, now);
    }
    for (int j = 0; j < FW_NJ; j++) {
        struct fw_drive *d = &c->drive[j];
        uint32_t node = cfg->joint[j].node_id;
        cia402_drive_end_tick(&d->cia);
        if (c->state == FW_STATE_BOOT) continue;
        if (d->cia.tpdo_missed > cfg->tpdo_max_missed_cycles) latch(c, FW_FAULT_TPDO, node, d->cia.tpdo_missed, now);
        if (co_hb_consumer_expired(&d->hb, now, (uint64_t)cfg->heartbeat_timeout_ms * ms_ns))
            latch(c, FW_FAULT_HEARTBEAT, node, 0xFFFF, now);
    }
    for (int j = 0; j < FW_NJ; j++) {
        c->theta[j] = co_joint_angle_rad(&cfg->joint[j], c->drive[j].cia.tpdo.position);
        c->dtheta[j] = co_joint_rate_rad_s(&cfg->joint[j], c->drive[j].cia.tpdo.velocity);
    }
}

/* Stage 4. Vision: the newest acceptable datagram becomes a fix, otherwise propagate. Returns 1
 * when *zm holds the zero-momentum context of the new estimate (for the control law). */
static int stage_vision(struct fw_core *c, const struct fw_in *in, ffd_zero_momentum *zm)
{
    const struct fw_config *cfg = c->cfg;
    uint64_t now = in->now_ns;
    struct fw_vision_sample vs, best;
    int got = 0;
    for (uint32_t i = 0; i < in->n_dgrams && i < FW_IN_MAX_DGRAMS; i++) {
        if (accept_vision(c, &in->dgrams[i], &vs, now)) {
            best = vs;
            got = 1;
        } else {
            c->vision_bad++;
        }
    }
    ffd_status es = FFD_OK;
    int have_zm = 0;
    /* The drift observer learns while the arm is powered only: before, the encoders may not be
     * read yet (a jump from 0 is no drift) and the chaser is held; off, the drift is 0. */
    c->est.drift_tau_s = is_active(c->state) ? cfg->drift_observer_s : 0.0;
    if (!(c->est.drift_tau_s > 0.0)) c->est.drift[0] = c->est.drift[1] = c->est.drift[2] = 0.0;
    if (got) {
        /* The drift observer's innovation is against the estimate of this cycle; its context moves
         * to the seen pose (one M(q) per cycle). */
        int propagated = c->est.have_fix && c->est.drift_tau_s > 0.0;
        if (propagated) es = fw_estimator_propagate(&c->est, &c->params, c->theta, c->dtheta, c->step_dt, zm);
        /* Only a powered arm runs eq. (23) this cycle: the context is for it, not for an idle one. */
        if (es == FFD_OK)
            es = fw_estimator_fix(&c->est, &c->params, best.gripper, best.chaser, c->theta,
                                  is_active(c->state) ? zm : NULL, propagated);
        have_zm = es == FFD_OK && is_active(c->state);
    } else if (c->est.have_fix) {
        es = fw_estimator_propagate(&c->est, &c->params, c->theta, c->dtheta, c->step_dt, zm);
        have_zm = es == FFD_OK;
    }
    if (es != FFD_OK && is_active(c->state)) latch(c, FW_FAULT_NONFINITE, 0, 3, now);
    /* Encoders against vision: at a fix, the forward kinematics of the encoders from the seen
     * chaser pose (eqs. 7-8) must land on the seen gripper. A stuck or slipped encoder has no
     * other check of its own: eq. (23) tracks the vision pose, so the arm would stray unseen. */
    if (got && es == FFD_OK) {
        const double *g = c->est.gripper_fix, *fk = c->est.fk_fix;
        c->encoder_vision_err[0] = hypot(g[0] - fk[0], g[1] - fk[1]);
        c->encoder_vision_err[1] = fabs(ffd_wrap_angle(g[2] - fk[2]));
        if (is_active(c->state) && (c->encoder_vision_err[0] > cfg->encoder_vision_max_m ||
                                    c->encoder_vision_err[1] > cfg->encoder_vision_max_rad))
            latch(c, FW_FAULT_ENCODER, 0, (uint32_t)fmin(c->encoder_vision_err[0] * 1e6, 4e9), now);
    }
    return have_zm;
}

/* Stage 5. Commands and signals. */
static void stage_commands(struct fw_core *c, const struct fw_in *in)
{
    handle_command(c, in);
    if (in->signal && c->state != FW_STATE_SHUTDOWN) {
        latch(c, FW_FAULT_SIGNAL, 0, 0, in->now_ns);
        if (c->run_active) c->log_tail = 250;
        set_state(c, FW_STATE_SHUTDOWN, in->now_ns);
    }
}

/* Stage 6. Limits while the drives are (being) powered. */
static void stage_limits(struct fw_core *c, uint64_t now)
{
    const struct fw_config *cfg = c->cfg;
    if (c->state == FW_STATE_IDLE && !c->reset_phase) {
        /* A drive in Fault blocks a start: latched with its node and error code. */
        for (int j = 0; j < FW_NJ; j++) {
            enum cia402_state s = c->drive[j].cia.state;
            if (s == CIA402_FAULT || s == CIA402_FAULT_REACTION_ACTIVE)
                latch(c, FW_FAULT_DRIVE, cfg->joint[j].node_id, drive_fault_code(&c->drive[j]), now);
        }
    }
    if (!is_active(c->state)) return;
    for (int j = 0; j < FW_NJ; j++) {
        const struct fw_joint_config *jc = &cfg->joint[j];
        if (!(c->theta[j] >= jc->min_rad && c->theta[j] <= jc->max_rad))
            latch(c, FW_FAULT_JOINT_POSITION, jc->node_id, (uint32_t)(j + 1), now);
        if (!(fabs(c->dtheta[j]) <= jc->rate_max_rad_s))
            latch(c, FW_FAULT_JOINT_VELOCITY, jc->node_id, (uint32_t)(j + 1), now);
        enum cia402_state s = c->drive[j].cia.state;
        int tracking = c->state == FW_STATE_RUNNING || c->state == FW_STATE_HOLDING;
        if (s == CIA402_FAULT || s == CIA402_FAULT_REACTION_ACTIVE || (tracking && s != CIA402_OPERATION_ENABLED))
            latch(c, FW_FAULT_DRIVE, jc->node_id, drive_fault_code(&c->drive[j]), now);
        else if (tracking && !follows_torque(&c->drive[j].cia))
            latch(c, FW_FAULT_DRIVE_MODE, jc->node_id, c->drive[j].cia.tpdo.statusword, now);
    }
    if (vision_age_ms(c, now) > cfg->vision_timeout_ms) latch(c, FW_FAULT_VISION, 0, vision_age_ms(c, now), now);
}

/* BOOT: every drive operational (heartbeat) with a first TPDO, else a fault after boot_timeout_ms. */
static void boot_step(struct fw_core *c, uint64_t now)
{
    int hb_ok = 1, ready = 1, configuring = -1;
    for (int j = 0; j < FW_NJ; j++) {
        if (!co_hb_consumer_operational(&c->drive[j].hb)) hb_ok = 0;
        if (!c->drive[j].cia.tpdo_seen) ready = 0;
        if (!co_boot_done(&c->drive[j].boot) && configuring < 0) configuring = j;
    }
    if (c->faults) return;
    if (ready && hb_ok && configuring < 0)
        set_state(c, FW_STATE_IDLE, now);
    else if (now - c->state_since_ns > (uint64_t)c->cfg->boot_timeout_ms * ms_ns) {
        if (configuring >= 0) /* its boot-up still under way (code: the step it is at) */
            latch(c, FW_FAULT_DRIVE_CONFIG, c->cfg->joint[configuring].node_id, c->drive[configuring].boot.step, now);
        else
            latch(c, hb_ok ? FW_FAULT_TPDO : FW_FAULT_HEARTBEAT, 0, 0, now);
    }
}

/* SHUTDOWN: quick stop for at least shutdown_cycles cycles and until every drive's quick stop is over
 * (or stop_timeout_ms). */
static void shutdown_step(struct fw_core *c, uint64_t now)
{
    if (c->shutdown_cycles_done == UINT32_MAX) return;
    int timed_out = now - c->state_since_ns > (uint64_t)c->cfg->stop_timeout_ms * ms_ns;
    if (c->shutdown_cycles_done >= c->cfg->shutdown_cycles && (all_quick_stops_over(c) || timed_out))
        c->shutdown_cycles_done = UINT32_MAX; /* this cycle: Disable voltage + NMT Reset communication */
    else
        c->shutdown_cycles_done++; /* this cycle: quick stop number shutdown_cycles_done */
}

/* Stage 7. State machine (docs/firmware.md, "States"). */
static void stage_states(struct fw_core *c, const ffd_zero_momentum *zm, uint64_t now, struct fw_out *out)
{
    const struct fw_config *cfg = c->cfg;
    for (int j = 0; j < FW_NJ; j++)
        c->torque[j] = 0.0;
    switch (c->state) {
    case FW_STATE_BOOT:
        boot_step(c, now);
        break;
    case FW_STATE_IDLE:
        break;
    case FW_STATE_ENABLING:
        check_timeouts(c, now);
        if (c->state != FW_STATE_ENABLING) break;
        if (checks_passed(c) && all_drives(c, CIA402_OPERATION_ENABLED) && drive_not_following(c) < 0) {
            begin_running(c, now);
            track(c, 0, zm, now);
        } else if (now - c->state_since_ns > (uint64_t)cfg->enable_timeout_ms * ms_ns) {
            int j = drive_not_following(c); /* enabled, but in another mode than CST */
            if (j >= 0)
                latch(c, FW_FAULT_DRIVE_MODE, cfg->joint[j].node_id, c->drive[j].cia.tpdo.statusword, now);
            else
                latch(c, FW_FAULT_ENABLE_TIMEOUT, 0, 0, now);
        }
        break;
    case FW_STATE_RUNNING:
        track(c, 0, zm, now);
        if (c->state == FW_STATE_RUNNING && (c->sample += c->step_ticks) >= c->traj_count) {
            c->sample = c->traj_count - 1;
            c->hold_left = (uint32_t)lround(cfg->hold_after_end_s * (double)cfg->rate_hz);
            set_state(c, FW_STATE_HOLDING, now);
        }
        break;
    case FW_STATE_HOLDING:
        track(c, 1, zm, now);
        if (c->state == FW_STATE_HOLDING) {
            if (c->hold_left <= c->step_ticks)
                set_state(c, FW_STATE_STOPPING, now);
            else
                c->hold_left -= c->step_ticks;
        }
        break;
    case FW_STATE_STOPPING:
        if (all_quick_stops_over(c))
            set_state(c, FW_STATE_IDLE, now);
        else if (now - c->state_since_ns > (uint64_t)cfg->stop_timeout_ms * ms_ns)
            latch(c, FW_FAULT_DRIVE, 0, 0, now);
        break;
    case FW_STATE_FAULT:
        if (c->log_tail && --c->log_tail == 0) out->run_ended = 1;
        break;
    case FW_STATE_SHUTDOWN:
        shutdown_step(c, now);
        break;
    }
    if (c->state != FW_STATE_RUNNING && c->state != FW_STATE_HOLDING)
        for (int j = 0; j < FW_NJ; j++)
            c->torque[j] = 0.0;
    if (c->run_active && c->state == FW_STATE_IDLE) out->run_ended = 1; /* normal end, stop, or reset */
}

/* Stage 8. Outputs: the fault reaction of anything latched above is in these frames. NMT Start for
 * drives that need it (at most every 500 ms), RPDO1 per drive, SYNC, the master heartbeat; at the
 * end of SHUTDOWN NMT Reset communication. */
static void stage_outputs(struct fw_core *c, uint64_t now, struct fw_out *out)
{
    const struct fw_config *cfg = c->cfg;
    struct fw_can_frame f;
    for (int j = 0; j < FW_NJ; j++) { /* NMT Reset communication, then the boot-up's SDO requests */
        if (!c->drive[j].boot_tx_due) continue;
        emit(out, &c->drive[j].boot_tx);
        c->drive[j].boot_tx_due = 0;
    }
    for (int j = 0; j < FW_NJ && c->state != FW_STATE_SHUTDOWN; j++) {
        struct fw_drive *d = &c->drive[j];
        if (!co_boot_done(&d->boot)) continue; /* configured first, then started */
        if (co_nmt_start_due(&d->nmt, co_hb_consumer_operational(&d->hb), now, 500 * ms_ns)) {
            co_nmt(CO_NMT_START, (uint8_t)cfg->joint[j].node_id, &f);
            emit(out, &f);
        }
    }
    for (int j = 0; j < FW_NJ; j++) {
        if (!c->drive[j].sdo_tx_due) continue;
        emit(out, &c->drive[j].sdo_tx);
        c->drive[j].sdo_tx_due = 0;
    }
    for (int j = 0; j < FW_NJ; j++) {
        struct co_rpdo r = rpdo_of(c, j);
        co_pack_rpdo(cfg->joint[j].rpdo_cob_id, &r, &f);
        emit(out, &f);
    }
    /* The counter counts control periods: after missed ticks it advances by the periods elapsed,
     * as if those SYNCs had been lost on the bus, so a consumer can keep time by it. */
    c->sync_counter = co_sync_counter_next(c->sync_counter, c->step_ticks, cfg->sync_counter_overflow);
    co_sync(cfg->sync_cob_id, c->sync_counter, &f);
    emit(out, &f);
    if (co_hb_producer_due(&c->master_hb, now, (uint64_t)cfg->master_heartbeat_ms * ms_ns)) {
        co_heartbeat((uint8_t)cfg->master_node_id, CO_HB_OPERATIONAL, &f);
        emit(out, &f);
    }
    if (c->state == FW_STATE_SHUTDOWN && c->shutdown_cycles_done == UINT32_MAX) {
        for (int j = 0; j < FW_NJ; j++) {
            /* Reset communication, not Enter pre-operational: the drive's heartbeat consumer
             * (0x1016) restarts and waits for a first heartbeat, so the master's silence after
             * exit is no heartbeat event and the drive stays restartable (docs/can.md section 6). */
            co_nmt(CO_NMT_RESET_COMMUNICATION, (uint8_t)cfg->joint[j].node_id, &f);
            emit(out, &f);
        }
        out->exit_now = 1;
        if (c->run_active) out->run_ended = 1;
    }
    if (c->reset_phase) c->reset_phase = c->reset_phase >= 3 ? 0 : c->reset_phase + 1;
}

/* Stage 9. Telemetry record of the run (docs/firmware.md, "Telemetry"). */
static void stage_telemetry(struct fw_core *c, uint64_t now, struct fw_out *out)
{
    if (c->run_active) {
        struct fw_telemetry *r = &out->rec;
        out->rec_valid = 1;
        out->run_started = c->run_new;
        c->run_new = 0;
        r->cycle = c->cycle;
        r->t_s = (double)(now - c->run_start_ns) * 1e-9;
        r->run_id = c->run_id;
        r->state = c->state;
        r->sample_index = c->sample;
        memcpy(r->ref, c->ref, sizeof r->ref);
        memcpy(r->pose, c->est.gripper, sizeof r->pose);
        r->vision_age_ms = vision_age_ms(c, now);
        memcpy(r->chaser, c->est.chaser, sizeof r->chaser);
        memcpy(r->theta, c->theta, sizeof r->theta);
        memcpy(r->dtheta, c->dtheta, sizeof r->dtheta);
        memcpy(r->theta_set, c->theta_set, sizeof r->theta_set);
        memcpy(r->dtheta_cmd, c->dtheta_cmd, sizeof r->dtheta_cmd);
        memcpy(r->torque_Nm, c->torque, sizeof r->torque_Nm);
        r->cond_jd = c->cond;
        r->faults = c->faults;
        r->overruns = c->overruns;
        if (out->run_ended) c->run_active = 0;
    }
    out->traj_locked = c->state == FW_STATE_ENABLING || c->state == FW_STATE_RUNNING || c->state == FW_STATE_HOLDING ||
                       c->state == FW_STATE_STOPPING;
}

void fw_core_step(struct fw_core *c, const struct fw_in *in, struct fw_out *out)
{
    out->n_frames = 0;
    out->rec_valid = out->run_started = out->run_ended = out->exit_now = 0;
    c->cycle++;
    if (c->cycle == 1) c->state_since_ns = in->now_ns;
    ffd_zero_momentum zm; /* one M(q) per cycle: the estimator's, reused by eq. (23) */
    stage_timing(c, in);
    stage_drives(c, in);
    int have_zm = stage_vision(c, in, &zm);
    stage_commands(c, in);
    stage_limits(c, in->now_ns);
    stage_states(c, have_zm ? &zm : NULL, in->now_ns, out);
    stage_outputs(c, in->now_ns, out);
    c->now_ns = in->now_ns;
    stage_telemetry(c, in->now_ns, out);
}

void fw_core_emergency_frames(const struct fw_core *c, struct fw_out *out)
{
    struct fw_can_frame f;
    out->n_frames = 0;
    for (int j = 0; j < FW_NJ; j++) {
        struct co_rpdo r = {CIA402_CW_QUICK_STOP, 0, CIA402_MODE_CST};
        co_pack_rpdo(c->cfg->joint[j].rpdo_cob_id, &r, &f);
        emit(out, &f);
    }
    co_sync(c->cfg->sync_cob_id, co_sync_counter_next(c->sync_counter, 1, c->cfg->sync_counter_overflow), &f);
    emit(out, &f);
    for (int j = 0; j < FW_NJ; j++) {
        co_nmt(CO_NMT_PRE_OPERATIONAL, (uint8_t)c->cfg->joint[j].node_id, &f);
        emit(out, &f);
    }
}

void fw_core_status(const struct fw_core *c, const traj_header *traj, struct fw_status *s)
{
    memset(s, 0, sizeof *s);
    memcpy(s->version, FW_VERSION, sizeof FW_VERSION);
    s->state = (uint8_t)c->state;
    s->faults = c->faults;
    s->first_fault = c->first_fault;
    s->fault_node = c->fault_node;
    s->fault_code = c->fault_code;
    s->fault_object = c->fault_object;
    s->fault_expected = c->fault_expected;
    s->fault_abort = c->fault_abort;
    s->fault_cycle = c->fault_cycle;
    if (traj) {
        s->has_traj = 1;
        s->traj_id = traj_id(traj->hash);
        memcpy(s->traj_sha, traj->hash, sizeof s->traj_sha);
        s->traj_samples = traj->count;
        s->traj_rate_hz = traj->rate_hz;
    }
    s->rate_hz = c->cfg->rate_hz;
    s->cycles = c->cycle;
    s->overruns = c->overruns;
    s->max_late_us = c->max_late_us;
    s->run_id = c->run_id;
    s->sample_index = c->sample;
    s->cmd_seq_done = c->cmd_seq_done;
    s->cmd_result = c->cmd_result;
    memcpy(s->tracking_error, c->err, sizeof s->tracking_error);
    s->vision_age_ms = vision_age_ms(c, c->now_ns);
    s->vision_bad = c->vision_bad;
}
