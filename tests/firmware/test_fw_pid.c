/* test_fw_pid.c - joint PID of section 3.5: P/I/D terms, output limits, anti-windup (clamp + conditional integration). */
#include <math.h>
#include <stdio.h>

#include "control.h"
#include "ctest.h"

CTEST_STATE;

static fw_pid make(double kp, double ki, double kd, double i_max, double out_max)
{
    fw_pid p = {kp, ki, kd, i_max, out_max, 0.0};
    return p;
}

int main(void)
{
    const double dt = 0.002;
    int sat = -1;
    /* proportional + derivative, no integral */
    fw_pid p = make(30, 0, 3, 0, 5);
    CHECK_NEAR(fw_pid_step(&p, 0.01, 0.1, dt, &sat), 30 * 0.01 + 3 * 0.1, 1e-15);
    CHECK(sat == 0);
    CHECK(p.integral == 0.0);
    /* output limits, both signs */
    CHECK_NEAR(fw_pid_step(&p, 1.0, 0.0, dt, &sat), 5.0, 0);
    CHECK(sat == 1);
    CHECK_NEAR(fw_pid_step(&p, -1.0, 0.0, dt, &sat), -5.0, 0);
    CHECK(sat == 1);
    /* integral accumulates e dt */
    p = make(0, 10, 0, 2, 5);
    for (int k = 0; k < 100; k++)
        (void)fw_pid_step(&p, 0.05, 0, dt, &sat);
    CHECK_NEAR(p.integral, 100 * 0.05 * dt, 1e-12);
    CHECK_NEAR(fw_pid_step(&p, 0.0, 0, dt, &sat), 10 * 100 * 0.05 * dt, 1e-12);
    /* integral clamp: |ki * integral| <= i_max */
    p = make(0, 10, 0, 2, 5);
    for (int k = 0; k < 100000; k++)
        (void)fw_pid_step(&p, 0.5, 0, dt, &sat);
    CHECK_NEAR(p.ki * p.integral, 2.0, 1e-12);
    CHECK(sat == 0);
    /* anti-windup: while saturated by a large error, the integral does not grow ... */
    p = make(30, 10, 0, 5, 5);
    for (int k = 0; k < 5000; k++)
        (void)fw_pid_step(&p, 1.0, 0, dt, &sat);
    CHECK(sat == 1);
    CHECK(p.integral == 0.0);
    /* ... so when the error reverses the output leaves saturation at once */
    double u = fw_pid_step(&p, -0.01, 0, dt, &sat);
    CHECK(sat == 0);
    CHECK_NEAR(u, -0.3 - 10 * 0.01 * dt, 1e-12);
    /* without anti-windup (reference) an integral of 5000 * dt would have held the output at +5 */
    /* integrating towards leaving saturation is allowed */
    p = make(30, 10, 0, 5, 5);
    p.integral = 0.4;                         /* ki * integral = 4 */
    (void)fw_pid_step(&p, -1.0, 0, dt, &sat); /* u = -30 + 4 -> saturated negative, e < 0 pushes further */
    CHECK_NEAR(p.integral, 0.4, 0);
    (void)fw_pid_step(&p, 0.1, 0, dt, &sat); /* u = 3 + 4 = 7 saturated positive, e > 0: frozen */
    CHECK_NEAR(p.integral, 0.4, 0);
    (void)fw_pid_step(&p, -0.05, 0, dt, &sat); /* u = -1.5 + 4: not saturated, integrates */
    CHECK_NEAR(p.integral, 0.4 - 0.05 * dt, 1e-15);
    /* ki = 0: integral stays 0 */
    p = make(1, 0, 0, 1, 1);
    (void)fw_pid_step(&p, 0.3, 0, dt, &sat);
    CHECK(p.integral == 0.0);
    /* closed loop on a unit inertia, 1 rad step with the output saturated for a long time:
     * the anti-windup PID settles with little overshoot, a naive PID (same gains, plain
     * integral, output clipped) overshoots much more because its integral wound up. */
    p = make(30, 20, 10, 5, 5);
    double th = 0.0, w = 0.0, peak = 0.0, thn = 0.0, wn = 0.0, peakn = 0.0, in = 0.0;
    for (int k = 0; k < 10000; k++) {
        double tau = fw_pid_step(&p, 1.0 - th, -w, dt, &sat);
        w += tau * dt;
        th += w * dt;
        if (th > peak) peak = th;
        double en = 1.0 - thn;
        in += en * dt;
        double un = 30 * en + 20 * in - 10 * wn;
        un = un > 5 ? 5 : un < -5 ? -5 : un;
        wn += un * dt;
        thn += wn * dt;
        if (thn > peakn) peakn = thn;
    }
    CHECK_NEAR(th, 1.0, 1e-3);
    CHECK(peak < 1.10);
    CHECK(peakn > peak + 0.1);
    printf("pid 1 rad step, 1 kg m^2, |tau| <= 5 N m: anti-windup peak %.4f final %.5f; naive peak %.4f\n", peak, th,
           peakn);
    return CTEST_END("test_fw_pid");
}
