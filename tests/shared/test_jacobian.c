/* test_jacobian.c - zero-momentum chaser reaction and dynamic Jacobians against finite differences of the constrained motion. */
#include <stdio.h>

#include "ctest.h"
#include "ffd.h"
#include "testutil.h"

CTEST_STATE;

/* One RK4 step of the free-floating kinematics q' = [chaser_velocity(q, dtheta); dtheta]. */
static int constrained_step(const ffd_params *p, const double q[6], const double dtheta[3], double h, double out[6])
{
    double k[4][6], qs[6];
    static const double stage[4] = {0.0, 0.5, 0.5, 1.0};
    for (int s = 0; s < 4; s++) {
        for (int i = 0; i < 6; i++)
            qs[i] = s == 0 ? q[i] : q[i] + stage[s] * h * k[s - 1][i];
        if (ffd_chaser_velocity(p, qs, dtheta, k[s]) != FFD_OK) return 0;
        for (int j = 0; j < 3; j++)
            k[s][3 + j] = dtheta[j];
    }
    for (int i = 0; i < 6; i++)
        out[i] = q[i] + h / 6.0 * (k[0][i] + 2.0 * k[1][i] + 2.0 * k[2][i] + k[3][i]);
    return 1;
}

/* Point s metres along link `link` from its joint, from the joint positions alone. */
static void link_point(const ffd_params *p, const double q[6], int link, double s, double out[2])
{
    double pts[8];
    ffd_joint_positions(p, q, pts);
    const double *a = &pts[2 * (link - 1)], *b = &pts[2 * link];
    const double L = p->link[link - 1].length;
    out[0] = a[0] + s / L * (b[0] - a[0]);
    out[1] = a[1] + s / L * (b[1] - a[1]);
}

/* Velocity of body b's CoM along qd by a fourth-order central difference of positions. */
static void body_velocity_fd(const ffd_params *p, const double q[6], const double qd[6], int b, double v[2])
{
    const double e = 1e-3, w[4] = {1.0, -8.0, 8.0, -1.0}, k[4] = {-2.0, -1.0, 1.0, 2.0};
    v[0] = v[1] = 0.0;
    for (int n = 0; n < 4; n++) {
        double qs[6], r[2];
        for (int i = 0; i < 6; i++)
            qs[i] = q[i] + k[n] * e * qd[i];
        (void)ffd_body_com(p, qs, b, r);
        v[0] += w[n] * r[0] / (12.0 * e);
        v[1] += w[n] * r[1] / (12.0 * e);
    }
}

/* Linear and angular momentum (about the origin) from positions only. */
static void momentum_fd(const ffd_params *p, const double q[6], const double qd[6], double lin[2], double *ang)
{
    lin[0] = lin[1] = *ang = 0.0;
    for (int b = 0; b < 4; b++) {
        double r[2], v[2];
        (void)ffd_body_com(p, q, b, r);
        body_velocity_fd(p, q, qd, b, v);
        const double m = b == 0 ? p->mass : p->link[b - 1].mass;
        const double I = b == 0 ? p->inertia : p->link[b - 1].inertia;
        double rate = qd[2];
        for (int j = 1; j <= b; j++)
            rate += qd[2 + j];
        lin[0] += m * v[0];
        lin[1] += m * v[1];
        *ang += m * (r[0] * v[1] - r[1] * v[0]) + I * rate;
    }
}

int main(void)
{
    ffd_params p;
    ffd_params_paper(&p);
    uint64_t s = 5;
    const double eps = 1e-4;
    double worst_jd = 0.0, worst_pt = 0.0, worst_mom = 0.0;
    for (int trial = 0; trial < 200; trial++) {
        double q[6], JD[9];
        rnd_config(&s, q);
        CHECK(ffd_dynamic_jacobian(&p, q, JD) == FFD_OK);

        /* The chaser reaction keeps zero linear and angular momentum, measured
         * from body positions only (not through the Jacobian code). */
        double dth[3], vch[3];
        for (int j = 0; j < 3; j++)
            dth[j] = rnd_uniform(&s, -1.0, 1.0);
        CHECK(ffd_chaser_velocity(&p, q, dth, vch) == FFD_OK);
        const double qd[6] = {vch[0], vch[1], vch[2], dth[0], dth[1], dth[2]};
        double lin[2], ang;
        momentum_fd(&p, q, qd, lin, &ang);
        worst_mom = fmax(worst_mom, fmax(hypot(lin[0], lin[1]), fabs(ang)));

        for (int j = 0; j < 3; j++) {
            double e[3] = {0, 0, 0}, qa[6], qb[6], pa[3], pb[3];
            e[j] = 1.0;
            CHECK(constrained_step(&p, q, e, eps, qa));
            CHECK(constrained_step(&p, q, e, -eps, qb));
            ffd_gripper_pose(&p, qa, pa);
            ffd_gripper_pose(&p, qb, pb);
            for (int r = 0; r < 3; r++)
                worst_jd = fmax(worst_jd, fabs((pa[r] - pb[r]) / (2 * eps) - JD[r * 3 + j]));
        }
        for (int link = 1; link <= 3; link++) {
            const double sl = rnd_uniform(&s, 0.0, p.link[link - 1].length);
            double J[6];
            CHECK(ffd_point_dynamic_jacobian(&p, q, link, sl, J) == FFD_OK);
            for (int j = 0; j < 3; j++) {
                if (j >= link) {
                    CHECK(J[j] == 0.0 && J[3 + j] == 0.0);
                    continue;
                }
                double e[3] = {0, 0, 0}, qa[6], qb[6], pa[2], pb[2];
                e[j] = 1.0;
                CHECK(constrained_step(&p, q, e, eps, qa));
                CHECK(constrained_step(&p, q, e, -eps, qb));
                link_point(&p, qa, link, sl, pa);
                link_point(&p, qb, link, sl, pb);
                for (int r = 0; r < 2; r++)
                    worst_pt = fmax(worst_pt, fabs((pa[r] - pb[r]) / (2 * eps) - J[r * 3 + j]));
            }
        }
    }
    /* A rigid move of the context equals a context prepared from a new M(q) at the moved chaser. */
    double worst_move = 0.0;
    for (int trial = 0; trial < 100; trial++) {
        double q[6], d[3], qm[6];
        rnd_config(&s, q);
        d[0] = rnd_uniform(&s, -0.5, 0.5);
        d[1] = rnd_uniform(&s, -0.5, 0.5);
        d[2] = rnd_uniform(&s, -M_PI, M_PI);
        for (int i = 0; i < 6; i++)
            qm[i] = q[i] + (i < 3 ? d[i] : 0.0);
        ffd_zero_momentum z, zm;
        CHECK(ffd_zero_momentum_prepare(&p, q, &z) == FFD_OK);
        CHECK(ffd_zero_momentum_prepare(&p, qm, &zm) == FFD_OK);
        ffd_zero_momentum_move(&z, d);
        for (int i = 0; i < 9; i++)
            worst_move = fmax(worst_move, fabs(z.reaction[i] - zm.reaction[i]));
        for (int i = 0; i < 8; i++)
            worst_move = fmax(worst_move, fabs(z.pts[i] - zm.pts[i]));
        worst_move = fmax(worst_move, fmax(fabs(z.chaser[0] - zm.chaser[0]), fabs(z.chaser[1] - zm.chaser[1])));
    }
    printf("  rigid move of the zero-momentum context vs a new M(q): worst %.2e\n", worst_move);
    CHECK(worst_move < 1e-12);

    printf("  J_D vs constrained finite differences: worst %.2e; point Jacobians: %.2e; momentum residual %.2e\n",
           worst_jd, worst_pt, worst_mom);
    CHECK(worst_jd < 1e-7);
    CHECK(worst_pt < 1e-7);
    CHECK(worst_mom < 1e-8);

    /* The gripper rotation row differs from the fixed-base [1 1 1] because the chaser turns back. */
    double q[6], JD[9];
    paper_initial_q(q);
    CHECK(ffd_dynamic_jacobian(&p, q, JD) == FFD_OK);
    CHECK(JD[6] < 1.0 && JD[7] < 1.0 && JD[8] < 1.0);

    double J[6];
    CHECK(ffd_point_dynamic_jacobian(&p, q, 0, 0.1, J) == FFD_BAD_ARG);
    CHECK(ffd_point_dynamic_jacobian(&p, q, 4, 0.1, J) == FFD_BAD_ARG);
    CHECK(ffd_point_dynamic_jacobian(&p, q, 2, NAN, J) == FFD_BAD_ARG);
    return CTEST_END("test_jacobian");
}
