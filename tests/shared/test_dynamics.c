/* test_dynamics.c - M(q) symmetric positive definite, C(q,qd)qd against Christoffel symbols, momentum and energy conservation of RK4. */
#include <stdio.h>

#include "ctest.h"
#include "ffd.h"
#include "testutil.h"

CTEST_STATE;

/* Cholesky factorisation succeeds with positive pivots iff M is SPD. */
static int is_positive_definite(const double M[36])
{
    double L[36] = {0};
    for (int j = 0; j < 6; j++) {
        double d = M[j * 6 + j];
        for (int k = 0; k < j; k++)
            d -= L[j * 6 + k] * L[j * 6 + k];
        if (!(d > 0.0)) return 0;
        L[j * 6 + j] = sqrt(d);
        for (int i = j + 1; i < 6; i++) {
            double v = M[i * 6 + j];
            for (int k = 0; k < j; k++)
                v -= L[i * 6 + k] * L[j * 6 + k];
            L[i * 6 + j] = v / L[j * 6 + j];
        }
    }
    return 1;
}

static void test_mass_matrix(const ffd_params *p)
{
    uint64_t s = 7;
    int spd = 0, symmetric = 0;
    double worst_energy = 0.0;
    for (int trial = 0; trial < 500; trial++) {
        double q[6], M[36];
        rnd_config(&s, q);
        ffd_mass_matrix(p, q, M);
        int sym = 1;
        for (int r = 0; r < 6; r++) {
            for (int c = 0; c < 6; c++)
                sym &= fabs(M[r * 6 + c] - M[c * 6 + r]) <= 1e-13 * (1.0 + fabs(M[r * 6 + c]));
        }
        symmetric += sym;
        spd += is_positive_definite(M);
        /* The chaser block of a free-floating system holds the total mass. */
        double mtot = p->mass;
        for (int i = 0; i < 3; i++)
            mtot += p->link[i].mass;
        CHECK_NEAR(M[0], mtot, 1e-12);
        CHECK_NEAR(M[7], mtot, 1e-12);
        CHECK_NEAR(M[1], 0.0, 1e-12);
        /* 0.5 qd^T M qd against the bodies' kinetic energies, their CoM velocities by central
         * differences of the forward kinematics (independent of how M is formed). */
        double qd[6], qp[6], qm[6], e_m = 0.0, e_b = 0.0;
        const double h = 1e-6;
        for (int i = 0; i < 6; i++)
            qd[i] = rnd_uniform(&s, -1.0, 1.0);
        for (int i = 0; i < 6; i++) {
            qp[i] = q[i] + h * qd[i];
            qm[i] = q[i] - h * qd[i];
            for (int j = 0; j < 6; j++)
                e_m += 0.5 * qd[i] * M[i * 6 + j] * qd[j];
        }
        for (int b = 0; b < FFD_NB; b++) {
            double rp[2], rm[2], rate = qd[2];
            CHECK(ffd_body_com(p, qp, b, rp) == FFD_OK && ffd_body_com(p, qm, b, rm) == FFD_OK);
            for (int j = 1; j <= b; j++)
                rate += qd[2 + j];
            const double vx = (rp[0] - rm[0]) / (2.0 * h), vy = (rp[1] - rm[1]) / (2.0 * h);
            const double m = b == 0 ? p->mass : p->link[b - 1].mass, I = b == 0 ? p->inertia : p->link[b - 1].inertia;
            e_b += 0.5 * m * (vx * vx + vy * vy) + 0.5 * I * rate * rate;
        }
        worst_energy = fmax(worst_energy, fabs(e_m - e_b) / e_b);
    }
    printf("  M(q) against the bodies' kinetic energies: worst relative error %.2e\n", worst_energy);
    CHECK(worst_energy < 1e-8);
    CHECK(symmetric == 500);
    CHECK(spd == 500);
}

/* c_i = sum_jk Gamma_ijk qd_j qd_k, Gamma from central differences of M. */
static void test_coriolis_christoffel(const ffd_params *p)
{
    uint64_t s = 11;
    const double h = 1e-5;
    double worst = 0.0;
    for (int trial = 0; trial < 100; trial++) {
        double q[6], qd[6], dM[6][36], c[6], cf[6] = {0};
        rnd_config(&s, q);
        for (int i = 0; i < 6; i++)
            qd[i] = rnd_uniform(&s, -2.0, 2.0);
        for (int k = 0; k < 6; k++) {
            double qp[6], qm[6], Mp[36], Mm[36];
            for (int i = 0; i < 6; i++)
                qp[i] = qm[i] = q[i];
            qp[k] += h;
            qm[k] -= h;
            ffd_mass_matrix(p, qp, Mp);
            ffd_mass_matrix(p, qm, Mm);
            for (int i = 0; i < 36; i++)
                dM[k][i] = (Mp[i] - Mm[i]) / (2.0 * h);
        }
        for (int i = 0; i < 6; i++) {
            for (int j = 0; j < 6; j++) {
                for (int k = 0; k < 6; k++) {
                    const double gamma = 0.5 * (dM[k][i * 6 + j] + dM[j][i * 6 + k] - dM[i][j * 6 + k]);
                    cf[i] += gamma * qd[j] * qd[k];
                }
            }
        }
        ffd_coriolis(p, q, qd, c);
        double scale = 1e-3;
        for (int i = 0; i < 6; i++)
            scale = fmax(scale, fabs(cf[i]));
        for (int i = 0; i < 6; i++)
            worst = fmax(worst, fabs(c[i] - cf[i]) / scale);
    }
    printf("  Coriolis vs Christoffel (finite differences): worst relative error %.2e\n", worst);
    CHECK(worst < 1e-7);
}

/* Sum of |m v| and |r x m v| + |I phidot| over the bodies: the momentum scale of the motion. */
static void momentum_scale(const ffd_params *p, const double q[6], const double qd[6], double *lin, double *ang)
{
    *lin = *ang = 0.0;
    for (int b = 0; b < 4; b++) {
        /* Velocity of body b's CoM by a tiny forward step along qd. */
        double r0[2], r1[2], q1[6];
        const double e = 1e-7;
        for (int i = 0; i < 6; i++)
            q1[i] = q[i] + e * qd[i];
        (void)ffd_body_com(p, q, b, r0);
        (void)ffd_body_com(p, q1, b, r1);
        const double m = b == 0 ? p->mass : p->link[b - 1].mass;
        const double I = b == 0 ? p->inertia : p->link[b - 1].inertia;
        const double vx = (r1[0] - r0[0]) / e, vy = (r1[1] - r0[1]) / e;
        double rate = qd[2];
        for (int j = 1; j <= b; j++)
            rate += qd[2 + j];
        *lin += m * hypot(vx, vy);
        *ang += m * fabs(r0[0] * vy - r0[1] * vx) + I * fabs(rate);
    }
}

static void test_momentum_conservation(const ffd_params *p)
{
    /* Zero external force, zero initial momentum, random joint torques for
     * 20 s (a random torque plus a PD pull towards random joint targets that
     * change every 2 s, so the arm keeps moving at lab-like speeds): momentum
     * stays zero, the system CoM stays put. */
    uint64_t s = 3;
    double q[6], qd[6] = {0}, Q[6] = {0}, com0[2], com[2], target[3] = {0}, bias[3] = {0};
    paper_initial_q(q);
    ffd_system_com(p, q, com0);
    const double h = 1e-3;
    double max_lin = 0.0, max_ang = 0.0, scale_lin = 0.0, scale_ang = 0.0, max_com = 0.0;
    int ok = 1;
    for (int step = 0; step < 20000; step++) {
        if (step % 2000 == 0) {
            for (int j = 0; j < 3; j++) {
                target[j] = rnd_uniform(&s, -2.0, 2.0);
                bias[j] = rnd_uniform(&s, -0.2, 0.2);
            }
        }
        for (int j = 0; j < 3; j++)
            Q[3 + j] = bias[j] + 2.0 * (target[j] - q[3 + j]) - 0.5 * qd[3 + j];
        ok &= ffd_rk4_step(p, q, qd, Q, h) == FFD_OK;
        double lin[2], ang, sl, sa;
        ffd_momentum(p, q, qd, lin, &ang);
        momentum_scale(p, q, qd, &sl, &sa);
        max_lin = fmax(max_lin, hypot(lin[0], lin[1]));
        max_ang = fmax(max_ang, fabs(ang));
        scale_lin = fmax(scale_lin, sl);
        scale_ang = fmax(scale_ang, sa);
        ffd_system_com(p, q, com);
        max_com = fmax(max_com, hypot(com[0] - com0[0], com[1] - com0[1]));
    }
    CHECK(ok);
    printf("  20 s RK4 (h = 1 ms), random torques: |P| %.2e (scale %.2e, rel %.2e), |L| %.2e (scale %.2e, rel %.2e),"
           " CoM drift %.2e m\n",
           max_lin, scale_lin, max_lin / scale_lin, max_ang, scale_ang, max_ang / scale_ang, max_com);
    CHECK(scale_lin > 1e-2); /* the arm really moved */
    CHECK(max_lin / scale_lin <= 1e-9);
    CHECK(max_ang / scale_ang <= 1e-9);
    CHECK(max_com <= 1e-9);
}

/* Energy drift after T seconds of torque-free motion with step h. */
static double energy_drift(const ffd_params *p, double h, double T)
{
    double q[6], qd[6] = {0.05, -0.03, 0.2, 0.8, -0.6, 1.1}, Q[6] = {0};
    paper_initial_q(q);
    const double e0 = ffd_kinetic_energy(p, q, qd);
    const int n = (int)lround(T / h);
    for (int i = 0; i < n; i++) {
        if (ffd_rk4_step(p, q, qd, Q, h) != FFD_OK) return INFINITY;
    }
    return fabs(ffd_kinetic_energy(p, q, qd) - e0) / e0;
}

static void test_energy_convergence(const ffd_params *p)
{
    const double T = 4.0;
    const double e1 = energy_drift(p, 0.02, T), e2 = energy_drift(p, 0.01, T), e3 = energy_drift(p, 0.005, T);
    const double r1 = log2(e1 / e2), r2 = log2(e2 / e3);
    printf("  torque-free energy drift over %.0f s: h=20 ms %.2e, 10 ms %.2e, 5 ms %.2e; order %.2f, %.2f\n", T, e1, e2,
           e3, r1, r2);
    CHECK(e3 < 1e-8);
    /* RK4: halving the step divides the error by about 2^4 (order ~4; a
     * local order of 5 shows up when the drift is dominated by one step). */
    CHECK(r1 > 3.5 && r1 < 5.5);
    CHECK(r2 > 3.5 && r2 < 5.5);
}

static void test_bad_inputs(const ffd_params *p)
{
    double q[6], qd[6] = {0}, Q[6] = {0}, qdd[6];
    paper_initial_q(q);
    Q[3] = NAN;
    CHECK(ffd_forward_dynamics(p, q, qd, Q, qdd) == FFD_NONFINITE);
    double q0[6];
    for (int i = 0; i < 6; i++)
        q0[i] = q[i];
    CHECK(ffd_rk4_step(p, q, qd, Q, 1e-3) == FFD_NONFINITE);
    int unchanged = 1;
    for (int i = 0; i < 6; i++)
        unchanged &= q[i] == q0[i] && qd[i] == 0.0;
    CHECK(unchanged);
    Q[3] = 0.0;
    CHECK(ffd_rk4_step(p, q, qd, Q, NAN) == FFD_NONFINITE);
}

int main(void)
{
    ffd_params p;
    ffd_params_paper(&p);
    test_mass_matrix(&p);
    test_coriolis_christoffel(&p);
    test_momentum_conservation(&p);
    test_energy_convergence(&p);
    test_bad_inputs(&p);
    return CTEST_END("test_dynamics");
}
