/* fw_sim.h - test rig for the control core: simulated CiA 402 drives on a free-floating plant (shared RK4) and a vision source. */
#ifndef FW_SIM_H
#define FW_SIM_H

/*
 * Closes the loop around fw_core_step without any bus: the drives follow
 * docs/can.md (NMT, heartbeat every 100 ms, TPDO after each SYNC, the CiA 402
 * transitions of the controlwords), the plant is the paper's free-floating
 * system integrated with ffd_rk4_step under the drives' torques, and the
 * vision source sends datagrams at 100 Hz with the true poses. Faults are
 * injected by flipping the flags in struct sim_drive / struct sim.
 */

#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "canopen.h"
#include "config.h"
#include "core.h"
#include "ffd.h"
#include "traj.h"
#include "vision.h"

#define SIM_DEG (3.14159265358979323846 / 180.0)

struct sim_drive {
    enum cia402_state st;
    int operational;        /* NMT */
    uint16_t last_cw;
    int16_t torque_pm;
    int hb_enabled;         /* 0: heartbeat stops */
    int tpdo_enabled;       /* 0: TPDO stops */
    int refuse_enable;      /* 1: stays in Switch on disabled */
    int blocked;            /* 1: joint mechanically blocked (rate forced to 0) */
    int stuck;              /* 1: encoder stuck: TPDO repeats the position/velocity of the moment it stuck */
    int32_t stuck_position;
    int16_t stuck_velocity;
    uint64_t last_hb_ns;
};

struct sim {
    struct fw_config cfg;
    ffd_params p;
    struct fw_core core;
    struct fw_in in;
    struct fw_out out;
    double q[6], qd[6];
    struct sim_drive d[FW_NJ];
    uint64_t tick;
    uint64_t period_ns;
    struct fw_can_frame pending[FW_IN_MAX_FRAMES];
    uint32_t npending;
    struct fw_can_frame inject[8]; /* extra frames for the next tick */
    uint32_t ninject;
    int vision_enabled;
    uint64_t vision_period_ns;
    uint64_t last_vision_ns;
    uint32_t vision_seq;
    double vision_gripper_offset[3];  /* added to the true gripper pose sent (inconsistent with the encoders) */
    double vision_scene_offset[2];    /* added to the gripper and chaser positions sent (consistent) */
    int inject_dgram_on;              /* 1: inject_dgram is added to every tick's datagrams */
    struct fw_dgram inject_dgram;
    enum fw_cmd cmd;
    uint32_t cmd_seq;
    uint8_t *traj;
    size_t traj_len;
    uint32_t traj_count;
    int signal;
    uint32_t tx_failed;
    uint32_t overruns;
};

static inline void sim_paper_q0(double q[6])
{
    q[0] = 0.2;
    q[1] = 0.7;
    q[2] = 0.0;
    q[3] = 80.50 * SIM_DEG;
    q[4] = -119.51 * SIM_DEG;
    q[5] = -51.00 * SIM_DEG;
}

/* Config already in s->cfg (defaults unless the test changed it). */
static inline int sim_init_cfg(struct sim *s)
{
    ffd_params_paper(&s->p);
    if (fw_core_init(&s->core, &s->cfg, &s->p) != 0) return -1;
    sim_paper_q0(s->q);
    memset(s->qd, 0, sizeof s->qd);
    for (int j = 0; j < FW_NJ; j++) {
        s->d[j] = (struct sim_drive){CIA402_SWITCH_ON_DISABLED, 0, 0, 0, 1, 1, 0, 0, 0, 0, 0, 0};
    }
    s->tick = 0;
    s->period_ns = 1000000000ull / s->cfg.rate_hz;
    s->npending = s->ninject = 0;
    s->vision_enabled = 1;
    s->vision_period_ns = 10000000ull;
    s->last_vision_ns = 0;
    s->vision_seq = 0;
    memset(s->vision_gripper_offset, 0, sizeof s->vision_gripper_offset);
    memset(s->vision_scene_offset, 0, sizeof s->vision_scene_offset);
    s->inject_dgram_on = 0;
    s->cmd = FW_CMD_NONE;
    s->cmd_seq = 0;
    s->traj = NULL;
    s->traj_len = 0;
    s->traj_count = 0;
    s->signal = 0;
    s->tx_failed = 0;
    s->overruns = 0;
    return 0;
}

static inline int sim_init(struct sim *s)
{
    memset(s, 0, sizeof *s);
    fw_config_defaults(&s->cfg);
    return sim_init_cfg(s);
}

static inline uint16_t sim_statusword(enum cia402_state st)
{
    switch (st) {
    case CIA402_NOT_READY: return 0x0000;
    case CIA402_SWITCH_ON_DISABLED: return 0x0040;
    case CIA402_READY_TO_SWITCH_ON: return 0x0021;
    case CIA402_SWITCHED_ON: return 0x0023;
    case CIA402_OPERATION_ENABLED: return 0x0027;
    case CIA402_QUICK_STOP_ACTIVE: return 0x0007;
    case CIA402_FAULT_REACTION_ACTIVE: return 0x000F;
    case CIA402_FAULT: return 0x0008;
    case CIA402_UNKNOWN: break;
    }
    return 0x0008;
}

/* CiA 402 device state machine for one received controlword (quick stop option code 2). */
static inline void sim_drive_cw(struct sim_drive *d, uint16_t cw)
{
    uint16_t prev = d->last_cw;
    d->last_cw = cw;
    if (d->st == CIA402_FAULT) {
        if ((cw & 0x80) && !(prev & 0x80)) d->st = CIA402_SWITCH_ON_DISABLED;
        return;
    }
    if (d->st == CIA402_QUICK_STOP_ACTIVE) { /* ramp done: option code 2 */
        d->st = CIA402_SWITCH_ON_DISABLED;
        return;
    }
    if (!(cw & 0x02)) { /* disable voltage */
        d->st = CIA402_SWITCH_ON_DISABLED;
        return;
    }
    if (!(cw & 0x04)) { /* quick stop */
        d->st = d->st == CIA402_OPERATION_ENABLED ? CIA402_QUICK_STOP_ACTIVE : CIA402_SWITCH_ON_DISABLED;
        return;
    }
    if (d->refuse_enable) return;
    switch (cw & 0x0F) {
    case 0x06: d->st = CIA402_READY_TO_SWITCH_ON; break;
    case 0x07:
        if (d->st == CIA402_READY_TO_SWITCH_ON || d->st == CIA402_OPERATION_ENABLED) d->st = CIA402_SWITCHED_ON;
        break;
    case 0x0F:
        if (d->st == CIA402_SWITCHED_ON) d->st = CIA402_OPERATION_ENABLED;
        else if (d->st == CIA402_READY_TO_SWITCH_ON) d->st = CIA402_SWITCHED_ON;
        break;
    default: break;
    }
}

static inline void sim_push(struct sim *s, const struct fw_can_frame *f)
{
    if (s->npending < FW_IN_MAX_FRAMES) s->pending[s->npending++] = *f;
}

static inline void sim_vision_now(struct sim *s, uint64_t now)
{
    double g[3];
    ffd_gripper_pose(&s->p, s->q, g);
    struct fw_vision_sample v;
    v.seq = ++s->vision_seq;
    v.timestamp_us = now / 1000u + 1u;
    for (int i = 0; i < 3; i++) {
        v.gripper[i] = g[i] + s->vision_gripper_offset[i];
        v.chaser[i] = s->q[i];
    }
    for (int i = 0; i < 2; i++) {
        v.gripper[i] += s->vision_scene_offset[i];
        v.chaser[i] += s->vision_scene_offset[i];
    }
    struct fw_dgram *d = &s->in.dgrams[s->in.n_dgrams++];
    fw_vision_encode(&v, d->data);
    d->len = FW_VISION_LEN;
}

/* One tick: deliver what the devices sent since the last one, step the core, let the devices react. */
static inline void sim_step(struct sim *s)
{
    uint64_t now = s->tick * s->period_ns;
    struct fw_in *in = &s->in;
    in->now_ns = now;
    /* heartbeats due now */
    for (int j = 0; j < FW_NJ; j++) {
        struct sim_drive *d = &s->d[j];
        if (d->hb_enabled && (now - d->last_hb_ns >= 100000000ull || s->tick == 0)) {
            struct fw_can_frame f;
            co_heartbeat((uint8_t)s->cfg.joint[j].node_id, d->operational ? CO_HB_OPERATIONAL : CO_HB_PRE_OPERATIONAL,
                         &f);
            sim_push(s, &f);
            d->last_hb_ns = now;
        }
    }
    for (uint32_t i = 0; i < s->ninject; i++) sim_push(s, &s->inject[i]);
    s->ninject = 0;
    memcpy(in->frames, s->pending, sizeof(struct fw_can_frame) * s->npending);
    in->n_frames = s->npending;
    s->npending = 0;
    in->n_dgrams = 0;
    if (s->vision_enabled && (s->tick == 0 || now - s->last_vision_ns >= s->vision_period_ns)) {
        sim_vision_now(s, now);
        s->last_vision_ns = now;
    }
    if (s->inject_dgram_on) s->in.dgrams[s->in.n_dgrams++] = s->inject_dgram;
    in->overruns = s->overruns;
    in->late_us = 0;
    in->tx_failed = s->tx_failed;
    in->signal = s->signal;
    in->cmd = s->cmd;
    in->cmd_seq = s->cmd_seq;
    in->traj = s->traj;
    in->traj_count = s->traj_count;

    fw_core_step(&s->core, in, &s->out);

    /* devices react to the frames sent */
    int sync = 0;
    for (uint32_t i = 0; i < s->out.n_frames; i++) {
        const struct fw_can_frame *f = &s->out.frames[i];
        if (f->id == CO_NMT_COB && f->len == 2) {
            for (int j = 0; j < FW_NJ; j++)
                if (f->data[1] == 0 || f->data[1] == s->cfg.joint[j].node_id)
                    s->d[j].operational = f->data[0] == CO_NMT_START;
            continue;
        }
        if (f->id == s->cfg.sync_cob_id && f->len == 0) {
            sync = 1;
            continue;
        }
        for (int j = 0; j < FW_NJ; j++)
            if (f->id == s->cfg.joint[j].rpdo_cob_id && s->d[j].operational) {
                struct co_rpdo r;
                if (co_unpack_rpdo(f, &r) == 0) {
                    sim_drive_cw(&s->d[j], r.controlword);
                    s->d[j].torque_pm = r.target_torque_pm;
                }
            }
    }
    if (sync) {
        double Q[6] = {0, 0, 0, 0, 0, 0};
        for (int j = 0; j < FW_NJ; j++)
            if (s->d[j].st == CIA402_OPERATION_ENABLED) Q[3 + j] = co_pm_to_torque_Nm(&s->cfg.joint[j], s->d[j].torque_pm);
        (void)ffd_rk4_step(&s->p, s->q, s->qd, Q, 1.0 / (double)s->cfg.rate_hz);
        for (int j = 0; j < FW_NJ; j++)
            if (s->d[j].blocked) s->qd[3 + j] = 0.0;
        for (int j = 0; j < FW_NJ; j++) {
            if (!s->d[j].operational || !s->d[j].tpdo_enabled) continue;
            struct co_tpdo t = {sim_statusword(s->d[j].st), co_joint_angle_to_position(&s->cfg.joint[j], s->q[3 + j]),
                                co_joint_rate_to_velocity(&s->cfg.joint[j], s->qd[3 + j])};
            if (s->d[j].stuck) {
                t.position = s->d[j].stuck_position;
                t.velocity = s->d[j].stuck_velocity;
            } else {
                s->d[j].stuck_position = t.position;
                s->d[j].stuck_velocity = t.velocity;
            }
            struct fw_can_frame f;
            co_pack_tpdo(s->cfg.joint[j].tpdo_cob_id, &t, &f);
            sim_push(s, &f);
        }
    }
    s->tick++;
}

static inline void sim_command(struct sim *s, enum fw_cmd cmd)
{
    s->cmd = cmd;
    s->cmd_seq++;
}

/* Gripper reference: from the start pose, smooth (3t^2 - 2t^3) displacement d over duration_s. */
static inline int sim_make_traj(struct sim *s, double duration_s, const double d[3])
{
    uint32_t n = (uint32_t)lround(duration_s * s->cfg.rate_hz) + 1;
    double *smp = malloc(sizeof(double) * TRAJ_COLUMNS * n);
    free(s->traj);
    s->traj = malloc(traj_image_size(n));
    if (!smp || !s->traj) return -1;
    double q0[6], g0[3];
    sim_paper_q0(q0);
    ffd_params p;
    ffd_params_paper(&p);
    ffd_gripper_pose(&p, q0, g0);
    for (uint32_t i = 0; i < n; i++) {
        double t = (double)i / s->cfg.rate_hz, u = t / duration_s, sh = 3 * u * u - 2 * u * u * u;
        double *r = smp + (size_t)TRAJ_COLUMNS * i;
        r[0] = t;
        for (int k = 0; k < 3; k++) r[1 + k] = g0[k] + d[k] * sh;
        for (int k = 0; k < 3; k++) r[4 + k] = q0[3 + k];
        for (int k = 0; k < 3; k++) r[7 + k] = q0[k];
    }
    traj_status st = traj_encode(s->cfg.rate_hz, n, smp, s->traj, traj_image_size(n), &s->traj_len);
    free(smp);
    if (st != TRAJ_OK || traj_validate(s->traj, s->traj_len, s->cfg.rate_hz, NULL) != TRAJ_OK) return -1;
    s->traj_count = n;
    return 0;
}

/* Step until the core is in state st (max cycles); returns the cycles taken or -1. */
static inline int sim_run_until(struct sim *s, enum fw_state st, int max)
{
    for (int i = 0; i < max; i++) {
        if (s->core.state == st) return i;
        sim_step(s);
    }
    return s->core.state == st ? max : -1;
}

/* All RPDOs of the last step carry quick stop with zero torque. */
static inline int sim_outputs_safe(const struct sim *s)
{
    int n = 0;
    for (uint32_t i = 0; i < s->out.n_frames; i++)
        for (int j = 0; j < FW_NJ; j++)
            if (s->out.frames[i].id == s->cfg.joint[j].rpdo_cob_id) {
                struct co_rpdo r;
                if (co_unpack_rpdo(&s->out.frames[i], &r) != 0) return 0;
                if (!((r.controlword == CIA402_CW_QUICK_STOP || r.controlword == CIA402_CW_DISABLE_VOLTAGE) &&
                      r.target_torque_pm == 0))
                    return 0;
                n++;
            }
    return n == FW_NJ;
}

static inline uint16_t sim_last_cw(const struct sim *s, int j)
{
    for (uint32_t i = 0; i < s->out.n_frames; i++)
        if (s->out.frames[i].id == s->cfg.joint[j].rpdo_cob_id) {
            struct co_rpdo r;
            if (co_unpack_rpdo(&s->out.frames[i], &r) == 0) return r.controlword;
        }
    return 0xFFFF;
}

/* Boot to IDLE and start the default trajectory (3 s, +5 cm x, +3 cm y, +5 deg); 0 when RUNNING. */
static inline int sim_boot_and_run(struct sim *s)
{
    const double d[3] = {0.05, 0.03, 5.0 * SIM_DEG};
    if (!s->traj && sim_make_traj(s, 3.0, d) != 0) return -1;
    if (sim_run_until(s, FW_STATE_IDLE, 2000) < 0) return -2;
    sim_command(s, FW_CMD_START);
    if (sim_run_until(s, FW_STATE_RUNNING, 500) < 0) return -3;
    return 0;
}

static inline void sim_free(struct sim *s)
{
    free(s->traj);
    s->traj = NULL;
}

#endif /* FW_SIM_H */
