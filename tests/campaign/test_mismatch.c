/* test_mismatch.c - the plant's truth (hil/plant/mismatch.c): bounded seeded draws, nominal bit for bit at zero, drag dissipates, camera bias rigid. */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "ctest.h"
#include "paper.h"
#include "mismatch.h"
#include "plant.h"

CTEST_STATE;

static const double PI = 3.14159265358979323846;

/* Bound of drawn value i (mismatch.h order), absolute. */
static double bound_of(const hilp_uncertainty *u, const ffd_params *p, int i)
{
    if (i == 0) return u->mass_rel * p->mass;
    if (i <= 3) return u->mass_rel * p->link[i - 1].mass;
    if (i == 4) return u->inertia_rel * p->inertia;
    if (i <= 7) return u->inertia_rel * p->link[i - 5].inertia;
    if (i <= 13) return u->com_m;
    if (i <= 16) return u->length_m;
    if (i <= 18) return u->mount_m;
    if (i <= 20) return u->drift_m_s;
    if (i == 21) return u->drift_rad_s;
    if (i <= 24) return u->encoder_zero_rad;
    if (i <= 26) return u->vision_bias_m;
    return u->vision_bias_rad;
}

static void test_names_and_check(void)
{
    for (int i = 0; i < HILP_MM_NDRAWN; i++)
        CHECK(hilp_truth_name(i) != NULL);
    CHECK(hilp_truth_name(HILP_MM_NDRAWN) == NULL);
    CHECK(hilp_truth_name(-1) == NULL);
    CHECK(strcmp(hilp_truth_name(22), "encoder_zero_1") == 0);
    CHECK(strcmp(hilp_truth_name(HILP_MM_NDRAWN - 1), "vision_bias_psi") == 0);
    hilp_uncertainty u, b;
    hilp_uncertainty_default(&u);
    CHECK(hilp_uncertainty_check(&u) == FFD_OK);
    b = u;
    b.mass_rel = 1.0; /* a mass could reach zero */
    CHECK(hilp_uncertainty_check(&b) == FFD_BAD_ARG);
    b = u;
    b.com_m = -0.001;
    CHECK(hilp_uncertainty_check(&b) == FFD_BAD_ARG);
    b = u;
    b.drag_N_s_m[2] = NAN;
    CHECK(hilp_uncertainty_check(&b) == FFD_BAD_ARG);
    b = u;
    b.effects = 1024;
    CHECK(hilp_uncertainty_check(&b) == FFD_BAD_ARG);
    /* A length bound as long as the link makes a non-physical body: refused, not drawn. */
    ffd_params p;
    ffd_params_paper(&p);
    b = u;
    b.length_m = 10.0;
    hilp_truth t;
    int refused = 0;
    for (uint64_t s = 0; s < 20; s++)
        refused += hilp_truth_draw(&b, &p, s, &t) == FFD_BAD_ARG;
    CHECK(refused > 0);
}

/* Drawn values within their bounds, reproducible per seed, different across seeds, spread over the bounds. */
static void test_draws_bounded_and_seeded(void)
{
    hilp_uncertainty u;
    hilp_uncertainty_default(&u);
    ffd_params p;
    ffd_params_paper(&p);
    double largest[HILP_MM_NDRAWN] = {0};
    double mean[HILP_MM_NDRAWN] = {0};
    int inside = 1, physical = 1;
    const int n = 2000;
    for (int s = 0; s < n; s++) {
        hilp_truth t, again;
        CHECK(hilp_truth_draw(&u, &p, (uint64_t)s, &t) == FFD_OK);
        CHECK(hilp_truth_draw(&u, &p, (uint64_t)s, &again) == FFD_OK);
        CHECK(memcmp(&t, &again, sizeof t) == 0);
        for (int i = 0; i < HILP_MM_NDRAWN; i++) {
            double b = bound_of(&u, &p, i), v = t.drawn[i];
            if (!(fabs(v) <= b * (1.0 + 1e-12))) inside = 0;
            if (fabs(v) / b > largest[i]) largest[i] = fabs(v) / b;
            mean[i] += v / b / n;
        }
        /* The drawn values are what the truth holds. */
        if (t.body.mass != p.mass + t.drawn[0] || t.body.link[2].length != p.link[2].length + t.drawn[16] ||
            t.encoder_zero_rad[1] != t.drawn[23] || t.vision_bias[2] != t.drawn[27])
            physical = 0;
        if (hypot(t.drift[0], t.drift[1]) > u.drift_m_s * (1.0 + 1e-12)) inside = 0;
        if (ffd_params_check(&t.body) != FFD_OK) physical = 0;
        for (int b = 0; b < 4; b++)
            if (t.drag_N_s_m[b] != u.drag_N_s_m[b] || t.drag_N_m_s[b] != u.drag_N_m_s[b]) physical = 0;
    }
    CHECK(inside);
    CHECK(physical);
    /* Uniform over +-bound: 2000 draws come within 1 % of each bound and average near zero. */
    for (int i = 0; i < HILP_MM_NDRAWN; i++) {
        if (!(largest[i] > 0.99 && fabs(mean[i]) < 0.06)) {
            fprintf(stderr, "drawn %s: largest %.3f of its bound, mean %.3f\n", hilp_truth_name(i), largest[i],
                    mean[i]);
            CHECK(0);
        }
    }
    hilp_truth a, b;
    CHECK(hilp_truth_draw(&u, &p, 1, &a) == FFD_OK);
    CHECK(hilp_truth_draw(&u, &p, 2, &b) == FFD_OK);
    int differ = 0;
    for (int i = 0; i < HILP_MM_NDRAWN; i++)
        differ += a.drawn[i] != b.drawn[i];
    CHECK(differ == HILP_MM_NDRAWN);
}

/* Switching one effect off zeroes only its draws; the others of the same seed stay as they were. */
static void test_switches_independent(void)
{
    hilp_uncertainty u, off;
    hilp_uncertainty_default(&u);
    off = u;
    off.effects &= ~(unsigned)HILP_MM_VISION;
    ffd_params p;
    ffd_params_paper(&p);
    hilp_truth a, b;
    CHECK(hilp_truth_draw(&u, &p, 7, &a) == FFD_OK);
    CHECK(hilp_truth_draw(&off, &p, 7, &b) == FFD_OK);
    for (int i = 0; i < 25; i++)
        CHECK(a.drawn[i] == b.drawn[i]);
    for (int i = 25; i < 28; i++)
        CHECK(b.drawn[i] == 0.0 && a.drawn[i] != 0.0);
    off = u;
    off.effects &= ~(unsigned)HILP_MM_DRAG;
    CHECK(hilp_truth_draw(&off, &p, 7, &b) == FFD_OK);
    for (int k = 0; k < 4; k++)
        CHECK(b.drag_N_s_m[k] == 0.0 && b.drag_N_m_s[k] == 0.0);
    CHECK(memcmp(a.drawn, b.drawn, sizeof a.drawn) == 0);
}

/* No uncertainty: the truth is the nominal body, the config is unchanged and the plant's motion is bit for bit the nominal one. */
static void test_zero_is_nominal(void)
{
    hilp_uncertainty u;
    hilp_uncertainty_default(&u);
    u.effects = 0;
    ffd_params p;
    ffd_params_paper(&p);
    hilp_truth t;
    CHECK(hilp_truth_draw(&u, &p, 42, &t) == FFD_OK);
    CHECK(memcmp(&t.body, &p, sizeof p) == 0);
    hilp_config nominal, c;
    hilp_config_default(&nominal);
    c = nominal;
    hilp_truth_apply(&t, &c);
    CHECK(memcmp(&c, &nominal, sizeof c) == 0);
    /* Zero bounds with every bit on: the same. */
    hilp_uncertainty z;
    memset(&z, 0, sizeof z);
    z.effects = HILP_MM_ALL;
    CHECK(hilp_truth_draw(&z, &p, 42, &t) == FFD_OK);
    c = nominal;
    hilp_truth_apply(&t, &c);
    CHECK(memcmp(&c, &nominal, sizeof c) == 0);
    double q0[6];
    paper_initial_q(q0);
    hilp_state a, b;
    CHECK(hilp_init(&a, &nominal, q0) == FFD_OK);
    CHECK(hilp_init(&b, &c, q0) == FFD_OK);
    const double tau[3] = {0.3, -0.2, 0.1};
    for (int k = 0; k < 500; k++) {
        CHECK(hilp_step(&a, &nominal, tau, 0.002) == FFD_OK);
        CHECK(hilp_step(&b, &c, tau, 0.002) == FFD_OK);
    }
    CHECK(memcmp(a.q, b.q, sizeof a.q) == 0 && memcmp(a.qd, b.qd, sizeof a.qd) == 0);
}

/* qd^T Q_drag = -sum_b (c_b |v_b|^2 + k_b omega_b^2), with v_b by central differences of ffd_body_com:
 * the Jacobian-transposed force against an independent velocity of every body's CoM. */
static void test_drag_power(void)
{
    ffd_params p;
    ffd_params_paper(&p);
    const double c[4] = {0.03, 0.002, 0.004, 0.006}, k[4] = {0.001, 1e-4, 2e-4, 3e-4};
    double q[6], qd[6] = {0.01, -0.02, 0.05, 0.3, -0.4, 0.2};
    paper_initial_q(q);
    double Q[6] = {0, 0, 0, 0, 0, 0};
    hilp_drag_add(&p, c, k, q, qd, Q);
    double power = 0.0;
    for (int i = 0; i < 6; i++)
        power += qd[i] * Q[i];
    double expect = 0.0, h = 1e-6;
    for (int b = 0; b < 4; b++) {
        double qp[6], qm[6], rp[2], rm[2];
        for (int i = 0; i < 6; i++) {
            qp[i] = q[i] + h * qd[i];
            qm[i] = q[i] - h * qd[i];
        }
        CHECK(ffd_body_com(&p, qp, b, rp) == FFD_OK);
        CHECK(ffd_body_com(&p, qm, b, rm) == FFD_OK);
        double vx = (rp[0] - rm[0]) / (2 * h), vy = (rp[1] - rm[1]) / (2 * h), w = qd[2];
        for (int j = 1; j <= b; j++)
            w += qd[2 + j];
        expect -= c[b] * (vx * vx + vy * vy) + k[b] * w * w;
    }
    CHECK(power < 0.0);
    CHECK_NEAR(power, expect, 1e-9 * fabs(expect));
    /* Net drag force is -sum c_b v_b: for a rigid translation, -(sum c_b) v. */
    double Qt[6] = {0, 0, 0, 0, 0, 0}, qt[6] = {0.02, -0.01, 0, 0, 0, 0};
    hilp_drag_add(&p, c, k, q, qt, Qt);
    double csum = c[0] + c[1] + c[2] + c[3];
    CHECK_NEAR(Qt[0], -csum * 0.02, 1e-15);
    CHECK_NEAR(Qt[1], csum * 0.01, 1e-15);
}

/* An unactuated plant with drag: kinetic energy falls at every step and the momentum decays; without drag both stay. */
static void test_drag_dissipates(void)
{
    hilp_uncertainty u;
    hilp_uncertainty_default(&u);
    u.effects = HILP_MM_DRAG | HILP_MM_DRIFT;
    u.drift_m_s = 0.02;
    u.drift_rad_s = 0.05;
    ffd_params p;
    ffd_params_paper(&p);
    hilp_truth t;
    CHECK(hilp_truth_draw(&u, &p, 3, &t) == FFD_OK);
    /* Exaggerated drag (x100) so that 4 s show it well above the integration error. */
    for (int b = 0; b < 4; b++) {
        t.drag_N_s_m[b] *= 100.0;
        t.drag_N_m_s[b] *= 100.0;
    }
    for (int on = 0; on <= 1; on++) {
        hilp_config c;
        hilp_config_default(&c);
        c.effects = 0; /* no friction, no tilt: drag is the only force */
        if (on) hilp_truth_apply(&t, &c);
        double q0[6];
        paper_initial_q(q0);
        hilp_state s;
        CHECK(hilp_init(&s, &c, q0) == FFD_OK);
        memcpy(s.qd, t.drift, sizeof t.drift);
        s.qd[3] = 0.2; /* and a swinging arm */
        double lin0[2], ang0, lin[2], ang;
        ffd_momentum(&c.body, s.q, s.qd, lin0, &ang0);
        double e0 = ffd_kinetic_energy(&c.body, s.q, s.qd), e_prev = e0;
        int falls = 1;
        const double zero[3] = {0, 0, 0};
        for (int k = 0; k < 2000; k++) {
            CHECK(hilp_step(&s, &c, zero, 0.002) == FFD_OK);
            double e = ffd_kinetic_energy(&c.body, s.q, s.qd);
            if (on && !(e < e_prev)) falls = 0;
            e_prev = e;
        }
        ffd_momentum(&c.body, s.q, s.qd, lin, &ang);
        if (on) {
            CHECK(falls);
            CHECK(e_prev < 0.99 * e0);
            CHECK(hypot(lin[0], lin[1]) < 0.995 * hypot(lin0[0], lin0[1]));
        } else {
            CHECK_NEAR(e_prev, e0, 1e-9 * e0);
            CHECK_NEAR(lin[0], lin0[0], 1e-10);
            CHECK_NEAR(lin[1], lin0[1], 1e-10);
            CHECK_NEAR(ang, ang0, 1e-10);
        }
    }
}

/* Linear momentum under drag alone: dP/dt = -sum_b c_b v_b, with drag only on the chaser here. */
static void test_drag_decay_rate(void)
{
    hilp_config c;
    hilp_config_default(&c);
    c.effects = 0;
    c.drag_N_s_m[0] = 2.0;
    double q0[6];
    paper_initial_q(q0);
    hilp_state s;
    CHECK(hilp_init(&s, &c, q0) == FFD_OK);
    s.qd[0] = 0.01;
    double m = c.body.mass + c.body.link[0].mass + c.body.link[1].mass + c.body.link[2].mass;
    double lin0[2], ang0, lin[2], ang;
    ffd_momentum(&c.body, s.q, s.qd, lin0, &ang0);
    const double zero[3] = {0, 0, 0};
    for (int k = 0; k < 1000; k++)
        CHECK(hilp_step(&s, &c, zero, 0.002) == FFD_OK);
    ffd_momentum(&c.body, s.q, s.qd, lin, &ang);
    /* Only the chaser is braked, so it falls behind the system's CoM (v_ch <= P / m_total) and the
     * momentum decays a little slower than a rigid body's exp(-c t / m_total), never faster; the
     * free arm pulls it along, so the decay stays within 5 % of the rigid one. */
    double rigid = exp(-2.0 * 2.0 / m), r = lin[0] / lin0[0];
    if (!(r >= rigid && 1.0 - r > 0.95 * (1.0 - rigid)))
        fprintf(stderr, "momentum ratio %.6f, rigid body %.6f\n", r, rigid);
    CHECK(r >= rigid && 1.0 - r > 0.95 * (1.0 - rigid));
    CHECK_NEAR(lin[1] / lin0[0], 0.0, 0.01);
}

/* The encoders of the truth read theta + e; the firmware's nominal offset stays. */
static void test_encoder_zero(void)
{
    hilp_uncertainty u;
    hilp_uncertainty_default(&u);
    u.effects = HILP_MM_ENCODER;
    ffd_params p;
    ffd_params_paper(&p);
    hilp_truth t;
    CHECK(hilp_truth_draw(&u, &p, 11, &t) == FFD_OK);
    hilp_config nominal, c;
    hilp_config_default(&nominal);
    nominal.drive[1].direction = -1;
    c = nominal;
    hilp_truth_apply(&t, &c);
    double q0[6];
    paper_initial_q(q0);
    hilp_state s;
    CHECK(hilp_init(&s, &c, q0) == FFD_OK);
    for (int j = 0; j < 3; j++) {
        int32_t pos;
        int16_t vel;
        hilp_measure(&s, &c, j, &pos, &vel);
        const hilp_drive *d = &nominal.drive[j];
        double theta = (double)d->direction * ((double)pos - d->offset_counts) * 2.0 * PI / d->counts_per_rev;
        double step = 2.0 * PI * c.encoder_step_counts / d->counts_per_rev;
        CHECK(fabs(theta - (q0[3 + j] + t.encoder_zero_rad[j])) <= step);
        CHECK(fabs(t.encoder_zero_rad[j]) > step);
    }
}

/* The camera bias is a rigid transform: distances and relative angles stay, the centre moves by (x_b, y_b). */
static void test_camera_bias(void)
{
    hilp_uncertainty u;
    hilp_uncertainty_default(&u);
    ffd_params p;
    ffd_params_paper(&p);
    hilp_truth t;
    CHECK(hilp_truth_draw(&u, &p, 5, &t) == FFD_OK);
    const double centre[2] = {1.35, 0.55};
    double a[3] = {0.2, 0.7, 0.1}, b[3] = {1.3, 0.6, -1.5}, c0[3] = {1.35, 0.55, 0.0};
    double sa[3], sb[3], sc[3];
    hilp_camera_bias(&t, centre, a, sa);
    hilp_camera_bias(&t, centre, b, sb);
    hilp_camera_bias(&t, centre, c0, sc);
    CHECK_NEAR(hypot(sa[0] - sb[0], sa[1] - sb[1]), hypot(a[0] - b[0], a[1] - b[1]), 1e-14);
    CHECK_NEAR(ffd_wrap_angle(sa[2] - sb[2]), a[2] - b[2], 1e-14);
    CHECK_NEAR(sc[0] - c0[0], t.vision_bias[0], 1e-15);
    CHECK_NEAR(sc[1] - c0[1], t.vision_bias[1], 1e-15);
    CHECK_NEAR(sc[2], t.vision_bias[2], 1e-15);
    /* Seen by the biased camera, the encoders agree: FK from the seen chaser pose lands on the seen gripper. */
    double q[6], g[3], ch[3], sg[3], sch[3], fk[3];
    paper_initial_q(q);
    ffd_gripper_pose(&p, q, g);
    ch[0] = q[0];
    ch[1] = q[1];
    ch[2] = q[2];
    hilp_camera_bias(&t, centre, g, sg);
    hilp_camera_bias(&t, centre, ch, sch);
    double qs[6] = {sch[0], sch[1], sch[2], q[3], q[4], q[5]};
    ffd_gripper_pose(&p, qs, fk);
    CHECK_NEAR(fk[0], sg[0], 1e-12);
    CHECK_NEAR(fk[1], sg[1], 1e-12);
    CHECK_NEAR(ffd_wrap_angle(fk[2] - sg[2]), 0.0, 1e-12);
}

static void test_rng(void)
{
    uint64_t st = 99;
    double sum = 0, sum2 = 0, umin = 1, umax = 0;
    const int n = 20000;
    for (int i = 0; i < n; i++) {
        double x = hilp_rng_normal(&st);
        sum += x;
        sum2 += x * x;
        double v = hilp_rng_uniform(&st);
        if (v < umin) umin = v;
        if (v > umax) umax = v;
    }
    CHECK(fabs(sum / n) < 0.03);
    CHECK(fabs(sum2 / n - 1.0) < 0.04);
    CHECK(umin >= 0.0 && umin < 0.001 && umax < 1.0 && umax > 0.999);
}

int main(void)
{
    test_names_and_check();
    test_draws_bounded_and_seeded();
    test_switches_independent();
    test_zero_is_nominal();
    test_drag_power();
    test_drag_dissipates();
    test_drag_decay_rate();
    test_encoder_zero();
    test_camera_bias();
    test_rng();
    return CTEST_END("test_mismatch");
}
