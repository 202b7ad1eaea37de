/* test_fw_damping.c - joint damping from the zero-momentum inertia: the step response of each joint loop overshoots <= 5 %. */
#include <math.h>
#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif
#include <stdio.h>

#include "control.h"
#include "ctest.h"
#include "ffd.h"
#include "paper.h"

CTEST_STATE;

/* Peak overshoot of theta for a set-point step of 1 on H theta'' = kp (1 - theta) - kd theta' (RK4, 0.1 ms). */
static double overshoot(double H, double kp, double kd)
{
    double x = 0.0, v = 0.0, peak = 0.0, h = 1e-4;
    for (int i = 0; i < 200000; i++) {
        double k1x = v, k1v = (kp * (1 - x) - kd * v) / H;
        double k2x = v + 0.5 * h * k1v, k2v = (kp * (1 - (x + 0.5 * h * k1x)) - kd * (v + 0.5 * h * k1v)) / H;
        double k3x = v + 0.5 * h * k2v, k3v = (kp * (1 - (x + 0.5 * h * k2x)) - kd * (v + 0.5 * h * k2v)) / H;
        double k4x = v + h * k3v, k4v = (kp * (1 - (x + h * k3x)) - kd * (v + h * k3v)) / H;
        x += h / 6 * (k1x + 2 * k2x + 2 * k3x + k4x);
        v += h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v);
        if (x > peak) peak = x;
    }
    return peak - 1.0;
}

int main(void)
{
    /* The firmware's default gains on the paper's arm: H*_jj of 0.15 .. 1.2 kg m^2 along the path. */
    const double kp = 30.0, kd = 3.0;
    for (double H = 0.05; H < 3.0; H *= 1.5) {
        double k = fw_joint_damping(kp, kd, H, FW_JOINT_ZETA_MIN);
        CHECK(k >= kd);
        CHECK(overshoot(H, kp, k) <= 0.05);
        /* Raised just enough: zeta = 0.7 exactly, whose step overshoots 4.6 %. */
        if (k > kd) CHECK(fabs(overshoot(H, kp, k) - exp(-M_PI * 0.7 / sqrt(1 - 0.49))) < 1e-3);
    }
    /* The configured kd alone leaves the heavy configurations ringing (zeta 0.25 at 1.2 kg m^2). */
    CHECK(overshoot(1.2, kp, kd) > 0.3);
    CHECK(fw_joint_damping(kp, kd, 1.2, FW_JOINT_ZETA_MIN) > 2.5 * kd);
    /* Light joints keep their configured damping. */
    CHECK(fw_joint_damping(kp, 20.0, 0.1, FW_JOINT_ZETA_MIN) == 20.0);
    /* No inertia known: the configured gain. */
    CHECK(fw_joint_damping(kp, kd, NAN, FW_JOINT_ZETA_MIN) == kd);
    CHECK(fw_joint_damping(kp, kd, -1.0, FW_JOINT_ZETA_MIN) == kd);
    CHECK(fw_joint_damping(kp, kd, 0.0, FW_JOINT_ZETA_MIN) == kd);
    /* On the arm itself: the inertia of each joint at the paper's start is what sets the gain. */
    ffd_zero_momentum z;
    CHECK(paper_initial_context(&z) == FFD_OK);
    for (int j = 0; j < 3; j++) {
        double H = z.joint_inertia[4 * j], k = fw_joint_damping(kp, kd, H, FW_JOINT_ZETA_MIN);
        CHECK(overshoot(H, kp, k) <= 0.05);
        printf("joint %d: H*_jj %.3f kg m^2, kd %.2f N m s/rad\n", j + 1, H, k);
    }
    return CTEST_END("test_fw_damping");
}
