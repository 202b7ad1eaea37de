/* jacobian.c - zero-momentum (generalised) Jacobians: the chaser's reaction and the dynamic Jacobian J_D (eqs. 9-10, 21). */
#include <math.h>

#include "chain.h"
#include "ffd.h"

/*
 * With zero linear and angular momentum the first three rows of M qd vanish
 * (they are the generalised momenta of x_ch, y_ch, psi_ch), so
 *   [v_ch; omega_ch] = -M_ch^-1 M_ch/m dtheta = R dtheta      (eq. 6 blocks)
 * and the velocity of a point x carried by link n,
 *   v = v_ch + omega_ch S (x - r_ch) + sum_{j<=n} dtheta_j S (x - p_j)   (eq. 9,
 * S the 90 degree rotation, p_j joint j), becomes J dtheta with
 *   J[:, j] = S (x - p_j) + [e_x e_y S (x - r_ch)] R[:, j]          (eq. 10).
 */
ffd_status ffd_zero_momentum_prepare(const ffd_params *p, const double q[6], ffd_zero_momentum *z)
{
    double M[36], Mch[9], Mchm[9];
    ffd_rotations rot; /* one set of body-angle rotations for M(q) and the kinematic pairs */
    ffd_rotations_of(q, &rot);
    ffd_mass_matrix_rot(p, &rot, M);
    for (int r = 0; r < 3; r++) {
        for (int c = 0; c < 3; c++) {
            Mch[r * 3 + c] = M[r * 6 + c];
            Mchm[r * 3 + c] = -M[r * 6 + 3 + c];
        }
    }
    ffd_joint_positions_rot(p, q, &rot, z->pts);
    z->chaser[0] = q[0];
    z->chaser[1] = q[1];
    ffd_status st = ffd_solve_multi(3, 3, Mch, Mchm, z->reaction);
    if (st != FFD_OK) return st;
    /* Joint torques with the chaser reacting under zero momentum: tau = (M_tt + M_tc R) dtheta_dot
     * (the chaser rows of eq. 4 eliminated; R = -M_cc^-1 M_ct = reaction). */
    for (int r = 0; r < 3; r++)
        for (int c = 0; c < 3; c++) {
            double h = M[(3 + r) * 6 + 3 + c];
            for (int k = 0; k < 3; k++)
                h += M[(3 + r) * 6 + k] * z->reaction[k * 3 + c];
            z->joint_inertia[r * 3 + c] = h;
        }
    return FFD_OK;
}

ffd_status ffd_zero_momentum_point_jacobian(const ffd_zero_momentum *z, const double x[2], int link, double J[6])
{
    if (link < 1 || link > FFD_NJ || !isfinite(x[0]) || !isfinite(x[1])) return FFD_BAD_ARG;
    const double sx = -(x[1] - z->chaser[1]), sy = x[0] - z->chaser[0]; /* S (x - r_ch) */
    for (int j = 0; j < 3; j++) {
        double jx = 0.0, jy = 0.0;
        if (j < link) {
            jx = -(x[1] - z->pts[2 * j + 1]) + z->reaction[j] + sx * z->reaction[6 + j];
            jy = (x[0] - z->pts[2 * j]) + z->reaction[3 + j] + sy * z->reaction[6 + j];
        }
        J[j] = jx;
        J[3 + j] = jy;
    }
    return FFD_OK;
}

void ffd_zero_momentum_dynamic_jacobian(const ffd_zero_momentum *z, double JD[9])
{
    (void)ffd_zero_momentum_point_jacobian(z, &z->pts[6], 3, JD); /* link 3 is in range */
    /* omega_g = omega_ch + sum dtheta (eq. 8 differentiated). */
    for (int j = 0; j < 3; j++)
        JD[6 + j] = 1.0 + z->reaction[6 + j];
}

void ffd_zero_momentum_chaser_velocity(const ffd_zero_momentum *z, const double dtheta[3], double chaser_vel[3])
{
    for (int r = 0; r < 3; r++)
        chaser_vel[r] = z->reaction[r * 3 + 0] * dtheta[0] + z->reaction[r * 3 + 1] * dtheta[1] +
                        z->reaction[r * 3 + 2] * dtheta[2];
}

void ffd_zero_momentum_move(ffd_zero_momentum *z, const double d[3])
{
    const double c = cos(d[2]), s = sin(d[2]);
    for (int j = 0; j < 3; j++) { /* [v_ch] of each column turns by dpsi, omega_ch stays */
        const double vx = z->reaction[j], vy = z->reaction[3 + j];
        z->reaction[j] = c * vx - s * vy;
        z->reaction[3 + j] = s * vx + c * vy;
    }
    for (int k = 0; k < 4; k++) {
        const double rx = z->pts[2 * k] - z->chaser[0], ry = z->pts[2 * k + 1] - z->chaser[1];
        z->pts[2 * k] = z->chaser[0] + d[0] + c * rx - s * ry;
        z->pts[2 * k + 1] = z->chaser[1] + d[1] + s * rx + c * ry;
    }
    z->chaser[0] += d[0];
    z->chaser[1] += d[1];
}

ffd_status ffd_chaser_velocity(const ffd_params *p, const double q[6], const double dtheta[3], double chaser_vel[3])
{
    ffd_zero_momentum z;
    const ffd_status st = ffd_zero_momentum_prepare(p, q, &z);
    if (st != FFD_OK) return st;
    ffd_zero_momentum_chaser_velocity(&z, dtheta, chaser_vel);
    return FFD_OK;
}

ffd_status ffd_dynamic_jacobian(const ffd_params *p, const double q[6], double JD[9])
{
    ffd_zero_momentum z;
    const ffd_status st = ffd_zero_momentum_prepare(p, q, &z);
    if (st != FFD_OK) return st;
    ffd_zero_momentum_dynamic_jacobian(&z, JD);
    for (int i = 0; i < 9; i++) {
        if (!isfinite(JD[i])) return FFD_NONFINITE;
    }
    return FFD_OK;
}

ffd_status ffd_point_dynamic_jacobian(const ffd_params *p, const double q[6], int link, double s, double J[6])
{
    if (link < 1 || link > FFD_NJ || !isfinite(s)) return FFD_BAD_ARG;
    ffd_zero_momentum z;
    const ffd_status st = ffd_zero_momentum_prepare(p, q, &z);
    if (st != FFD_OK) return st;
    /* The point s metres along link `link` from its joint (eq. 21). */
    const double *a = &z.pts[2 * (link - 1)], *b = &z.pts[2 * link];
    const double f = s / p->link[link - 1].length;
    const double x[2] = {a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])};
    return ffd_zero_momentum_point_jacobian(&z, x, link, J);
}
