/* test_fw_control.c - eq. (23) control law, pose estimator and closed-loop tracking of the core on the simulated plant. */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "control.h"
#include "ctest.h"
#include "fw_sim.h"

CTEST_STATE;

static void test_law_identity(void)
{
    /* J_D dtheta_cmd must reproduce the commanded gripper velocity g_c e + v_ref (eq. 23). */
    ffd_params p;
    ffd_params_paper(&p);
    double q[6];
    paper_initial_q(q);
    double pose[3], ref[3], vref[3] = {0.01, -0.02, 0.03}, w[3], cond, err[3], JD[9];
    ffd_gripper_pose(&p, q, pose);
    ref[0] = pose[0] + 0.01;
    ref[1] = pose[1] - 0.005;
    ref[2] = pose[2] + 0.02;
    CHECK(fw_control_law(&p, q, pose, ref, vref, 2.0, 1, 100.0, w, &cond, err) == FFD_OK);
    CHECK(ffd_dynamic_jacobian(&p, q, JD) == FFD_OK);
    for (int r = 0; r < 3; r++) {
        double v = JD[3 * r] * w[0] + JD[3 * r + 1] * w[1] + JD[3 * r + 2] * w[2];
        CHECK_NEAR(v, 2.0 * err[r] + vref[r], 1e-12);
    }
    CHECK_NEAR(err[0], 0.01, 1e-15);
    CHECK_NEAR(err[2], 0.02, 1e-15);
    CHECK_NEAR(cond, ffd_cond3(JD), 1e-12);
    CHECK(cond > 5.0 && cond < 20.0);
    /* feed-forward off: only the proportional part */
    double w0[3];
    CHECK(fw_control_law(&p, q, pose, ref, vref, 2.0, 0, 100.0, w0, &cond, err) == FFD_OK);
    for (int r = 0; r < 3; r++) {
        double v = JD[3 * r] * w0[0] + JD[3 * r + 1] * w0[1] + JD[3 * r + 2] * w0[2];
        CHECK_NEAR(v, 2.0 * err[r], 1e-12);
    }
    /* zero error, zero reference velocity: zero joint rates */
    CHECK(fw_control_law(&p, q, pose, pose, (double[3]){0, 0, 0}, 2.0, 1, 100.0, w, &cond, err) == FFD_OK);
    CHECK(w[0] == 0.0 && w[1] == 0.0 && w[2] == 0.0);
}

static void test_law_wrap_singular_nonfinite(void)
{
    ffd_params p;
    ffd_params_paper(&p);
    double q[6], pose[3], ref[3], v0[3] = {0, 0, 0}, w[3], cond, err[3];
    paper_initial_q(q);
    ffd_gripper_pose(&p, q, pose);
    memcpy(ref, pose, sizeof ref);
    /* orientation error across +-pi is the short way round */
    pose[2] = 3.1;
    ref[2] = -3.1;
    CHECK(fw_control_law(&p, q, pose, ref, v0, 1.0, 1, 100.0, w, &cond, err) == FFD_OK);
    CHECK_NEAR(err[2], 2.0 * 3.14159265358979323846 - 6.2, 1e-12);
    CHECK_NEAR(ffd_wrap_angle(3.0 * 3.14159265358979323846), 3.14159265358979323846, 1e-12);
    CHECK_NEAR(ffd_wrap_angle(-0.5), -0.5, 0);
    /* near the dynamic singularity theta2 = -3 rad, cond(J_D) ~ 990 > 100 */
    q[4] = -3.0;
    w[0] = 1.0;
    CHECK(fw_control_law(&p, q, pose, ref, v0, 1.0, 1, 100.0, w, &cond, err) == FFD_SINGULAR);
    CHECK(cond > 100.0);
    CHECK(w[0] == 0.0 && w[1] == 0.0 && w[2] == 0.0);
    /* the same with a looser limit passes */
    CHECK(fw_control_law(&p, q, pose, ref, v0, 1.0, 1, 2000.0, w, &cond, err) == FFD_OK);
    /* non-finite measurement */
    paper_initial_q(q);
    pose[0] = NAN;
    CHECK(fw_control_law(&p, q, pose, ref, v0, 1.0, 1, 100.0, w, &cond, err) == FFD_NONFINITE);
    pose[0] = 1e308;
    CHECK(fw_control_law(&p, q, pose, ref, v0, 4.0, 1, 100.0, w, &cond, err) == FFD_NONFINITE);
}

static void test_estimator(void)
{
    /* Propagation from encoders + zero momentum follows the true free-floating motion. */
    ffd_params p;
    ffd_params_paper(&p);
    double q[6], g[3];
    paper_initial_q(q);
    ffd_gripper_pose(&p, q, g);
    fw_estimator e;
    memset(&e, 0, sizeof e);
    double dth[3] = {0, 0, 0};
    ffd_zero_momentum z;
    CHECK(fw_estimator_propagate(&e, &p, q + 3, dth, 0.002, &z) == FFD_BAD_ARG);
    fw_estimator ez = e;
    CHECK(fw_estimator_fix(&ez, &p, g, q, q + 3, &z, 0) == FFD_OK);
    CHECK(fw_estimator_fix(&e, &p, g, q, q + 3, NULL, 0) == FFD_OK);
    for (int i = 0; i < 3; i++)
        CHECK(ez.fk_fix[i] == e.fk_fix[i]); /* the context's gripper is the kinematic one */
    /* joint rates (0.2, -0.3, 0.25) rad/s with zero momentum, 0.2 s = 100 cycles without vision */
    double w[3] = {0.2, -0.3, 0.25}, vch[3];
    int ok = 1;
    for (int k = 0; k < 100; k++) {
        /* the true system: joints at w, chaser by zero momentum, integrated with the midpoint rule */
        ok &= ffd_chaser_velocity(&p, q, w, vch) == FFD_OK;
        double qm[6], vm[3];
        memcpy(qm, q, sizeof qm);
        for (int i = 0; i < 3; i++)
            qm[i] += 0.001 * vch[i];
        for (int i = 0; i < 3; i++)
            qm[3 + i] += 0.001 * w[i];
        ok &= ffd_chaser_velocity(&p, qm, w, vm) == FFD_OK;
        for (int i = 0; i < 3; i++)
            q[i] += 0.002 * vm[i];
        for (int i = 0; i < 3; i++)
            q[3 + i] += 0.002 * w[i];
        ok &= fw_estimator_propagate(&e, &p, q + 3, w, 0.002, &z) == FFD_OK;
    }
    CHECK(ok);
    /* z is the context of the propagated estimate: its J_D is the one of a new M(q) there. */
    double qe[6], JD[9], JDz[9];
    ffd_q_from_pose(e.chaser, q + 3, qe);
    CHECK(ffd_dynamic_jacobian(&p, qe, JD) == FFD_OK);
    ffd_zero_momentum_dynamic_jacobian(&z, JDz);
    for (int i = 0; i < 9; i++)
        CHECK_NEAR(JDz[i], JD[i], 1e-12);
    ffd_gripper_pose(&p, q, g);
    CHECK_NEAR(e.gripper[0], g[0], 5e-4);
    CHECK_NEAR(e.gripper[1], g[1], 5e-4);
    CHECK_NEAR(e.gripper[2], g[2], 5e-4);
    CHECK_NEAR(e.chaser[0], q[0], 5e-4);
    CHECK_NEAR(e.chaser[2], q[2], 5e-4);
    /* the chaser really moved (the reaction is not negligible) */
    CHECK(fabs(q[2]) > 1e-3);
    /* a fix at a chaser pose off the estimate: the propagated context moved there is the context
     * of a new M(q) at the seen pose */
    const double seen_ch[3] = {q[0] + 0.003, q[1] - 0.002, q[2] + 0.01};
    fw_estimator moved = e, fresh = e;
    ffd_zero_momentum zf;
    CHECK(fw_estimator_fix(&moved, &p, g, seen_ch, q + 3, &z, 1) == FFD_OK);
    CHECK(fw_estimator_fix(&fresh, &p, g, seen_ch, q + 3, &zf, 0) == FFD_OK);
    ffd_zero_momentum_dynamic_jacobian(&z, JDz);
    ffd_zero_momentum_dynamic_jacobian(&zf, JD);
    for (int i = 0; i < 9; i++)
        CHECK_NEAR(JDz[i], JD[i], 1e-12);
    for (int i = 0; i < 8; i++)
        CHECK_NEAR(z.pts[i], zf.pts[i], 1e-12);
    for (int i = 0; i < 3; i++)
        CHECK_NEAR(moved.fk_fix[i], fresh.fk_fix[i], 1e-12);
}

/* Drift observer: the camera sees the gripper move at a constant velocity the joints (at rest) do
 * not explain. With exact 50 Hz fixes the drift converges to it with the time constant; with
 * noisy ones (+-0.3 mm, +-0.3 mrad uniform) it ends within the observer's noise; the propagation
 * between fixes moves by it; with the observer off it stays 0. */
static void test_drift_observer(void)
{
    ffd_params p;
    ffd_params_paper(&p);
    double q[6], g0[3];
    paper_initial_q(q);
    ffd_gripper_pose(&p, q, g0);
    const double v[3] = {0.002, -0.0015, 0.0017}; /* m/s, m/s, rad/s */
    const double dt = 0.002, zero[3] = {0, 0, 0};
    uint64_t rng = 12345;
    ffd_zero_momentum z;
    for (int run = 0; run < 3; run++) { /* off, exact fixes (tau 1 s), noisy fixes (tau 2 s) */
        fw_estimator e;
        memset(&e, 0, sizeof e);
        e.drift_tau_s = run == 0 ? 0.0 : (double)run;
        const double noise = run == 2 ? 0.6e-3 : 0.0;
        int ok = 1;
        double left_at_tau[3] = {0, 0, 0}, gap = 0.0;
        for (int k = 0; k <= 10000; k++) { /* 20 s, a fix every 10th cycle */
            double t = k * dt;
            if (k > 0) ok &= fw_estimator_propagate(&e, &p, q + 3, zero, dt, &z) == FFD_OK;
            if (k % 10 == 0) {
                double seen[3];
                for (int i = 0; i < 3; i++) {
                    rng = rng * 6364136223846793005ull + 1442695040888963407ull;
                    seen[i] = g0[i] + v[i] * t + noise * ((double)(rng >> 11) / 9007199254740992.0 - 0.5);
                }
                if (k == 9990) gap = fabs(e.gripper[0] - (g0[0] + v[0] * t)); /* propagated 18 ms */
                ok &= fw_estimator_fix(&e, &p, seen, q, q + 3, NULL, 0) == FFD_OK;
                if (k == 500)
                    for (int i = 0; i < 3; i++)
                        left_at_tau[i] = (v[i] - e.drift[i]) / v[i];
            }
        }
        CHECK(ok);
        for (int i = 0; i < 3; i++) {
            if (run == 0) {
                CHECK(e.drift[i] == 0.0);
            } else if (run == 1) {
                CHECK(left_at_tau[i] > 0.3 && left_at_tau[i] < 0.45); /* e^-1 left after one time constant */
                CHECK_NEAR(e.drift[i], v[i], 1e-9);
            } else {
                CHECK_NEAR(e.drift[i], v[i], 4e-4); /* noise 0.17 mm/s / tau, sigma about 0.1 mm/s */
            }
        }
        if (run == 1) CHECK(gap < 1e-9);
        if (run == 2) CHECK(gap < 1e-3);
    }
}

/* Decoupled damping: with the damping parts d alone the joint accelerations H*^-1 tau are those of
 * separate joints, d_j / H*_jj; stiffness and integral parts (u - d) pass unchanged; clipping is
 * reported per joint; a bad inertia leaves tau = u. */
static void test_joint_decouple(void)
{
    ffd_zero_momentum z;
    CHECK(paper_initial_context(&z) == FFD_OK);
    const double *H = z.joint_inertia, big[3] = {1e9, 1e9, 1e9};
    CHECK(fabs(H[1]) > 0.2 * H[0]); /* the paper's arm is strongly coupled */
    double d[3] = {0.7, -0.4, 0.2}, tau[3], acc[3], Hinv[9], cond;
    CHECK(fw_joint_decouple(H, d, d, big, tau) == 0u);
    CHECK(ffd_inv3_cond(H, Hinv, &cond) == FFD_OK);
    for (int i = 0; i < 3; i++) {
        acc[i] = Hinv[3 * i] * tau[0] + Hinv[3 * i + 1] * tau[1] + Hinv[3 * i + 2] * tau[2];
        CHECK_NEAR(acc[i], d[i] / H[4 * i], 1e-9);
    }
    const double u[3] = {1.5, -0.5, 0.3}, none[3] = {0, 0, 0};
    CHECK(fw_joint_decouple(H, u, none, big, tau) == 0u);
    for (int i = 0; i < 3; i++)
        CHECK(tau[i] == u[i]);
    const double lim[3] = {1.0, 1.0, 1.0};
    CHECK(fw_joint_decouple(H, u, none, lim, tau) == 1u && tau[0] == 1.0 && tau[1] == -0.5);
    double Hbad[9];
    memcpy(Hbad, H, sizeof Hbad);
    Hbad[4] = 0.0;
    CHECK(fw_joint_decouple(Hbad, u, d, big, tau) == 0u && tau[0] == u[0] && tau[1] == u[1] && tau[2] == u[2]);
}

/* Closed loop: core + simulated drives + free-floating plant. Returns RMS and final gripper errors. */
static int closed_loop(int feedforward, double *rms_m, double *final_m, double *final_psi)
{
    static struct sim s;
    if (sim_init(&s) != 0) return -1;
    s.cfg.feedforward = feedforward;
    int r = sim_boot_and_run(&s);
    if (r != 0) return r;
    double sum = 0.0;
    int n = 0;
    while (s.core.state == FW_STATE_RUNNING || s.core.state == FW_STATE_HOLDING) {
        sim_step(&s);
        if (s.core.state == FW_STATE_RUNNING) {
            double g[3];
            ffd_gripper_pose(&s.p, s.q, g);
            double ex = traj_value(s.traj, s.core.sample, TRAJ_COL_X) - g[0];
            double ey = traj_value(s.traj, s.core.sample, TRAJ_COL_Y) - g[1];
            sum += ex * ex + ey * ey;
            n++;
        }
        if (n > 10000) break;
    }
    double g[3];
    ffd_gripper_pose(&s.p, s.q, g);
    uint32_t last = s.traj_count - 1;
    *final_m = hypot(traj_value(s.traj, last, TRAJ_COL_X) - g[0], traj_value(s.traj, last, TRAJ_COL_Y) - g[1]);
    *final_psi = fabs(ffd_wrap_angle(traj_value(s.traj, last, TRAJ_COL_PSI) - g[2]));
    *rms_m = sqrt(sum / (n ? n : 1));
    int state = s.core.state, faults = (int)s.core.faults;
    if (sim_run_until(&s, FW_STATE_IDLE, 200) < 0) state = -1;
    sim_free(&s);
    printf("closed loop feedforward=%d: %d cycles, rms %.3g mm, final %.3g mm %.3g deg, state %d faults 0x%x\n",
           feedforward, n, *rms_m * 1e3, *final_m * 1e3, *final_psi / SIM_DEG, state, faults);
    return faults ? -10 : 0;
}

static void test_closed_loop(void)
{
    double rms1, fin1, psi1, rms0, fin0, psi0;
    CHECK(closed_loop(1, &rms1, &fin1, &psi1) == 0);
    CHECK(closed_loop(0, &rms0, &fin0, &psi0) == 0);
    CHECK(rms1 < 2e-3); /* with feed-forward: mm-level tracking */
    CHECK(fin1 < 1e-3); /* after the hold */
    CHECK(psi1 < 0.2 * SIM_DEG);
    CHECK(fin0 < 2e-3);
    CHECK(rms1 < 0.5 * rms0); /* feed-forward removes the proportional law's lag */
}

int main(void)
{
    test_law_identity();
    test_law_wrap_singular_nonfinite();
    test_estimator();
    test_drift_observer();
    test_joint_decouple();
    test_closed_loop();
    return CTEST_END("test_fw_control");
}
