/* fw_sim.h - bus-less test rig for the control core: the HIL plant's C drives and physics (hil/plant) behind a frame converter, plus a vision source. */
#ifndef FW_SIM_H
#define FW_SIM_H

/*
 * Closes the loop around fw_core_step without a socket: every frame the core sends is converted
 * and handed to the simulated CiA 301/402 drives and the free-floating plant of hil/plant
 * (hilp_bus_rx, the model the HIL rig flies against, with its own CANopen scaling, so the
 * firmware's units are checked against an independent oracle); what the drives answer is
 * delivered at the next tick. Per tick: the drives' time-driven frames due now (heartbeats), the
 * core's cycle, then the drives' reaction to its frames (NMT, RPDOs, SYNC: TPDOs, and the plant
 * advances by one period). The vision source sends datagrams at 100 Hz with the true poses.
 *
 * struct sim_drive and q/qd are views of the C model: refreshed after every tick; a test's
 * writes to them (a state, NMT operational, a flag, the plant's q/qd) are applied before the next.
 */

#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "canopen.h"
#include "commission.h"
#include "config.h"
#include "core.h"
#include "ffd.h"
#include "paper.h"
#include "plant.h"
#include "traj.h"
#include "vision.h"

#define SIM_DEG (3.14159265358979323846 / 180.0)

struct sim_drive {
    enum cia402_state st;      /* CiA 402 state (as the drive's statusword decodes) */
    int operational;           /* NMT operational */
    int hb_enabled;            /* 0: error control silent (no heartbeat, no boot-up): HILP_INJ_NO_HEARTBEAT */
    int tpdo_enabled;          /* 0: TPDO stops: HILP_INJ_NO_TPDO */
    int refuse_enable;         /* 1: takes no transition towards Operation enabled: HILP_INJ_REFUSE_ENABLE */
    int blocked;               /* 1: joint mechanically blocked: hilp_state.blocked */
    int stuck;                 /* 1: encoder stuck at its last reading: HILP_INJ_ENCODER_STUCK */
    uint64_t last_hb_ns;       /* nominal time of the drive's last heartbeat / boot-up */
    enum cia402_state st_seen; /* the view's values after the last tick, to see a test's writes */
    int operational_seen;
};

struct sim {
    struct fw_config cfg;
    ffd_params p;
    struct fw_core core;
    struct fw_in in;
    struct fw_out out;
    double q[6], qd[6];
    struct sim_drive d[FW_NJ];
    hilp_config plant_cfg;
    hilp_state plant;
    hilp_bus bus;
    ffd_status plant_status; /* first failure of the plant (FFD_OK while it integrates) */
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
    double vision_gripper_offset[3]; /* added to the true gripper pose sent (inconsistent with the encoders) */
    double vision_scene_offset[2];   /* added to the gripper and chaser positions sent (consistent) */
    int inject_dgram_on;             /* 1: inject_dgram is added to every tick's datagrams */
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

/* The plant and its drives as the firmware configuration describes them (units, node and COB-ids). */
static inline int sim_plant_init(struct sim *s)
{
    hilp_config *c = &s->plant_cfg;
    hilp_config_default(c);
    c->body = s->p;
    hilp_scale_from_fw(c, &s->cfg);
    char err[200];
    if (hilp_commission_from_fw(&s->bus, &s->cfg, NULL, err, sizeof err) != 0) return -1;
    s->plant_status = hilp_init(&s->plant, c, s->q);
    return s->plant_status == FFD_OK ? 0 : -1;
}

/* A fresh rig (drives powered off, the plant at rest at the paper's initial configuration, no
 * trajectory) flying the configuration in s->cfg. */
static inline int sim_init_cfg(struct sim *s)
{
    const struct fw_config cfg = s->cfg;
    memset(s, 0, sizeof *s);
    s->cfg = cfg;
    ffd_params_paper(&s->p);
    if (fw_core_init(&s->core, &s->cfg, &s->p) != 0) return -1;
    paper_initial_q(s->q);
    for (int j = 0; j < FW_NJ; j++) {
        s->d[j] = (struct sim_drive){CIA402_NOT_READY, 0, 1, 1, 0, 0, 0, 0, CIA402_NOT_READY, 0};
    }
    if (sim_plant_init(s) != 0) return -1;
    s->period_ns = 1000000000ull / s->cfg.rate_hz;
    s->vision_enabled = 1;
    s->vision_period_ns = 10000000ull;
    return 0;
}

/* The rig with the default configuration. */
static inline int sim_init(struct sim *s)
{
    fw_config_defaults(&s->cfg);
    return sim_init_cfg(s);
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

/* A test's writes to the views (struct sim_drive, q, qd) into the C model. */
static inline void sim_apply_views(struct sim *s)
{
    static const hilp_cia402 TO_HILP[] = {
        [CIA402_NOT_READY] = HILP_NOT_READY,
        [CIA402_SWITCH_ON_DISABLED] = HILP_SWITCH_ON_DISABLED,
        [CIA402_READY_TO_SWITCH_ON] = HILP_READY_TO_SWITCH_ON,
        [CIA402_SWITCHED_ON] = HILP_SWITCHED_ON,
        [CIA402_OPERATION_ENABLED] = HILP_OPERATION_ENABLED,
        [CIA402_QUICK_STOP_ACTIVE] = HILP_QUICK_STOP_ACTIVE,
        [CIA402_FAULT_REACTION_ACTIVE] = HILP_FAULT_REACTION,
        [CIA402_FAULT] = HILP_FAULT,
    };
    s->plant.blocked = 0;
    for (int j = 0; j < FW_NJ; j++) {
        struct sim_drive *v = &s->d[j];
        hilp_drive_emu *d = &s->bus.drive[j];
        if (v->st != v->st_seen && v->st < CIA402_UNKNOWN) d->state = TO_HILP[v->st];
        if (v->operational != v->operational_seen)
            d->nmt = v->operational ? HILP_NMT_OPERATIONAL : HILP_NMT_PRE_OPERATIONAL;
        d->inject = (v->hb_enabled ? 0u : (unsigned)HILP_INJ_NO_HEARTBEAT) |
                    (v->tpdo_enabled ? 0u : (unsigned)HILP_INJ_NO_TPDO) |
                    (v->refuse_enable ? (unsigned)HILP_INJ_REFUSE_ENABLE : 0u) |
                    (v->stuck ? (unsigned)HILP_INJ_ENCODER_STUCK : 0u);
        if (v->blocked) s->plant.blocked |= 1u << j;
    }
    memcpy(s->plant.q, s->q, sizeof s->q);
    memcpy(s->plant.qd, s->qd, sizeof s->qd);
}

static inline void sim_read_views(struct sim *s)
{
    for (int j = 0; j < FW_NJ; j++) {
        struct sim_drive *v = &s->d[j];
        const hilp_drive_emu *d = &s->bus.drive[j];
        v->st = v->st_seen = cia402_decode(hilp_statusword(&s->bus, &s->plant_cfg, j));
        v->operational = v->operational_seen = d->nmt == HILP_NMT_OPERATIONAL;
        v->last_hb_ns = (uint64_t)llround(d->last_hb_sent * 1e9);
    }
    memcpy(s->q, s->plant.q, sizeof s->q);
    memcpy(s->qd, s->plant.qd, sizeof s->qd);
}

/* Hands frames to the C drives at nominal time now; what they send is delivered at the next tick. */
static inline void sim_bus(struct sim *s, const struct fw_can_frame *in, uint32_t n_in, uint64_t now_ns, int power_on)
{
    hilp_frame hin[FW_OUT_MAX_FRAMES], hout[32];
    uint32_t n = n_in < FW_OUT_MAX_FRAMES ? n_in : FW_OUT_MAX_FRAMES;
    for (uint32_t i = 0; i < n; i++) {
        memset(&hin[i], 0, sizeof hin[i]);
        hin[i].id = in[i].id;
        hin[i].dlc = in[i].len;
        memcpy(hin[i].data, in[i].data, sizeof hin[i].data);
    }
    ffd_status st = FFD_OK;
    int nout = power_on ? hilp_bus_power_on(&s->bus, 0.0, hout, 32)
                        : hilp_bus_rx(&s->bus, &s->plant, &s->plant_cfg, hin, (int)n, (double)now_ns * 1e-9,
                                      1.0 / (double)s->cfg.rate_hz, hout, 32, &st);
    if (st != FFD_OK && s->plant_status == FFD_OK) s->plant_status = st;
    for (int i = 0; i < nout; i++) {
        struct fw_can_frame f = {hout[i].id, hout[i].dlc, 0, {0}};
        memcpy(f.data, hout[i].data, sizeof f.data);
        sim_push(s, &f);
    }
}

/* One tick: deliver what the devices sent since the last one, step the core, let the devices react. */
static inline void sim_step(struct sim *s)
{
    uint64_t now = s->tick * s->period_ns;
    struct fw_in *in = &s->in;
    in->now_ns = now;
    sim_apply_views(s);
    sim_bus(s, NULL, 0, now, s->tick == 0); /* power on at tick 0, then the drives' own clock: heartbeats due now */
    for (uint32_t i = 0; i < s->ninject; i++)
        sim_push(s, &s->inject[i]);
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

    sim_bus(s, s->out.frames, s->out.n_frames, now, 0); /* NMT, RPDOs, SYNC: TPDOs, plant + 1 period */
    sim_read_views(s);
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
    paper_initial_q(q0);
    ffd_params p;
    ffd_params_paper(&p);
    ffd_gripper_pose(&p, q0, g0);
    for (uint32_t i = 0; i < n; i++) {
        double t = (double)i / s->cfg.rate_hz, u = t / duration_s, sh = 3 * u * u - 2 * u * u * u;
        double *r = smp + (size_t)TRAJ_COLUMNS * i;
        r[0] = t;
        for (int k = 0; k < 3; k++)
            r[1 + k] = g0[k] + d[k] * sh;
        for (int k = 0; k < 3; k++)
            r[4 + k] = q0[3 + k];
        for (int k = 0; k < 3; k++)
            r[7 + k] = q0[k];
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
