/* run.c - one campaign run (campaign.h): fw_core_step, the true plant with its CiA 402 drives, a biased latent noisy camera, lossy frames. */
#include "campaign.h"

#include <math.h>
#include <stdarg.h>
#include <string.h>

#include "commission.h"
#include "core.h"
#include "faults.h"
#include "mailbox.h"
#include "traj.h"
#include "vision.h"

enum { OUT_CAP = 32 };

void cmp_setup_default(cmp_setup *s)
{
    memset(s, 0, sizeof *s);
    hilp_config_default(&s->plant);
    hilp_uncertainty_default(&s->uncertainty);
    s->vision_rate_hz = 50.0;
    s->vision_latency_s = 0.015;
    s->vision_noise_m = 0.0003;
    s->vision_noise_rad = 0.0005;
    s->frame_loss = 0.0005;
    s->settle_s = 2.0;
}

static int fail(char *err, size_t cap, const char *fmt, ...)
{
    if (err && cap) {
        va_list ap;
        va_start(ap, fmt);
        vsnprintf(err, cap, fmt, ap);
        va_end(ap);
    }
    return -1;
}

/* A camera datagram waiting for its latency to pass. */
struct delayed {
    uint64_t due_ns;
    struct fw_dgram d;
};

struct camera {
    struct delayed q[CMP_MAX_DELAYED];
    int n;
    uint32_t seq;
    uint64_t next_exposure_ns;
    uint64_t period_ns;
    uint64_t latency_ns;
};

/* Exposure now: the true poses through the camera bias plus noise, sent latency later. */
static void camera_expose(struct camera *cam, const cmp_setup *s, const hilp_truth *t, const double q[6], uint64_t now,
                          uint64_t *rng)
{
    double g[3], ch[3] = {q[0], q[1], q[2]}, sg[3], sch[3];
    ffd_gripper_pose(&t->body, q, g);
    hilp_camera_bias(t, s->target, g, sg);
    hilp_camera_bias(t, s->target, ch, sch);
    struct fw_vision_sample v;
    v.seq = ++cam->seq;
    v.timestamp_us = now / 1000u + 1u;
    for (int i = 0; i < 2; i++) {
        v.gripper[i] = sg[i] + s->vision_noise_m * hilp_rng_normal(rng);
        v.chaser[i] = sch[i] + s->vision_noise_m * hilp_rng_normal(rng);
    }
    v.gripper[2] = ffd_wrap_angle(sg[2] + s->vision_noise_rad * hilp_rng_normal(rng));
    v.chaser[2] = ffd_wrap_angle(sch[2] + s->vision_noise_rad * hilp_rng_normal(rng));
    if (cam->n == CMP_MAX_DELAYED) return; /* latency longer than the queue: the frame is dropped */
    struct delayed *d = &cam->q[cam->n++];
    d->due_ns = now + cam->latency_ns;
    fw_vision_encode(&v, d->d.data);
    d->d.len = FW_VISION_LEN;
}

/* Datagrams due by now into in (oldest first). */
static void camera_deliver(struct camera *cam, uint64_t now, struct fw_in *in)
{
    int k = 0;
    for (int i = 0; i < cam->n; i++) {
        if (cam->q[i].due_ns <= now && in->n_dgrams < FW_IN_MAX_DGRAMS)
            in->dgrams[in->n_dgrams++] = cam->q[i].d;
        else
            cam->q[k++] = cam->q[i];
    }
    cam->n = k;
}

static double min_clearance(const cmp_setup *s, const ffd_params *p, const double q[6])
{
    double pts[8], best = INFINITY, on_s[2], on_r[2];
    ffd_joint_positions(p, q, pts);
    for (int i = 0; i < s->n_obstacles; i++)
        for (int l = 0; l < 3; l++) {
            double d = ffd_segment_rect_closest(&pts[2 * l], &pts[2 * l + 2], &s->obstacles[i], on_s, on_r);
            if (d < best) best = d;
        }
    return best;
}

static int lost(double p, uint64_t *rng)
{
    return p > 0.0 && hilp_rng_uniform(rng) < p;
}

static void path_header(FILE *f)
{
    fprintf(f, "t,state,x,y,psi,x_ref,y_ref,psi_ref,x_seen,y_seen,psi_seen,x_ch,y_ch,psi_ch,"
               "theta1,theta2,theta3,j1x,j1y,j2x,j2y,j3x,j3y,torque1,torque2,torque3\n");
}

static void path_row(FILE *f, double t, const struct fw_core *c, const ffd_params *truth, const double q[6])
{
    double g[3], pts[8];
    ffd_gripper_pose(truth, q, g);
    ffd_joint_positions(truth, q, pts);
    fprintf(f, "%.4f,%d,%.7f,%.7f,%.7f,%.7f,%.7f,%.7f,%.7f,%.7f,%.7f,%.7f,%.7f,%.7f,%.6f,%.6f,%.6f,", t, (int)c->state,
            g[0], g[1], g[2], c->ref[0], c->ref[1], c->ref[2], c->est.gripper[0], c->est.gripper[1], c->est.gripper[2],
            q[0], q[1], q[2], q[3], q[4], q[5]);
    fprintf(f, "%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%.4f,%.4f,%.4f\n", pts[0], pts[1], pts[2], pts[3], pts[4], pts[5],
            c->torque[0], c->torque[1], c->torque[2]);
}

int cmp_run(const cmp_setup *s, uint64_t seed, cmp_result *r, FILE *path, int decim, char *err, size_t err_cap)
{
    const struct fw_config *cfg = s->cfg;
    memset(r, 0, sizeof *r);
    r->seed = seed;
    r->min_clearance_m = INFINITY;
    if (!cfg || !s->traj || s->traj_count < 2) return fail(err, err_cap, "campaign: no config or trajectory");
    if (s->n_obstacles < 0 || s->n_obstacles > CMP_MAX_OBSTACLES)
        return fail(err, err_cap, "campaign: at most %d obstacles", CMP_MAX_OBSTACLES);
    if (!(s->vision_rate_hz > 0.0) || !(s->vision_latency_s >= 0.0) || !(s->vision_noise_m >= 0.0) ||
        !(s->vision_noise_rad >= 0.0) || !(s->frame_loss >= 0.0 && s->frame_loss < 1.0) || !(s->settle_s >= 0.0))
        return fail(err, err_cap, "campaign: camera rate > 0, latency/noise >= 0, frame loss in [0, 1), settle >= 0");
    if (hilp_truth_draw(&s->uncertainty, &cfg->robot, seed, &r->truth) != FFD_OK)
        return fail(err, err_cap, "campaign: uncertainty bounds invalid or too large for the nominal body");

    /* Plant: the setup's effects, the firmware's drive scaling, then the truth. */
    hilp_config pc = s->plant;
    pc.body = cfg->robot;
    hilp_scale_from_fw(&pc, cfg);
    hilp_truth_apply(&r->truth, &pc);
    double sample0[TRAJ_COLUMNS], q0[6];
    traj_sample(s->traj, 0, sample0);
    const double ch0[3] = {sample0[TRAJ_COL_X_CH], sample0[TRAJ_COL_Y_CH], sample0[TRAJ_COL_PSI_CH]};
    const double th0[3] = {sample0[TRAJ_COL_THETA1], sample0[TRAJ_COL_THETA2], sample0[TRAJ_COL_THETA3]};
    ffd_q_from_pose(ch0, th0, q0);
    hilp_state plant;
    ffd_status ps = hilp_init(&plant, &pc, q0);
    if (ps != FFD_OK) return fail(err, err_cap, "campaign: plant config invalid or singular at q0 (%d)", (int)ps);

    hilp_bus bus;
    char why[200];
    if (hilp_commission_from_fw(&bus, cfg, NULL, why, sizeof why) != 0)
        return fail(err, err_cap, "campaign: the drives refuse the configuration: %s", why);

    struct fw_core core;
    if (fw_core_init(&core, cfg, &cfg->robot) != 0) return fail(err, err_cap, "campaign: firmware config invalid");

    struct fw_in in;
    struct fw_out out;
    memset(&in, 0, sizeof in);
    hilp_frame pending[OUT_CAP], fw_tx[FW_OUT_MAX_FRAMES];
    uint64_t rng = seed * 0x9E3779B97F4A7C15ull + 0x63616D6572616E64ull; /* camera noise and frame loss */
    int n_pending = hilp_bus_power_on(&bus, 0.0, pending, OUT_CAP);

    struct camera cam;
    memset(&cam, 0, sizeof cam);
    cam.period_ns = (uint64_t)llround(1e9 / s->vision_rate_hz);
    cam.latency_ns = (uint64_t)llround(1e9 * s->vision_latency_s);

    const uint64_t period_ns = 1000000000ull / cfg->rate_hz;
    const double period_s = 1.0 / (double)cfg->rate_hz;
    const double run_s = (double)(s->traj_count - 1) * period_s + cfg->hold_after_end_s;
    const uint64_t boot_limit = (uint64_t)(cfg->boot_timeout_ms + 2000u) * 1000000ull;
    uint64_t start_ns = 0, end_limit_ns = UINT64_MAX;
    int started = 0, start_sent = 0, was_tracking = 0, have_final = 0;
    double sum_sq = 0.0;
    long n_track = 0;
    uint32_t cmd_seq = 0;
    if (path) path_header(path);

    for (uint64_t tick = 0;; tick++) {
        uint64_t now = tick * period_ns;
        in.now_ns = now;
        in.n_frames = 0;
        for (int i = 0; i < n_pending; i++) {
            if (lost(s->frame_loss, &rng) || in.n_frames >= FW_IN_MAX_FRAMES) continue;
            struct fw_can_frame *f = &in.frames[in.n_frames++];
            f->id = pending[i].id;
            f->len = pending[i].dlc;
            f->flags = 0;
            memcpy(f->data, pending[i].data, 8);
        }
        in.n_dgrams = 0;
        if (now >= cam.next_exposure_ns) {
            camera_expose(&cam, s, &r->truth, plant.q, now, &rng);
            cam.next_exposure_ns += cam.period_ns;
        }
        camera_deliver(&cam, now, &in);
        /* START once the firmware is idle with a vision fix; the chaser is released then. */
        if (!start_sent && core.state == FW_STATE_IDLE && core.est.have_fix) {
            in.cmd = FW_CMD_START;
            in.cmd_seq = ++cmd_seq;
            in.traj = s->traj;
            in.traj_count = s->traj_count;
            start_sent = 1;
            start_ns = now;
            end_limit_ns = now + (uint64_t)llround((run_s + 1.0 + s->settle_s) * 1e9);
            for (int i = 0; i < 3; i++)
                plant.qd[i] += r->truth.drift[i];
        }
        if (!start_sent && now > boot_limit) {
            r->faults = core.faults;
            r->start_result = UINT32_MAX;
            break;
        }

        fw_core_step(&core, &in, &out);
        r->cycles++;
        if (start_sent && in.cmd_seq == core.cmd_seq_done) r->start_result = (uint32_t)core.cmd_result;

        int tracking = core.state == FW_STATE_RUNNING || core.state == FW_STATE_HOLDING;
        if (tracking || core.state == FW_STATE_ENABLING) started = 1;
        double g[3];
        ffd_gripper_pose(&r->truth.body, plant.q, g);
        if (tracking) {
            double e = hypot(g[0] - core.ref[0], g[1] - core.ref[1]);
            sum_sq += e * e;
            n_track++;
            if (e > r->max_tracking_m) r->max_tracking_m = e;
        }
        if (started && s->n_obstacles > 0) {
            double d = min_clearance(s, &r->truth.body, plant.q);
            if (d < r->min_clearance_m) r->min_clearance_m = d;
        }
        if (path && start_sent && decim > 0 && (tick % (uint64_t)decim) == 0)
            path_row(path, (double)(now - start_ns) * 1e-9, &core, &r->truth.body, plant.q);
        /* The end of the hold: the gripper where the firmware let go of it. */
        if (was_tracking && !tracking && !have_final) {
            have_final = 1;
            for (int i = 0; i < 2; i++) {
                r->final_error[i] = g[i] - s->target[i];
                r->final_seen[i] = core.est.gripper[i] - s->target[i];
            }
            r->final_error[2] = ffd_wrap_angle(g[2] - s->target[2]);
            r->final_seen[2] = ffd_wrap_angle(core.est.gripper[2] - s->target[2]);
        }
        was_tracking = tracking;

        int n_tx = 0;
        for (uint32_t i = 0; i < out.n_frames; i++) {
            if (lost(s->frame_loss, &rng)) continue;
            hilp_frame *h = &fw_tx[n_tx++];
            memset(h, 0, sizeof *h);
            h->id = out.frames[i].id;
            h->dlc = out.frames[i].len;
            memcpy(h->data, out.frames[i].data, 8);
        }
        ffd_status st = FFD_OK;
        n_pending = hilp_bus_rx(&bus, &plant, &pc, fw_tx, n_tx, (double)now * 1e-9, period_s, pending, OUT_CAP, &st);
        if (st != FFD_OK) {
            r->plant_status = (int)st;
            break;
        }
        if (start_sent && core.state == FW_STATE_IDLE && started) {
            r->completed = core.faults == 0;
            break;
        }
        if (core.state == FW_STATE_FAULT && core.log_tail == 0 && start_sent) break;
        if (start_sent && now >= end_limit_ns) break;
        if (start_sent && r->start_result != 0 && r->start_result != UINT32_MAX && in.cmd_seq == core.cmd_seq_done &&
            !started)
            break; /* START refused */
    }
    r->faults = core.faults;
    r->t_end_s = start_sent ? (double)(core.now_ns - start_ns) * 1e-9 : 0.0;
    r->rms_tracking_m = n_track ? sqrt(sum_sq / (double)n_track) : 0.0;
    r->collision = r->min_clearance_m <= 0.0;
    if (!have_final) {
        /* Never tracked, or cut off while tracking: the error is where the gripper is at the end. */
        double g[3];
        ffd_gripper_pose(&r->truth.body, plant.q, g);
        for (int i = 0; i < 2; i++)
            r->final_error[i] = g[i] - s->target[i];
        r->final_error[2] = ffd_wrap_angle(g[2] - s->target[2]);
    }
    return 0;
}
