/* test_kinematics.c - forward kinematics against the paper's initial state and an independent computation from Table 1. */
#include "ctest.h"
#include "ffd.h"
#include "testutil.h"

CTEST_STATE;

int main(void)
{
    ffd_params p;
    ffd_params_paper(&p);
    CHECK(ffd_params_check(&p) == FFD_OK);

    /* Section 4.2 prints (1.00, 0.55) m, -90 deg; computed independently
     * from Table 1: (1.0009, 0.5496) m, -90.01 deg. */
    double q[6], pose[3];
    paper_initial_q(q);
    ffd_gripper_pose(&p, q, pose);
    CHECK_NEAR(pose[0], 1.0009, 1e-4);
    CHECK_NEAR(pose[1], 0.5496, 1e-4);
    CHECK_NEAR(pose[2] * 180.0 / M_PI, -90.01, 1e-4);
    CHECK_NEAR(pose[0], 1.00, 5e-3);
    CHECK_NEAR(pose[1], 0.55, 5e-3);
    CHECK_NEAR(pose[2] * 180.0 / M_PI, -90.0, 0.5);

    /* ffd_wrap_angle: one convention, (-pi, pi]; same direction as the input. */
    CHECK(ffd_wrap_angle(M_PI) == M_PI);
    CHECK(ffd_wrap_angle(-M_PI) == M_PI);
    CHECK(ffd_wrap_angle(3.0 * M_PI) == M_PI);
    CHECK_NEAR(ffd_wrap_angle(-3.0 * M_PI), M_PI, 1e-12);
    CHECK(ffd_wrap_angle(0.25) == 0.25);
    CHECK(ffd_wrap_angle(-0.25) == -0.25);
    CHECK_NEAR(ffd_wrap_angle(nextafter(-M_PI, 0.0)), -M_PI, 1e-15);
    CHECK(ffd_wrap_angle(nextafter(-M_PI, 0.0)) > -M_PI);
    CHECK(isnan(ffd_wrap_angle(NAN)));
    uint64_t ws = 7;
    for (int trial = 0; trial < 1000; trial++) {
        double a = rnd_uniform(&ws, -100.0, 100.0);
        double w = ffd_wrap_angle(a);
        CHECK(w > -M_PI && w <= M_PI);
        CHECK_NEAR(sin(w), sin(a), 1e-12);
        CHECK_NEAR(cos(w), cos(a), 1e-12);
    }
    {
        const double chaser[3] = {0.1, 0.2, 0.3}, theta[3] = {0.4, 0.5, 0.6};
        double qq[6];
        ffd_q_from_pose(chaser, theta, qq);
        CHECK(qq[0] == 0.1 && qq[1] == 0.2 && qq[2] == 0.3 && qq[3] == 0.4 && qq[4] == 0.5 && qq[5] == 0.6);
    }

    /* Joint positions: link i has the length of Table 1, the chain starts at r_m. */
    uint64_t s = 42;
    for (int trial = 0; trial < 200; trial++) {
        double pts[8];
        rnd_config(&s, q);
        ffd_joint_positions(&p, q, pts);
        const double mx = q[0] + cos(q[2]) * p.mount[0] - sin(q[2]) * p.mount[1];
        const double my = q[1] + sin(q[2]) * p.mount[0] + cos(q[2]) * p.mount[1];
        CHECK_NEAR(pts[0], mx, 1e-12);
        CHECK_NEAR(pts[1], my, 1e-12);
        for (int i = 0; i < 3; i++)
            CHECK_NEAR(hypot(pts[2 * i + 2] - pts[2 * i], pts[2 * i + 3] - pts[2 * i + 1]), p.link[i].length, 1e-12);
        /* Gripper orientation is the direction of link 3 (eq. 8). */
        ffd_gripper_pose(&p, q, pose);
        CHECK_NEAR(cos(pose[2]), (pts[6] - pts[4]) / p.link[2].length, 1e-12);
        CHECK_NEAR(sin(pose[2]), (pts[7] - pts[5]) / p.link[2].length, 1e-12);
        /* System CoM is the mass-weighted mean of the body CoMs. */
        double com[2], c[2], acc[2] = {p.mass * q[0], p.mass * q[1]}, mtot = p.mass;
        for (int b = 1; b < 4; b++) {
            CHECK(ffd_body_com(&p, q, b, c) == FFD_OK);
            acc[0] += p.link[b - 1].mass * c[0];
            acc[1] += p.link[b - 1].mass * c[1];
            mtot += p.link[b - 1].mass;
        }
        ffd_system_com(&p, q, com);
        CHECK_NEAR(com[0], acc[0] / mtot, 1e-12);
        CHECK_NEAR(com[1], acc[1] / mtot, 1e-12);
    }
    double c[2];
    CHECK(ffd_body_com(&p, q, 4, c) == FFD_BAD_ARG);
    CHECK(ffd_body_com(&p, q, -1, c) == FFD_BAD_ARG);

    ffd_params bad = p;
    bad.link[1].mass = 0.0;
    CHECK(ffd_params_check(&bad) == FFD_BAD_ARG);
    bad = p;
    bad.inertia = NAN;
    CHECK(ffd_params_check(&bad) == FFD_BAD_ARG);
    return CTEST_END("test_kinematics");
}
