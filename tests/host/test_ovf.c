/* test_ovf.c - C unit test of the planner core (host/chelper/ovf.c): eq. 18, eqs. 12-13/21, the loop on the paper scenario. */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "ctest.h"
#include "ffd.h"
#include "ovf.h"
#include "paper.h"

CTEST_STATE;

static const double PI = 3.14159265358979323846;

static void paper_problem(ovf_problem *pr)
{
    memset(pr, 0, sizeof *pr);
    ffd_params_paper(&pr->params);
    const ovf_coeffs k = {100.0, 70.0, 2.5, 70.0, 2.5, 0.1, 0.005, 10.0, 1e4, 1.5, 0.02, 5.0, 50.0, 1.0, 1.0, 3.125};
    pr->k = k;
    pr->shape.n_obstacles = 1;
    pr->shape.obstacles[0].center[0] = 1.2;
    pr->shape.obstacles[0].center[1] = 0.55;
    pr->shape.obstacles[0].width = 0.12;
    pr->shape.obstacles[0].height = 0.22;
    pr->shape.obstacles[0].angle = 0.0;
    pr->target[0] = 1.35;
    pr->target[1] = 0.55;
    pr->target[2] = -PI / 2.0;
    pr->shape.margin = 0.0;
    pr->tol_pos = 1e-4;
    pr->tol_psi = 0.01 * PI / 180.0;
    pr->h = 5e-3;
    pr->step_pos = 1e-3;
    pr->step_ang = 2e-3;
    pr->max_steps = 12000;
    pr->stall_steps = 3000;
    pr->mode = OVF_KINEMATIC;
    for (int j = 0; j < 3; j++) {
        pr->joint_lo[j] = -INFINITY;
        pr->joint_hi[j] = INFINITY;
    }
}

/* The paper's initial configuration (paper_initial_q, set by main). */
static double q0[6];

static void test_gamma(void)
{
    /* eq. (18), m = 2: z = 1..4 -> (-1,-1), (1,-1), (-1,1), (1,1) */
    const int expect[4][2] = {{-1, -1}, {1, -1}, {-1, 1}, {1, 1}};
    for (int z = 1; z <= 4; z++) {
        CHECK(ovf_gamma(z, 1) == expect[z - 1][0]);
        CHECK(ovf_gamma(z, 2) == expect[z - 1][1]);
    }
}

static void test_free_space_rates(void)
{
    /* Without obstacles J_D thd_des = g_v [F_a; tau_a] (eqs. 12, 13, 21). */
    ovf_problem pr;
    paper_problem(&pr);
    pr.shape.n_obstacles = 0;
    double pose[3];
    ffd_gripper_pose(&pr.params, q0, pose);
    pr.target[0] = pose[0] + 0.2;
    pr.target[1] = pose[1] + 0.1;
    pr.target[2] = pose[2] - 0.3;
    pr.k.gv = 1e-3;
    const int gamma[8] = {1, 1, 1, 1, 1, 1, 1, 1};
    double thd[3], JD[9];
    ovf_forces f;
    CHECK(ovf_desired_rates(&pr, gamma, q0, thd, &f) == FFD_OK);
    CHECK(ffd_dynamic_jacobian(&pr.params, q0, JD) == FFD_OK);
    const double e = hypot(0.2, 0.1);
    const double mag = 100.0 * (exp(-70.0 * e) + 2.5);
    const double expect[3] = {1e-3 * mag * 0.2 / e, 1e-3 * mag * 0.1 / e, -1e-3 * 100.0 * (exp(-70.0 * 0.3) + 2.5)};
    for (int r = 0; r < 3; r++) {
        const double v = JD[3 * r] * thd[0] + JD[3 * r + 1] * thd[1] + JD[3 * r + 2] * thd[2];
        CHECK_NEAR(v, expect[r], 1e-9);
    }
    CHECK(f.attraction_off == 0);
}

static void test_paper_plan(void)
{
    /* The paper scenario: gamma set z = 1 goes over the obstacle and reaches the target. */
    static double path[(12000 + 1) * OVF_ROW];
    ovf_problem pr;
    paper_problem(&pr);
    int gamma[8] = {1, 1, 1, 1, 1, 1, 1, 1};
    gamma[0] = ovf_gamma(1, 1);
    ovf_result res;
    const ovf_outcome out = ovf_plan(&pr, gamma, q0, path, 12000 + 1, &res);
    CHECK(out == OVF_REACHED);
    CHECK(res.min_clearance > 0.002);
    CHECK(hypot(res.final_err[0], res.final_err[1]) <= 1e-4);
    CHECK(fabs(res.final_err[2]) <= 0.01 * PI / 180.0);
    CHECK(res.steps > 100 && res.steps < 12000);
    /* The gripper passes above the obstacle's top edge (y = 0.66 m) over its width. */
    int over = 0, below = 0;
    for (int i = 0; i <= res.steps; i++) {
        const double *row = &path[(long)OVF_ROW * i];
        if (row[6] > 1.14 && row[6] < 1.26) {
            over++;
            below += row[7] <= 0.66;
        }
    }
    CHECK(over > 0 && below == 0);
    /* Zero momentum along the path: the system CoM does not move. */
    double c0[2], c1[2];
    ffd_system_com(&pr.params, q0, c0);
    ffd_system_com(&pr.params, &path[(long)OVF_ROW * res.steps], c1);
    CHECK_NEAR(c1[0], c0[0], 1e-9);
    CHECK_NEAR(c1[1], c0[1], 1e-9);
}

static void test_collision_detected(void)
{
    /* No repulsion and no cut-off: attraction drives link 3 into a wall on the way. */
    static double path[(2000 + 1) * OVF_ROW];
    ovf_problem pr;
    paper_problem(&pr);
    pr.k.gR1 = 0.0;
    pr.k.da = 0.0;
    pr.max_steps = 2000;
    double pose[3];
    ffd_gripper_pose(&pr.params, q0, pose);
    pr.shape.obstacles[0].center[0] = pose[0] + 0.15;
    pr.shape.obstacles[0].center[1] = pose[1];
    pr.shape.obstacles[0].width = 0.05;
    pr.shape.obstacles[0].height = 0.4;
    pr.target[0] = pose[0] + 0.3;
    pr.target[1] = pose[1];
    const int gamma[8] = {-1, 1, 1, 1, 1, 1, 1, 1};
    ovf_result res;
    CHECK(ovf_plan(&pr, gamma, q0, path, 2000 + 1, &res) == OVF_COLLISION);
    CHECK(res.min_clearance <= 0.0);
    CHECK(ovf_plan(&pr, gamma, q0, path, 10, &res) == OVF_BAD_ARG); /* path too short for the budget */
}

/* The paper scenario with 6 cm links and a 3 cm margin. At the start the
 * obstacle within d_a blocks r_g p_T: eq. (11) as printed switches F_A and
 * tau_A off, torque_blocked F_A only. As printed the loop does not reach the
 * target (link 3 comes down past the corner still tilted); with tau_A acting
 * the gripper turns on the way round and reaches it, every state clear of the
 * obstacle by more than the margin beyond the capsules. */
static void test_torque_blocked(void)
{
    static double path[(12000 + 1) * OVF_ROW];
    ovf_problem pr;
    paper_problem(&pr);
    for (int j = 0; j < 3; j++) {
        pr.shape.width[j] = 0.06;
    }
    pr.shape.margin = 0.03;
    const int gamma[8] = {-1, 1, 1, 1, 1, 1, 1, 1};
    double thd[3];
    ovf_forces f;
    CHECK(ovf_desired_rates(&pr, gamma, q0, thd, &f) == FFD_OK);
    CHECK(f.attraction_off && f.FA[0] == 0.0 && f.FA[1] == 0.0 && f.FA[2] == 0.0);
    pr.torque_blocked = 1;
    CHECK(ovf_desired_rates(&pr, gamma, q0, thd, &f) == FFD_OK);
    CHECK(f.attraction_off && f.FA[0] == 0.0 && f.FA[1] == 0.0);
    /* Start psi_g = psi_T exactly: no torque there either; turn the target by 0.2 rad. */
    pr.target[2] += 0.2;
    CHECK(ovf_desired_rates(&pr, gamma, q0, thd, &f) == FFD_OK);
    CHECK(f.attraction_off && f.FA[2] > 0.0);
    pr.target[2] -= 0.2;

    ovf_result res;
    pr.torque_blocked = 0;
    CHECK(ovf_plan(&pr, gamma, q0, path, 12000 + 1, &res) != OVF_REACHED);
    pr.torque_blocked = 1;
    CHECK(ovf_plan(&pr, gamma, q0, path, 12000 + 1, &res) == OVF_REACHED);
    CHECK(hypot(res.final_err[0], res.final_err[1]) <= 1e-4);
    int clear = 0;
    for (int r = 0; r <= res.steps; r++) {
        ovf_clearances c;
        ovf_clearances_init(&c);
        ovf_state_clearances(&pr.params, &pr.shape, &path[(long)OVF_ROW * r], r, &c);
        clear += !ovf_collision(&pr.shape, &c) && c.clearance[OVF_KIND_OBSTACLE] > 0.03;
    }
    CHECK(clear == res.steps + 1);
}

/* The fallback planner on the paper scenario with 6 cm links and a 3 cm
 * margin: it reaches the target, every row is free, consecutive rows are
 * close, the system's centre of mass does not move (zero momentum from
 * rest), and a second run gives the same path. */
enum { FB_NODES = 4000, FB_ROWS = 20000 };

static void fallback_case(const ovf_rrt_config *config)
{
    enum { NODES = FB_NODES, ROWS = FB_ROWS };
    static double nodes[NODES * 6], work[NODES * 6], path[ROWS * OVF_ROW], path2[ROWS * OVF_ROW];
    static int parent[NODES], chain[NODES];
    const ovf_rrt_config cfg = *config;
    ovf_problem pr;
    paper_problem(&pr);
    for (int j = 0; j < 3; j++) {
        pr.shape.width[j] = 0.06;
    }
    pr.shape.margin = 0.03;
    ovf_rrt_result res, res2;
    CHECK(ovf_rrt_plan(&pr, &cfg, q0, nodes, parent, chain, work, path, ROWS, &res) == OVF_REACHED);
    CHECK(res.iterations <= cfg.max_iterations);
    CHECK(res.rows > 10);
    double com0[2];
    ffd_system_com(&pr.params, q0, com0);
    double drift = 0.0, jump = 0.0;
    int free_rows = 0;
    for (int r = 0; r < res.rows; r++) {
        const double *q = &path[(long)OVF_ROW * r];
        double com[2];
        ffd_system_com(&pr.params, q, com);
        drift = fmax(drift, hypot(com[0] - com0[0], com[1] - com0[1]));
        ovf_clearances c;
        ovf_clearances_init(&c);
        ovf_state_clearances(&pr.params, &pr.shape, q, r, &c);
        free_rows += !ovf_collision(&pr.shape, &c) && c.clearance[OVF_KIND_OBSTACLE] > 0.03;
        if (r > 0) {
            for (int j = 3; j < 6; j++) {
                jump = fmax(jump, fabs(q[j] - q[j - OVF_ROW]));
            }
        }
    }
    CHECK(free_rows == res.rows);
    CHECK(drift < 1e-9);
    CHECK(jump <= 0.02 + 1e-12);
    const double *last = &path[(long)OVF_ROW * (res.rows - 1)];
    CHECK(hypot(last[6] - pr.target[0], last[7] - pr.target[1]) <= pr.tol_pos);
    CHECK(ovf_rrt_plan(&pr, &cfg, q0, nodes, parent, chain, work, path2, ROWS, &res2) == OVF_REACHED);
    CHECK(res2.rows == res.rows && memcmp(path, path2, sizeof(double) * OVF_ROW * (size_t)res.rows) == 0);
}

/* As RRT-Connect alone, with goal bias, task steps and the goal roots
 * ranked by their arrival mismatch, and with joint cycles at the meetings. */
static void test_fallback_plan(void)
{
    const ovf_rrt_config plain = {5, 3000, FB_NODES, 0.2, 0.02, 0.2, 0.25, 60, 720, 32, 4, 100.0, 0.0, 0, 0, 0.0, 0.0};
    fallback_case(&plain);
    const ovf_rrt_config biased = {5,  3000, FB_NODES, 0.2, 0.02, 0.2, 0.25, 60, 720,
                                   32, 4,    100.0,    0.1, 400,  0,   0.0,  0.0};
    fallback_case(&biased);
    const ovf_rrt_config cycled = {5,  3000, FB_NODES, 0.2, 0.02, 0.2, 0.25, 60,  720,
                                   32, 4,    100.0,    0.1, 400,  8,   0.6,  1e-6};
    fallback_case(&cycled);
}

/* The goal manifold of the paper scenario: every configuration written has
 * the gripper at the target and the system CoM where the start has it; a
 * target beyond the reach annulus and one with link 3 through an obstacle
 * are told apart. */
static void test_goal_manifold(void)
{
    enum { CAP = 16 };
    static double goals[CAP * 6];
    ovf_problem pr;
    paper_problem(&pr);
    ovf_goal_result res;
    ovf_goal_configs(&pr, q0, 720, 1, goals, CAP, &res);
    CHECK(res.status == OVF_GOAL_OK && res.written == CAP && res.feasible >= CAP);
    double com0[2];
    ffd_system_com(&pr.params, q0, com0);
    for (int i = 0; i < res.written; i++) {
        double pose[3], com[2];
        ffd_gripper_pose(&pr.params, &goals[6 * i], pose);
        ffd_system_com(&pr.params, &goals[6 * i], com);
        CHECK(hypot(pose[0] - pr.target[0], pose[1] - pr.target[1]) < 1e-9);
        CHECK(fabs(ffd_wrap_angle(pose[2] - pr.target[2])) < 1e-9);
        CHECK(hypot(com[0] - com0[0], com[1] - com0[1]) < 1e-9);
    }
    pr.target[0] = 2.3;
    ovf_goal_configs(&pr, q0, 720, 1, NULL, 0, &res);
    CHECK(res.status == OVF_GOAL_OUT_OF_REACH && res.need > res.reach_max);
    pr.target[0] = 1.35;
    pr.shape.obstacles[0].center[0] = 1.35;
    pr.shape.obstacles[0].center[1] = 0.7; /* across link 3, which hangs above the gripper */
    pr.shape.obstacles[0].height = 0.05;
    ovf_goal_configs(&pr, q0, 720, 1, NULL, 0, &res);
    CHECK(res.status == OVF_GOAL_LINK3 && res.obstacle == 0);
}

/* Joint stops: with joint 1's range ending at 90 deg (the free path turns
 * it to 97 deg) the loop still reaches the target and every row stays in
 * the ranges; without the band it stops at the limit. */
static void test_joint_stops(void)
{
    enum { ROWS = 12001 };
    static double path[ROWS * OVF_ROW];
    ovf_problem pr;
    paper_problem(&pr);
    const double lo[3] = {-60.0, -170.0, -90.0}, hi[3] = {90.0, -10.0, 60.0};
    for (int j = 0; j < 3; j++) {
        pr.joint_lo[j] = lo[j] * PI / 180.0;
        pr.joint_hi[j] = hi[j] * PI / 180.0;
    }
    const int gamma[8] = {-1, 1, 1, 1, 1, 1, 1, 1};
    ovf_result res;
    CHECK(ovf_plan(&pr, gamma, q0, path, ROWS, &res) == OVF_JOINT_LIMIT && res.limit_joint == 1);
    pr.joint_band = 0.1;
    CHECK(ovf_plan(&pr, gamma, q0, path, ROWS, &res) == OVF_REACHED);
    int inside = 1;
    for (int r = 0; r <= res.steps; r++) {
        for (int j = 0; j < 3; j++) {
            const double th = path[(long)OVF_ROW * r + 3 + j];
            inside = inside && th >= pr.joint_lo[j] && th <= pr.joint_hi[j];
        }
    }
    CHECK(inside);
}

int main(void)
{
    paper_initial_q(q0);
    test_gamma();
    test_free_space_rates();
    test_paper_plan();
    test_collision_detected();
    test_torque_blocked();
    test_fallback_plan();
    test_goal_manifold();
    test_joint_stops();
    return CTEST_END("test_ovf");
}
