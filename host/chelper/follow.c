/* follow.c - free-floating simulation of the gripper reference (section 3.4, eq. 10) at the output rate. */
#include "ovf.h"

#include <string.h>

#include "ovf_util.h"

/* Derivative of the reference-following simulation at one reference row. */
static ffd_status follow_deriv(const ffd_params *p, const double q[6], const double ref[6], double k_fb, double qdot[6])
{
    double pose[3], JD[9], u[3], thd[3], cv[3];
    ffd_zero_momentum z;
    ffd_status st = ffd_zero_momentum_prepare(p, q, &z);
    if (st != FFD_OK) {
        return st;
    }
    pose[0] = z.pts[6]; /* eqs. (7)-(8) from the same evaluation */
    pose[1] = z.pts[7];
    pose[2] = q[2] + q[3] + q[4] + q[5];
    ffd_zero_momentum_dynamic_jacobian(&z, JD);
    for (int i = 0; i < 3; i++) {
        u[i] = ref[3 + i] + k_fb * (ref[i] - pose[i]);
    }
    st = ffd_solve(3, JD, u, thd); /* eq. (10): thd = J_D^-1 [v_g; w_g] */
    if (st != FFD_OK) {
        return st;
    }
    ffd_zero_momentum_chaser_velocity(&z, thd, cv); /* zero linear and angular momentum */
    ffd_q_from_pose(cv, thd, qdot);
    return ovf_finite(qdot, 6) ? FFD_OK : FFD_NONFINITE;
}

/* One RK4 step of length H of the reference-following ODE from q (updated),
 * with the reference rows at its middle (r1) and end (r2); k1 is the
 * derivative at the start. */
static ffd_status follow_step(const ffd_params *p, double q[6], double H, const double *r1, const double *r2,
                              double k_fb, const double k1[6])
{
    double k2[6], k3[6], k4[6], qt[6];
    for (int i = 0; i < 6; i++) {
        qt[i] = q[i] + 0.5 * H * k1[i];
    }
    ffd_status st = follow_deriv(p, qt, r1, k_fb, k2);
    if (st != FFD_OK) {
        return st;
    }
    for (int i = 0; i < 6; i++) {
        qt[i] = q[i] + 0.5 * H * k2[i];
    }
    st = follow_deriv(p, qt, r1, k_fb, k3);
    if (st != FFD_OK) {
        return st;
    }
    for (int i = 0; i < 6; i++) {
        qt[i] = q[i] + H * k3[i];
    }
    st = follow_deriv(p, qt, r2, k_fb, k4);
    if (st != FFD_OK) {
        return st;
    }
    for (int i = 0; i < 6; i++) {
        q[i] += H / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
    return ovf_finite(q, 6) ? FFD_OK : FFD_NONFINITE;
}

/*
 * RK4 steps of m output intervals (H = m h); the rows in between are the
 * cubic Hermite interpolant of the two nodes with the ODE's own derivatives
 * there (error O(H^4): below 1e-8 m on these smooth references at H = 10 ms).
 * A shorter last step takes the intervals that remain. The midpoint of every
 * step lies on the half-interval grid of ref.
 */
ffd_status ovf_follow(const ffd_params *p, const double q0[6], int n, double h, int m, const double *ref, double k_fb,
                      double *q_out)
{
    if (n < 0 || m < 1 || !(h > 0.0) || ffd_params_check(p) != FFD_OK || !ovf_finite(q0, 6)) {
        return FFD_BAD_ARG;
    }
    double q[6], d[6], d_prev[6];
    memcpy(q, q0, sizeof q);
    memcpy(q_out, q, sizeof q);
    int j = 0;    /* output index of the current node */
    int last = 0; /* intervals of the step into node j */
    for (;;) {
        ffd_status st = follow_deriv(p, q, &ref[6L * (2 * j)], k_fb, d);
        if (st != FFD_OK) {
            return st;
        }
        if (last > 1) {
            /* Rows between the previous node (j - last) and this one. */
            const double H = last * h;
            const double *qa = &q_out[6L * (j - last)];
            for (int k = 1; k < last; k++) {
                const double u = (double)k / (double)last;
                const double h00 = (2.0 * u - 3.0) * u * u + 1.0, h10 = ((u - 2.0) * u + 1.0) * u;
                const double h01 = (3.0 - 2.0 * u) * u * u, h11 = (u - 1.0) * u * u;
                double *row = &q_out[6L * (j - last + k)];
                for (int i = 0; i < 6; i++) {
                    row[i] = h00 * qa[i] + h10 * H * d_prev[i] + h01 * q[i] + h11 * H * d[i];
                }
            }
        }
        if (j >= n) {
            break;
        }
        memcpy(d_prev, d, sizeof d);
        last = (n - j < m) ? n - j : m;
        st = follow_step(p, q, last * h, &ref[6L * (2 * j + last)], &ref[6L * (2 * (j + last))], k_fb, d);
        if (st != FFD_OK) {
            return st;
        }
        j += last;
        memcpy(&q_out[6L * j], q, sizeof q);
    }
    return FFD_OK;
}

void ovf_gripper_poses(const ffd_params *p, const double *q_rows, int n, double *poses)
{
    for (int r = 0; r < n; r++) {
        ffd_gripper_pose(p, &q_rows[6L * r], &poses[3L * r]);
    }
}
