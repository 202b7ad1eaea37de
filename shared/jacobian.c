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
/* Pivots of the chaser block below this fraction of its largest |entry| count as singular (as in ffd_solve). */
static const double REL_PIVOT_TOL = 1e-12;

ffd_status ffd_zero_momentum_prepare(const ffd_params *p, const double q[6], ffd_zero_momentum *z)
{
    double M[36];
    ffd_rotations rot; /* one set of body-angle rotations for M(q) and the kinematic pairs */
    ffd_rotations_of(q, &rot);
    ffd_mass_matrix_rot(p, &rot, M);
    ffd_joint_positions_rot(p, q, &rot, z->pts);
    z->chaser[0] = q[0];
    z->chaser[1] = q[1];
    /* reaction = M_cc^-1 (-M_ct). The chaser block M_cc = [m 0 u0; 0 m u1; u0 u1 I] (m the total
     * mass) is symmetric positive definite, so Gaussian elimination needs no pivoting: with
     * f = u / m, the pivots are m, m and the Schur complement I - f . u. */
    const double m = M[0], u0 = M[2], u1 = M[8], inertia = M[14];
    if (!isfinite(m) || !isfinite(u0) || !isfinite(u1) || !isfinite(inertia)) return FFD_NONFINITE;
    const double f0 = u0 / m, f1 = u1 / m, schur = inertia - f0 * u0 - f1 * u1;
    const double scale = fmax(fmax(fabs(m), fabs(u0)), fmax(fabs(u1), fabs(inertia)));
    if (!(fabs(m) > REL_PIVOT_TOL * scale) || !(fabs(schur) > REL_PIVOT_TOL * scale)) return FFD_SINGULAR;
    for (int j = 0; j < 3; j++) {
        const double b0 = -M[3 + j], b1 = -M[9 + j], b2 = -M[15 + j];
        const double w = (b2 - f0 * b0 - f1 * b1) / schur;
        z->reaction[6 + j] = w;
        z->reaction[3 + j] = (b1 - u1 * w) / m;
        z->reaction[j] = (b0 - u0 * w) / m;
    }
    for (int i = 0; i < 9; i++) {
        if (!isfinite(z->reaction[i])) return FFD_NONFINITE;
    }
    /* Joint torques with the chaser reacting under zero momentum: tau = H* dtheta_dot, the chaser
     * rows of eq. (4) eliminated: H* = M_tt + M_tc reaction = M_tt - M_tc M_cc^-1 M_ct, symmetric. */
    for (int r = 0; r < 3; r++) {
        for (int c = r; c < 3; c++) {
            double h = M[(3 + r) * 6 + 3 + c];
            for (int k = 0; k < 3; k++)
                h += M[(3 + r) * 6 + k] * z->reaction[k * 3 + c];
            z->joint_inertia[r * 3 + c] = z->joint_inertia[c * 3 + r] = h;
        }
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
