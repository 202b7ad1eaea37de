/* test_plant.c - unit tests of the HIL plant core (hil/plant): scaling, effects and their switches, conservation laws, sub-stepping. */
#include <math.h>
#include <stdio.h>
#include <string.h>
#include <time.h>

#include "ctest.h"
#include "paper.h"
#include "plant.h"

CTEST_STATE;

static const double PI = 3.14159265358979323846;

static void momentum(const hilp_config *c, const hilp_state *s, double lin[2], double *ang)
{
    ffd_momentum(&c->body, s->q, s->qd, lin, ang);
}

/* The default plant with only the given effects (HILP_ALL_EFFECTS: all of them), at rest at the
 * paper's initial configuration q. */
static void start(hilp_config *c, hilp_state *s, double q[6], unsigned effects)
{
    hilp_config_default(c);
    c->effects = effects;
    paper_initial_q(q);
    CHECK(hilp_init(s, c, q) == FFD_OK);
}

static void test_config(void)
{
    hilp_config c;
    hilp_config_default(&c);
    CHECK(hilp_config_check(&c) == FFD_OK);
    CHECK(c.effects == HILP_ALL_EFFECTS);
    hilp_config b = c;
    b.drive[1].direction = 0;
    CHECK(hilp_config_check(&b) == FFD_BAD_ARG);
    b = c;
    b.encoder_step_counts = 0;
    CHECK(hilp_config_check(&b) == FFD_BAD_ARG);
    b = c;
    b.friction_vel_rad_s = 0.0;
    CHECK(hilp_config_check(&b) == FFD_BAD_ARG);
    b = c;
    b.effects = 64;
    CHECK(hilp_config_check(&b) == FFD_BAD_ARG);
    hilp_state s;
    double q[6];
    paper_initial_q(q);
    CHECK(hilp_init(&s, &b, q) == FFD_BAD_ARG);
    CHECK(hilp_init(&s, &c, q) == FFD_OK);
    CHECK(s.inertia_min > 0.001 && s.inertia_min < 1.0);
}

static void test_torque_scaling(void)
{
    hilp_config c;
    hilp_config_default(&c);
    /* G 100 x T_r 0.1 N m = 10 N m rated at the joint: 1000 per mille = 10 N m (docs/can.md section 4). */
    CHECK_NEAR(hilp_torque_of_target(&c, 0, 1000), 10.0, 1e-12);
    CHECK_NEAR(hilp_torque_of_target(&c, 2, -1), -0.01, 1e-12);
    CHECK(hilp_target_of_torque(&c, 1, 1.234) == 123);
    CHECK(hilp_target_of_torque(&c, 1, 1e9) == 32767);
    CHECK(hilp_target_of_torque(&c, 1, -1e9) == -32767);
    c.drive[1].direction = -1;
    CHECK(hilp_target_of_torque(&c, 1, 1.234) == -123);
    CHECK_NEAR(hilp_torque_of_target(&c, 1, -123), 1.23, 1e-12);
    for (int t = -3000; t <= 3000; t += 7)
        if (hilp_target_of_torque(&c, 1, hilp_torque_of_target(&c, 1, t)) != t) CHECK(0);
}

static void test_encoder(void)
{
    hilp_config c;
    hilp_config_default(&c);
    hilp_state s;
    double q[6] = {0, 0, 0, 1.0, -0.5, 0};
    CHECK(hilp_init(&s, &c, q) == FFD_OK);
    s.qd[3] = 1.0;
    s.qd[4] = -0.01;
    int32_t pos;
    int16_t vel;
    hilp_measure(&s, &c, 0, &pos, &vel);
    double raw = 524288.0 / (2.0 * PI);
    CHECK(pos == (int32_t)(floor(raw / 4.0) * 4.0));
    CHECK(pos % 4 == 0);
    CHECK(vel == 955); /* 1 rad/s x 100 x 60 / 2 pi = 954.93 motor rpm */
    hilp_measure(&s, &c, 1, &pos, &vel);
    CHECK(pos == (int32_t)(floor(-0.5 * raw / 4.0) * 4.0));
    CHECK(vel == -10); /* -9.549 rpm */
    c.effects &= ~(unsigned)HILP_ENCODER_STEP;
    hilp_measure(&s, &c, 1, &pos, &vel);
    CHECK(pos == (int32_t)floor(-0.5 * raw));
    c.drive[1].direction = -1;
    c.drive[1].offset_counts = 1000.0;
    hilp_measure(&s, &c, 1, &pos, &vel);
    CHECK(pos == (int32_t)floor(1000.0 + 0.5 * raw));
    CHECK(vel == 10);
    s.qd[4] = 1e6; /* saturation */
    hilp_measure(&s, &c, 1, &pos, &vel);
    CHECK(vel == -32767);
}

static void test_rest_stays_at_rest(void)
{
    hilp_config c;
    hilp_state s;
    double q[6];
    start(&c, &s, q, HILP_ALL_EFFECTS & ~(unsigned)HILP_TILT);
    double zero[3] = {0, 0, 0};
    for (int i = 0; i < 500; i++)
        CHECK(hilp_step(&s, &c, zero, 0.002) == FFD_OK);
    for (int i = 0; i < 6; i++) {
        CHECK(s.q[i] == q[i]);
        CHECK(s.qd[i] == 0.0);
    }
    CHECK_NEAR(s.t, 1.0, 1e-9);
}

/* Joint torques and friction are internal: with the table level, momentum stays zero (section 2). */
static void test_momentum_conserved(void)
{
    hilp_config c;
    hilp_state s;
    double q[6];
    start(&c, &s, q, HILP_ALL_EFFECTS & ~(unsigned)HILP_TILT);
    double com0[2], com1[2];
    ffd_system_com(&c.body, s.q, com0);
    double worst = 0.0;
    for (int k = 0; k < 1000; k++) {
        double t = 0.002 * k;
        /* Joint rates of a few 0.1 rad/s, as in the paper's manoeuvre. */
        double tau[3] = {0.3 * sin(2.0 * t), -0.25 * cos(1.3 * t), 0.15 * sin(0.7 * t)};
        CHECK(hilp_step(&s, &c, tau, 0.002) == FFD_OK);
        double lin[2], ang;
        momentum(&c, &s, lin, &ang);
        worst = fmax(worst, fmax(fabs(lin[0]), fmax(fabs(lin[1]), fabs(ang))));
    }
    /* RK4 conserves only linear invariants; momentum is nonlinear in q, so it drifts by the
     * truncation error (2 ms steps through the friction's steep tanh near zero rate). */
    printf("test_hil_plant: momentum drift over 2 s: %.2e, inertia_min %.4f kg m^2, rates %.2f %.2f %.2f rad/s\n",
           worst, s.inertia_min, s.qd[3], s.qd[4], s.qd[5]);
    CHECK(worst < 1e-8);
    ffd_system_com(&c.body, s.q, com1);
    CHECK_NEAR(com1[0], com0[0], 1e-8);
    CHECK_NEAR(com1[1], com0[1], 1e-8);
    CHECK(fabs(s.q[3] - q[3]) > 0.01); /* it did move */
}

/* The tilt's constant force: the system's linear momentum grows as F t in its direction. */
static void test_tilt(void)
{
    hilp_config c;
    hilp_state s;
    double q[6];
    start(&c, &s, q, HILP_TILT);
    double zero[3] = {0, 0, 0};
    for (int k = 0; k < 1000; k++)
        hilp_step(&s, &c, zero, 0.002);
    double lin[2], ang;
    momentum(&c, &s, lin, &ang);
    CHECK_NEAR(lin[0], 0.003 * 2.0 * cos(PI / 6.0), 1e-9);
    CHECK_NEAR(lin[1], 0.003 * 2.0 * sin(PI / 6.0), 1e-9);
}

static void test_lag_and_limit(void)
{
    hilp_config c;
    hilp_state s;
    double q[6];
    start(&c, &s, q, HILP_CURRENT_LAG | HILP_TORQUE_LIMIT);
    double tau[3] = {1.0, -9.0, 0.0};
    CHECK(hilp_step(&s, &c, tau, 0.002) == FFD_OK);
    CHECK_NEAR(s.tau[0], 1.0 - exp(-1.0), 1e-12);
    CHECK_NEAR(s.tau_cmd[1], -4.0, 0.0);
    CHECK_NEAR(s.tau[1], -4.0 * (1.0 - exp(-1.0)), 1e-12);
    for (int k = 0; k < 20; k++)
        hilp_step(&s, &c, tau, 0.002);
    CHECK_NEAR(s.tau[0], 1.0, 1e-8);
    /* Switched off: the torque is there at once, and unlimited. */
    c.effects = 0;
    CHECK(hilp_init(&s, &c, q) == FFD_OK);
    CHECK(hilp_step(&s, &c, tau, 0.002) == FFD_OK);
    CHECK(s.tau[0] == 1.0 && s.tau[1] == -9.0);
}

static double kinetic(const hilp_config *c, const hilp_state *s)
{
    return ffd_kinetic_energy(&c->body, s->q, s->qd);
}

static void test_friction_dissipates(void)
{
    hilp_config c;
    hilp_state s;
    double q[6];
    start(&c, &s, q, HILP_FRICTION);
    /* Joint rates with the chaser's zero-momentum reaction, so momentum is zero as in the rig. */
    double dth[3] = {0.2, -0.3, 0.1}, ch[3];
    CHECK(ffd_chaser_velocity(&c.body, s.q, dth, ch) == FFD_OK);
    double qd[6] = {ch[0], ch[1], ch[2], dth[0], dth[1], dth[2]};
    memcpy(s.qd, qd, sizeof qd);
    double zero[3] = {0, 0, 0}, e = kinetic(&c, &s), e0 = e;
    int monotone = 1;
    for (int k = 0; k < 1500; k++) {
        hilp_step(&s, &c, zero, 0.002);
        double e1 = kinetic(&c, &s);
        if (e1 > e + 1e-12) monotone = 0;
        e = e1;
    }
    CHECK(monotone);
    CHECK(e < 0.01 * e0);
    /* Without friction the energy stays. */
    c.effects = 0;
    CHECK(hilp_init(&s, &c, q) == FFD_OK);
    memcpy(s.qd, qd, sizeof qd);
    for (int k = 0; k < 500; k++)
        hilp_step(&s, &c, zero, 0.002);
    CHECK_NEAR(kinetic(&c, &s), e0, 1e-9 * e0 + 1e-12);
}

/* Physics depends on nominal time only: one 4 ms step = two 2 ms steps; fine sub-steps agree. */
static void test_substeps(void)
{
    hilp_config c;
    hilp_state a, b, f;
    double q[6];
    start(&c, &a, q, HILP_ALL_EFFECTS);
    b = a;
    double tau[3] = {0.05, -0.03, 0.02};
    for (int k = 0; k < 250; k++) {
        hilp_step(&a, &c, tau, 0.004);
        hilp_step(&b, &c, tau, 0.002);
        hilp_step(&b, &c, tau, 0.002);
    }
    for (int i = 0; i < 6; i++)
        CHECK_NEAR(a.q[i], b.q[i], 1e-12);
    hilp_config fine = c;
    fine.substep_s = 0.00025;
    CHECK(hilp_init(&f, &fine, q) == FFD_OK);
    for (int k = 0; k < 250; k++)
        hilp_step(&f, &fine, tau, 0.004);
    for (int i = 0; i < 6; i++)
        CHECK_NEAR(a.q[i], f.q[i], 1e-7); /* 2 ms vs 0.25 ms sub-steps over 1 s, far below one count */
    CHECK(f.substeps == 16 * 250);
}

static void test_sync(void)
{
    hilp_config c;
    hilp_state s;
    double q[6];
    start(&c, &s, q, HILP_ALL_EFFECTS);
    int16_t target[3] = {100, 100, 100}; /* 1 N m each */
    int enabled[3] = {1, 0, 1};
    int32_t pos[3], pos2[3];
    int16_t vel[3];
    CHECK(hilp_sync(&s, &c, target, enabled, 0.002, pos, vel) == FFD_OK);
    /* Sampled before moving: the readings of the initial state. */
    int32_t p0;
    int16_t v0;
    hilp_state s0;
    CHECK(hilp_init(&s0, &c, q) == FFD_OK);
    hilp_measure(&s0, &c, 0, &p0, &v0);
    CHECK(pos[0] == p0 && vel[0] == 0);
    CHECK(s.tau_cmd[0] == 1.0 && s.tau_cmd[1] == 0.0 && s.tau_cmd[2] == 1.0);
    CHECK(s.syncs == 1);
    for (int k = 0; k < 99; k++)
        hilp_sync(&s, &c, target, enabled, 0.002, pos2, vel);
    CHECK(pos2[0] != pos[0]);
    CHECK_NEAR(s.t, 0.2, 1e-12);
    /* A failing step leaves the state alone. */
    hilp_state before = s;
    CHECK(hilp_sync(&s, &c, target, enabled, -1.0, pos2, vel) == FFD_BAD_ARG);
    CHECK(memcmp(&before, &s, sizeof s) == 0);
}

static void bench(void)
{
    hilp_config c;
    hilp_state s;
    double q[6];
    start(&c, &s, q, HILP_ALL_EFFECTS);
    int16_t target[3] = {20, -10, 5};
    int enabled[3] = {1, 1, 1};
    int32_t pos[3];
    int16_t vel[3];
    struct timespec t0, t1;
    const int n = 2000;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (int k = 0; k < n; k++)
        hilp_sync(&s, &c, target, enabled, 0.002, pos, vel);
    clock_gettime(CLOCK_MONOTONIC, &t1);
    double us = ((double)(t1.tv_sec - t0.tv_sec) * 1e6 + (double)(t1.tv_nsec - t0.tv_nsec) * 1e-3) / n;
    printf("test_hil_plant: hilp_sync (500 Hz SYNC, %ld RK4 sub-steps per SYNC) %.2f us per call\n",
           s.substeps / s.syncs, us);
}

/* A blocked joint (drill): its rate is zeroed by an inelastic lock and stays exactly zero while
 * the others are driven; the lock is internal, so momentum stays conserved (level table). */
static void test_blocked_joint(void)
{
    hilp_config c;
    hilp_state s;
    double q[6];
    start(&c, &s, q, HILP_ALL_EFFECTS & ~(unsigned)HILP_TILT);
    double tau[3] = {0.3, -0.2, 0.1};
    for (int k = 0; k < 100; k++)
        CHECK(hilp_step(&s, &c, tau, 0.002) == FFD_OK);
    CHECK(fabs(s.qd[4]) > 1e-3);
    double lin0[2], ang0;
    momentum(&c, &s, lin0, &ang0);
    double theta1 = s.q[4];
    s.blocked = 2u; /* joint 2 */
    double worst = 0.0;
    for (int k = 0; k < 250; k++) {
        CHECK(hilp_step(&s, &c, tau, 0.002) == FFD_OK);
        CHECK(s.qd[4] == 0.0);
        double lin[2], ang;
        momentum(&c, &s, lin, &ang);
        worst = fmax(worst, fmax(fabs(lin[0]), fmax(fabs(lin[1]), fabs(ang))));
    }
    /* the joint moved only during the first sub-step's lock (its rate is zero from then on) */
    CHECK(fabs(s.q[4] - theta1) < 1e-12);
    CHECK(fabs(s.qd[3]) > 1e-3 && fabs(s.qd[5]) > 1e-3);
    CHECK(fabs(lin0[0]) < 1e-9 && fabs(lin0[1]) < 1e-9 && fabs(ang0) < 1e-9);
    CHECK(worst < 1e-9);
    printf("test_hil_plant: blocked joint: momentum %.2g before, at most %.2g after the lock\n",
           fmax(fabs(lin0[0]), fmax(fabs(lin0[1]), fabs(ang0))), worst);
    /* all three blocked: the arm is one rigid body with the chaser, at rest relative to it */
    s.blocked = 7u;
    CHECK(hilp_step(&s, &c, tau, 0.002) == FFD_OK);
    CHECK(s.qd[3] == 0.0 && s.qd[4] == 0.0 && s.qd[5] == 0.0);
    s.blocked = 0u; /* released: it moves again */
    for (int k = 0; k < 10; k++)
        CHECK(hilp_step(&s, &c, tau, 0.002) == FFD_OK);
    CHECK(fabs(s.qd[4]) > 1e-4);
}

int main(void)
{
    test_config();
    test_torque_scaling();
    test_encoder();
    test_rest_stays_at_rest();
    test_momentum_conserved();
    test_tilt();
    test_lag_and_limit();
    test_friction_dissipates();
    test_substeps();
    test_sync();
    test_blocked_joint();
    bench();
    return CTEST_END("test_hil_plant");
}
