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
        c->drive[j].cia = CIA402_UNKNOWN;
        c->drive[j].nmt_due = 1;
        const struct fw_joint_config *jc = &cfg->joint[j];
        c->pid[j] = (fw_pid){jc->kp_Nm_per_rad, jc->ki_Nm_per_rad_s, jc->kd_Nm_s_per_rad, jc->integral_max_Nm,
                             jc->torque_max_Nm, 0.0};
    }
    return 0;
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
static void latch(struct fw_core *c, uint32_t bit, uint32_t node, uint32_t code, uint64_t now)
{
    if (!(c->faults & bit) && c->first_fault == 0) {
        c->first_fault = bit;
        c->fault_node = node;
        c->fault_code = code;
        c->fault_cycle = c->cycle;
    }
    c->faults |= bit;
    c->reset_phase = 0;
    if (c->state != FW_STATE_SHUTDOWN && c->state != FW_STATE_FAULT) {
        if (c->run_active) c->log_tail = 250;
        set_state(c, FW_STATE_FAULT, now);
    }
}

static int joint_of_node(const struct fw_config *cfg, uint32_t node)
{
    for (int j = 0; j < FW_NJ; j++)
        if (cfg->joint[j].node_id == node) return j;
    return -1;
}

static void handle_frame(struct fw_core *c, const struct fw_can_frame *f, uint64_t now)
{
    const struct fw_config *cfg = c->cfg;
    if (f->flags & FW_CAN_ERROR) {
        int passive = (f->id & FW_CAN_ERR_CRTL) &&
                      (f->data[1] & (FW_CAN_ERR_CRTL_RX_PASSIVE | FW_CAN_ERR_CRTL_TX_PASSIVE));
        if ((f->id & FW_CAN_ERR_BUSOFF) || passive) latch(c, FW_FAULT_CAN_BUS, 0, f->id, now);
        return;
    }
    for (int j = 0; j < FW_NJ; j++) {
        struct fw_drive *d = &c->drive[j];
        const struct fw_joint_config *jc = &cfg->joint[j];
        if (f->id == jc->tpdo_cob_id) {
            struct co_tpdo t;
            if (co_unpack_tpdo(f, &t) == 0) {
                d->tpdo = t;
                d->tpdo_seen = 1;
                d->tpdo_fresh = 1;
                d->cia = cia402_decode(t.statusword);
            }
            return;
        }
    }
    if (f->id > CO_EMCY_BASE && f->id <= CO_EMCY_BASE + 127) {
        int j = joint_of_node(cfg, f->id - CO_EMCY_BASE);
        if (j >= 0) {
            uint32_t code = f->len >= 3 ? (uint32_t)(f->data[0] | (f->data[1] << 8)) : 0xFFFFu;
            if (code != 0) latch(c, FW_FAULT_EMCY, cfg->joint[j].node_id, code, now);
        }
        return;
    }
    if (f->id > CO_HEARTBEAT_BASE && f->id <= CO_HEARTBEAT_BASE + 127 && f->len >= 1) {
        int j = joint_of_node(cfg, f->id - CO_HEARTBEAT_BASE);
        if (j < 0) return;
        struct fw_drive *d = &c->drive[j];
        uint8_t st = f->data[0] & 0x7F;
        d->hb_seen = 1;
        d->hb_state = st;
        d->last_hb_ns = now;
        if (st != CO_HB_OPERATIONAL) { /* boot-up (drive reset), stopped or pre-operational */
            d->nmt_due = 1;
            if (c->state != FW_STATE_BOOT) latch(c, FW_FAULT_HEARTBEAT, cfg->joint[j].node_id, st, now);
        }
    }
}

/* Accept a vision datagram: valid, newer sequence number and timestamp (docs/can.md section 9). */
static int accept_vision(struct fw_core *c, const struct fw_dgram *g, struct fw_vision_sample *s)
{
    if (fw_vision_parse(g->data, g->len, s) != FW_VISION_OK) return 0;
    if (c->vision_have && ((int32_t)(s->seq - c->vision_seq) <= 0 || s->timestamp_us <= c->vision_ts_us)) return 0;
    return 1;
}

static int all_drives(const struct fw_core *c, enum cia402_state s)
{
    for (int j = 0; j < FW_NJ; j++)
        if (c->drive[j].cia != s) return 0;
    return 1;
}

static int any_drive(const struct fw_core *c, enum cia402_state s)
{
    for (int j = 0; j < FW_NJ; j++)
        if (c->drive[j].cia == s) return 1;
    return 0;
}

static uint32_t vision_age_ms(const struct fw_core *c, uint64_t now)
{
    if (!c->vision_have) return UINT32_MAX;
    uint64_t age = (now - c->vision_rx_ns) / ms_ns;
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
        vel[2] = fw_wrap_angle(traj_value(c->traj, i + 1, TRAJ_COL_PSI) - ref[2]) * rate;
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
    if (!c->vision_have || vision_age_ms(c, in->now_ns) > cfg->vision_stale_ms || !c->est.have_fix) {
        c->cmd_result = FW_CMD_E_VISION;
        return;
    }
    c->traj = in->traj;
    c->traj_count = in->traj_count;
    double ref[3], vel[3];
    reference(c, 0, 1, ref, vel);
    double ex = ref[0] - c->est.gripper[0], ey = ref[1] - c->est.gripper[1];
    double ep = fw_wrap_angle(ref[2] - c->est.gripper[2]);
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
    set_state(c, FW_STATE_ENABLING, in->now_ns);
}

static void handle_command(struct fw_core *c, const struct fw_in *in)
{
    if (in->cmd == FW_CMD_NONE || in->cmd_seq == c->cmd_seq_done) return;
    c->cmd_seq_done = in->cmd_seq;
    switch (in->cmd) {
    case FW_CMD_START: start_command(c, in); break;
    case FW_CMD_STOP:
        c->cmd_result = FW_CMD_OK;
        if (is_active(c->state)) set_state(c, FW_STATE_STOPPING, in->now_ns);
        break;
    case FW_CMD_RESET_FAULTS:
        if (c->state == FW_STATE_FAULT || (c->state == FW_STATE_BOOT && c->faults)) {
            c->faults = c->first_fault = c->fault_node = c->fault_code = 0;
            c->fault_cycle = 0;
            c->reset_phase = 1;
            c->log_tail = 0;
            set_state(c, FW_STATE_IDLE, in->now_ns);
            c->cmd_result = FW_CMD_OK;
        } else {
            c->cmd_result = c->faults ? FW_CMD_E_STATE : FW_CMD_OK;
        }
        break;
    case FW_CMD_NONE: break;
    default: c->cmd_result = FW_CMD_E_UNKNOWN; break;
    }
}

static void begin_running(struct fw_core *c, uint64_t now)
{
    for (int j = 0; j < FW_NJ; j++) {
        c->theta_set[j] = c->theta[j];
        c->pid[j].integral = 0.0;
        c->sat_cycles[j] = 0;
        c->dtheta_cmd[j] = 0.0;
    }
    c->sample = 0;
    set_state(c, FW_STATE_RUNNING, now);
}

/* Eq. (23) -> integrated set-points -> PID (section 3.5), and the checks that go with it. */
static void track(struct fw_core *c, int hold, uint64_t now)
{
    const struct fw_config *cfg = c->cfg;
    double vel[3], q[6];
    reference(c, c->sample, hold, c->ref, vel);
    q[0] = c->est.chaser[0];
    q[1] = c->est.chaser[1];
    q[2] = c->est.chaser[2];
    q[3] = c->theta[0];
    q[4] = c->theta[1];
    q[5] = c->theta[2];
    ffd_status s = fw_control_law(&c->params, q, c->est.gripper, c->ref, vel, cfg->gc_per_s, cfg->feedforward,
                                  cfg->jd_cond_max, c->dtheta_cmd, &c->cond, c->err);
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
        c->torque[j] = fw_pid_step(&c->pid[j], e, w - c->dtheta[j], c->step_dt, &sat);
        if (!isfinite(c->torque[j])) {
            latch(c, FW_FAULT_NONFINITE, jc->node_id, 2, now);
            return;
        }
        c->sat_cycles[j] = sat ? c->sat_cycles[j] + 1 : 0;
        if (c->sat_cycles[j] > cfg->torque_saturation_max_cycles) {
            latch(c, FW_FAULT_TORQUE, jc->node_id, (uint32_t)(j + 1), now);
            return;
        }
    }
}

static void emit(struct fw_out *out, const struct fw_can_frame *f)
{
    if (out->n_frames < FW_OUT_MAX_FRAMES) out->frames[out->n_frames++] = *f;
}

static void outputs(struct fw_core *c, const struct fw_in *in, struct fw_out *out)
{
    const struct fw_config *cfg = c->cfg;
    uint64_t now = in->now_ns;
    struct fw_can_frame f;
    /* NMT start for drives that need it (boot-up seen or not yet operational), at most every 500 ms. */
    if (c->state != FW_STATE_SHUTDOWN) {
        for (int j = 0; j < FW_NJ; j++) {
            struct fw_drive *d = &c->drive[j];
            int want = d->nmt_due || !(d->hb_seen && d->hb_state == CO_HB_OPERATIONAL);
            if (want && (d->last_nmt_ns == 0 || d->nmt_due || now - d->last_nmt_ns >= 500 * ms_ns)) {
                co_nmt(CO_NMT_START, (uint8_t)cfg->joint[j].node_id, &f);
                emit(out, &f);
                d->last_nmt_ns = now ? now : 1;
                d->nmt_due = 0;
            }
        }
    }
    for (int j = 0; j < FW_NJ; j++) {
        struct co_rpdo r = {CIA402_CW_DISABLE_VOLTAGE, 0, CIA402_MODE_CST};
        switch (c->state) {
        case FW_STATE_BOOT:
        case FW_STATE_IDLE:
            /* The cycles before sent 0x0002 (bit 7 low): 0x0080 here is the rising edge. */
            if (c->reset_phase == 1) r.controlword = CIA402_CW_FAULT_RESET;
            break;
        case FW_STATE_ENABLING: r.controlword = cia402_enable_controlword(c->drive[j].cia); break;
        case FW_STATE_RUNNING:
        case FW_STATE_HOLDING:
            r.controlword = CIA402_CW_ENABLE_OPERATION;
            r.target_torque_pm = co_torque_to_pm(&cfg->joint[j], c->torque[j]);
            break;
        case FW_STATE_STOPPING:
        case FW_STATE_FAULT: r.controlword = CIA402_CW_QUICK_STOP; break;
        case FW_STATE_SHUTDOWN:
            r.controlword = c->shutdown_cycles_done == UINT32_MAX ? CIA402_CW_DISABLE_VOLTAGE : CIA402_CW_QUICK_STOP;
            break;
        }
        co_pack_rpdo(cfg->joint[j].rpdo_cob_id, &r, &f);
        emit(out, &f);
    }
    co_sync(cfg->sync_cob_id, &f);
    emit(out, &f);
    if (!c->master_hb_sent || now - c->last_master_hb_ns >= (uint64_t)cfg->master_heartbeat_ms * ms_ns) {
        co_heartbeat((uint8_t)cfg->master_node_id, CO_HB_OPERATIONAL, &f);
        emit(out, &f);
        c->last_master_hb_ns = now;
        c->master_hb_sent = 1;
    }
}

void fw_core_step(struct fw_core *c, const struct fw_in *in, struct fw_out *out)
{
    const struct fw_config *cfg = c->cfg;
    uint64_t now = in->now_ns;
    out->n_frames = 0;
    out->rec_valid = out->run_started = out->run_ended = out->exit_now = 0;
    c->cycle++;
    if (c->cycle == 1) c->state_since_ns = now;

    /* Timing: overrun counting, fault on a streak (the loop cannot keep its period). After missed
     * ticks the integration step and the trajectory index advance by the elapsed periods, so the
     * reference stays on time. */
    c->step_ticks = 1u + (in->overruns < 1000u ? in->overruns : 1000u);
    c->step_dt = c->dt * (double)c->step_ticks;
    c->overruns += in->overruns;
    c->overrun_streak = in->overruns ? c->overrun_streak + 1 : 0;
    if (in->late_us > c->max_late_us) c->max_late_us = in->late_us;
    if (c->overrun_streak > cfg->overrun_max_consecutive) latch(c, FW_FAULT_OVERRUN, 0, c->overrun_streak, now);
    if (in->tx_failed) latch(c, FW_FAULT_CAN_TX, 0, in->tx_failed, now);

    /* 1. CAN input */
    for (int j = 0; j < FW_NJ; j++) c->drive[j].tpdo_fresh = 0;
    for (uint32_t i = 0; i < in->n_frames && i < FW_IN_MAX_FRAMES; i++) handle_frame(c, &in->frames[i], now);

    /* 2. Drive supervision: TPDO freshness and heartbeat consumer. */
    for (int j = 0; j < FW_NJ; j++) {
        struct fw_drive *d = &c->drive[j];
        uint32_t node = cfg->joint[j].node_id;
        d->tpdo_missed = d->tpdo_fresh ? 0 : d->tpdo_missed + 1;
        if (c->state == FW_STATE_BOOT) continue;
        if (d->tpdo_missed > cfg->tpdo_max_missed_cycles) latch(c, FW_FAULT_TPDO, node, d->tpdo_missed, now);
        if (!d->hb_seen || now - d->last_hb_ns > (uint64_t)cfg->heartbeat_timeout_ms * ms_ns)
            latch(c, FW_FAULT_HEARTBEAT, node, 0xFFFF, now);
    }

    /* 3. Joint measurements (docs/can.md section 5). */
    for (int j = 0; j < FW_NJ; j++) {
        c->theta[j] = co_joint_angle_rad(&cfg->joint[j], c->drive[j].tpdo.position);
        c->dtheta[j] = co_joint_rate_rad_s(&cfg->joint[j], c->drive[j].tpdo.velocity);
    }

    /* 4. Vision: newest acceptable datagram becomes a fix, otherwise propagate. */
    struct fw_vision_sample vs, best;
    int got = 0;
    for (uint32_t i = 0; i < in->n_dgrams && i < FW_IN_MAX_DGRAMS; i++) {
        if (accept_vision(c, &in->dgrams[i], &vs)) {
            best = vs;
            got = 1;
            c->vision_have = 1;
            c->vision_seq = vs.seq;
            c->vision_ts_us = vs.timestamp_us;
            c->vision_rx_ns = now;
        } else {
            c->vision_bad++;
        }
    }
    ffd_status es = FFD_OK;
    if (got)
        es = fw_estimator_fix(&c->est, &c->params, best.gripper, best.chaser, c->theta);
    else if (c->est.have_fix)
        es = fw_estimator_propagate(&c->est, &c->params, c->theta, c->dtheta, c->step_dt);
    if (es != FFD_OK && is_active(c->state)) latch(c, FW_FAULT_NONFINITE, 0, 3, now);
    /* Encoders against vision: at a fix, the forward kinematics of the
     * encoders from the seen chaser pose (eqs. 7-8) must land on the seen
     * gripper. A stuck or slipped encoder has no other check of its own:
     * eq. (23) tracks the vision pose, so the arm would stray unseen. */
    if (got && es == FFD_OK) {
        c->encoder_vision_err[0] = hypot(c->est.gripper_fix[0] - c->est.fk_fix[0], c->est.gripper_fix[1] - c->est.fk_fix[1]);
        c->encoder_vision_err[1] = fabs(fw_wrap_angle(c->est.gripper_fix[2] - c->est.fk_fix[2]));
        if (is_active(c->state) &&
            (c->encoder_vision_err[0] > cfg->encoder_vision_max_m || c->encoder_vision_err[1] > cfg->encoder_vision_max_rad))
            latch(c, FW_FAULT_ENCODER, 0, (uint32_t)fmin(c->encoder_vision_err[0] * 1e6, 4e9), now);
    }

    /* 5. Commands and signals. */
    handle_command(c, in);
    if (in->signal && c->state != FW_STATE_SHUTDOWN) {
        latch(c, FW_FAULT_SIGNAL, 0, 0, now);
        if (c->run_active) c->log_tail = 250;
        set_state(c, FW_STATE_SHUTDOWN, now);
    }

    /* 6. Limits while the drives are (being) powered. */
    if (is_active(c->state)) {
        for (int j = 0; j < FW_NJ; j++) {
            const struct fw_joint_config *jc = &cfg->joint[j];
            if (!(c->theta[j] >= jc->min_rad && c->theta[j] <= jc->max_rad))
                latch(c, FW_FAULT_JOINT_POSITION, jc->node_id, (uint32_t)(j + 1), now);
            if (!(fabs(c->dtheta[j]) <= jc->rate_max_rad_s))
                latch(c, FW_FAULT_JOINT_VELOCITY, jc->node_id, (uint32_t)(j + 1), now);
            enum cia402_state s = c->drive[j].cia;
            if (s == CIA402_FAULT || s == CIA402_FAULT_REACTION_ACTIVE ||
                ((c->state == FW_STATE_RUNNING || c->state == FW_STATE_HOLDING) && s != CIA402_OPERATION_ENABLED))
                latch(c, FW_FAULT_DRIVE, jc->node_id, c->drive[j].tpdo.statusword, now);
        }
        if (vision_age_ms(c, now) > cfg->vision_timeout_ms) latch(c, FW_FAULT_VISION, 0, vision_age_ms(c, now), now);
    }

    /* 7. State machine. */
    for (int j = 0; j < FW_NJ; j++) c->torque[j] = 0.0;
    switch (c->state) {
    case FW_STATE_BOOT: {
        int ready = 1;
        for (int j = 0; j < FW_NJ; j++)
            if (!(c->drive[j].hb_seen && c->drive[j].hb_state == CO_HB_OPERATIONAL && c->drive[j].tpdo_seen))
                ready = 0;
        if (ready && !c->faults) {
            set_state(c, FW_STATE_IDLE, now);
        } else if (now - c->state_since_ns > (uint64_t)cfg->boot_timeout_ms * ms_ns && !c->faults) {
            int hb_ok = 1;
            for (int j = 0; j < FW_NJ; j++)
                if (!(c->drive[j].hb_seen && c->drive[j].hb_state == CO_HB_OPERATIONAL)) hb_ok = 0;
            latch(c, hb_ok ? FW_FAULT_TPDO : FW_FAULT_HEARTBEAT, 0, 0, now);
        }
        break;
    }
    case FW_STATE_IDLE: break;
    case FW_STATE_ENABLING:
        if (all_drives(c, CIA402_OPERATION_ENABLED)) {
            begin_running(c, now);
            track(c, 0, now);
        } else if (now - c->state_since_ns > (uint64_t)cfg->enable_timeout_ms * ms_ns) {
            latch(c, FW_FAULT_ENABLE_TIMEOUT, 0, 0, now);
        }
        break;
    case FW_STATE_RUNNING:
        track(c, 0, now);
        if (c->state == FW_STATE_RUNNING && (c->sample += c->step_ticks) >= c->traj_count) {
            c->sample = c->traj_count - 1;
            c->hold_left = (uint32_t)lround(cfg->hold_after_end_s * (double)cfg->rate_hz);
            set_state(c, FW_STATE_HOLDING, now);
        }
        break;
    case FW_STATE_HOLDING:
        track(c, 1, now);
        if (c->state == FW_STATE_HOLDING) {
            if (c->hold_left <= c->step_ticks) set_state(c, FW_STATE_STOPPING, now);
            else c->hold_left -= c->step_ticks;
        }
        break;
    case FW_STATE_STOPPING:
        if (!any_drive(c, CIA402_OPERATION_ENABLED)) {
            set_state(c, FW_STATE_IDLE, now);
        } else if (now - c->state_since_ns > (uint64_t)cfg->stop_timeout_ms * ms_ns) {
            latch(c, FW_FAULT_DRIVE, 0, 0, now);
        }
        break;
    case FW_STATE_FAULT:
        if (c->log_tail && --c->log_tail == 0) out->run_ended = 1;
        break;
    case FW_STATE_SHUTDOWN:
        if (c->shutdown_cycles_done != UINT32_MAX) {
            c->shutdown_cycles_done++;
            int safe = !any_drive(c, CIA402_OPERATION_ENABLED);
            int timed_out = now - c->state_since_ns > (uint64_t)cfg->stop_timeout_ms * ms_ns;
            if (c->shutdown_cycles_done >= cfg->shutdown_cycles && (safe || timed_out))
                c->shutdown_cycles_done = UINT32_MAX; /* next outputs: disable voltage + NMT pre-operational */
        }
        break;
    }
    if (c->state != FW_STATE_RUNNING && c->state != FW_STATE_HOLDING)
        for (int j = 0; j < FW_NJ; j++) c->torque[j] = 0.0;
    if (c->run_active && c->state == FW_STATE_IDLE) out->run_ended = 1; /* normal end, stop, or reset */

    /* 8. Outputs: the fault reaction of anything latched above is in these frames. */
    outputs(c, in, out);
    if (c->state == FW_STATE_SHUTDOWN && c->shutdown_cycles_done == UINT32_MAX) {
        struct fw_can_frame f;
        for (int j = 0; j < FW_NJ; j++) {
            co_nmt(CO_NMT_PRE_OPERATIONAL, (uint8_t)cfg->joint[j].node_id, &f);
            emit(out, &f);
        }
        out->exit_now = 1;
        if (c->run_active) out->run_ended = 1;
    }
    if (c->reset_phase) c->reset_phase = c->reset_phase >= 3 ? 0 : c->reset_phase + 1;
    c->now_ns = now;

    /* 9. Telemetry of the run. */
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
    out->traj_locked = c->state == FW_STATE_ENABLING || c->state == FW_STATE_RUNNING ||
                       c->state == FW_STATE_HOLDING || c->state == FW_STATE_STOPPING;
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
    co_sync(c->cfg->sync_cob_id, &f);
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
    s->state = c->state;
    s->faults = c->faults;
    s->first_fault = c->first_fault;
    s->fault_node = c->fault_node;
    s->fault_code = c->fault_code;
    s->fault_cycle = c->fault_cycle;
    if (traj) {
        s->traj_loaded = 1;
        s->traj_id = traj_id(traj->hash);
        memcpy(s->traj_hash, traj->hash, sizeof s->traj_hash);
        s->traj_count = traj->count;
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
