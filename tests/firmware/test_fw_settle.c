/* test_fw_settle.c - settling on the held reference: the Cartesian integral removes a constant disturbance, critically damped, bounded. */
#include <math.h>
#include <stdio.h>

#include "control.h"
#include "ctest.h"

CTEST_STATE;

/* The outer loop while holding, per axis: x' = g_c (r - x) + vel_settle + d (a constant disturbance d,
 * e.g. friction the joint PID has not yet integrated away); returns r - x after t_s seconds and the
 * number of sign changes of the error on the way. */
static double hold(double g_c, double d, double t_s, int settle, int *crossings)
{
    const double dt = 0.002, vmax[3] = {0.005, 0.005, 0.0087};
    double x[3] = {0, 0, 0}, integral[3] = {0, 0, 0}, vel[3] = {0, 0, 0};
    double prev = 0.0;
    *crossings = 0;
    for (int i = 0; i < (int)lround(t_s / dt); i++) {
        double err[3] = {-x[0], -x[1], -x[2]}; /* reference r = 0 */
        if (settle) fw_settle_step(integral, err, g_c, dt, vmax, vel);
        for (int k = 0; k < 3; k++)
            x[k] += dt * (g_c * err[k] + vel[k] + d);
        if (i > 0 && err[0] * prev < 0.0) (*crossings)++;
        prev = err[0];
    }
    return -x[0];
}

int main(void)
{
    const double g_c = 2.0, d = 0.001; /* 1 mm/s */
    int n_p, n_pi;
    double e_p = hold(g_c, d, 6.0, 0, &n_p);
    double e_pi = hold(g_c, d, 6.0, 1, &n_pi);
    /* Proportional alone leaves d / g_c. */
    CHECK_NEAR(e_p, -d / g_c, 1e-6);
    /* The integral takes it away as a critically damped loop, (s + g_c / 2)^2: the error is
     * e(t) = -d t exp(-g_c t / 2), 3 % of it left after 6 s, and it never changes sign (no overshoot). */
    CHECK_NEAR(e_pi, -d * 6.0 * exp(-g_c * 6.0 / 2.0), 0.02 * d * 6.0 * exp(-g_c * 3.0));
    CHECK(fabs(e_pi) < 0.05 * fabs(e_p));
    CHECK(n_pi == 0);
    printf("hold 6 s against 1 mm/s: P %.3f mm, P + settling %.4f mm\n", 1e3 * e_p, 1e3 * e_pi);
    /* Anti-windup: against a disturbance larger than its authority the correction stays at vel_max. */
    double integral[3] = {0, 0, 0}, vel[3];
    const double big[3] = {1.0, -1.0, 1.0}, vmax[3] = {0.005, 0.005, 0.0087};
    for (int i = 0; i < 10000; i++)
        fw_settle_step(integral, big, g_c, 0.002, vmax, vel);
    CHECK_NEAR(vel[0], 0.005, 1e-12);
    CHECK_NEAR(vel[1], -0.005, 1e-12);
    CHECK_NEAR(vel[2], 0.0087, 1e-12);
    /* ... and unwinds at once when the error turns. */
    const double back[3] = {-0.001, 0.001, -0.001};
    fw_settle_step(integral, back, g_c, 0.002, vmax, vel);
    CHECK(vel[0] < 0.005 && vel[1] > -0.005);
    /* A non-finite error does not poison the state. */
    const double bad[3] = {NAN, INFINITY, 0.0};
    fw_settle_step(integral, bad, g_c, 0.002, vmax, vel);
    CHECK(isfinite(vel[0]) && isfinite(vel[1]) && isfinite(vel[2]));
    return CTEST_END("test_fw_settle");
}
