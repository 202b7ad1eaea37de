/* test_joint_inertia.c - the zero-momentum joint inertia H* against the kinetic energy and the forward dynamics of eq. (4). */
#include <stdio.h>

#include "ctest.h"
#include "ffd.h"
#include "testutil.h"

CTEST_STATE;

int main(void)
{
    ffd_params p;
    ffd_params_paper(&p);
    uint64_t s = 11;
    double worst_energy = 0.0, worst_accel = 0.0, worst_sym = 0.0;
    int posdef = 1;
    for (int trial = 0; trial < 300; trial++) {
        double q[6];
        rnd_config(&s, q);
        ffd_zero_momentum z;
        CHECK(ffd_zero_momentum_prepare(&p, q, &z) == FFD_OK);
        const double *H = z.joint_inertia;
        /* 0.5 dtheta^T H* dtheta is the kinetic energy of the whole system moving with zero momentum. */
        double dth[3], vch[3];
        for (int j = 0; j < 3; j++)
            dth[j] = rnd_uniform(&s, -1.0, 1.0);
        ffd_zero_momentum_chaser_velocity(&z, dth, vch);
        const double qd[6] = {vch[0], vch[1], vch[2], dth[0], dth[1], dth[2]};
        double e = ffd_kinetic_energy(&p, q, qd), eh = 0.0;
        for (int r = 0; r < 3; r++)
            for (int c = 0; c < 3; c++)
                eh += 0.5 * dth[r] * H[r * 3 + c] * dth[c];
        worst_energy = fmax(worst_energy, fabs(e - eh) / e);
        if (!(eh > 0.0)) posdef = 0;
        for (int r = 0; r < 3; r++)
            for (int c = 0; c < r; c++)
                worst_sym = fmax(worst_sym, fabs(H[r * 3 + c] - H[c * 3 + r]));
        /* From rest, joint torques tau accelerate the joints by H*^-1 tau (eq. 4, no force on the chaser). */
        double tau[3], Q[6] = {0, 0, 0, 0, 0, 0}, qdd[6], zero[6] = {0, 0, 0, 0, 0, 0}, Ht[3];
        for (int j = 0; j < 3; j++)
            Q[3 + j] = tau[j] = rnd_uniform(&s, -1.0, 1.0);
        CHECK(ffd_forward_dynamics(&p, q, zero, Q, qdd) == FFD_OK);
        for (int r = 0; r < 3; r++)
            Ht[r] = H[r * 3] * qdd[3] + H[r * 3 + 1] * qdd[4] + H[r * 3 + 2] * qdd[5];
        for (int j = 0; j < 3; j++)
            worst_accel = fmax(worst_accel, fabs(Ht[j] - tau[j]));
    }
    CHECK(posdef);
    CHECK(worst_energy < 1e-12);
    CHECK(worst_sym < 1e-12);
    CHECK(worst_accel < 1e-12);
    printf("test_joint_inertia: energy rel %.1e, H* tau residual %.1e N m, asymmetry %.1e\n", worst_energy, worst_accel,
           worst_sym);
    return CTEST_END("test_joint_inertia");
}
