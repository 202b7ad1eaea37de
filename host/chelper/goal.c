/* goal.c - the goal manifold: every arm configuration with the gripper at the target under zero momentum, and why none is free. */
#include "ovf.h"

#include <math.h>
#include <string.h>

#include "ovf_util.h"

#define GOAL_PI 3.14159265358979323846

/*
 * Zero linear momentum from rest keeps the system's centre of mass C fixed.
 * Written about C, the gripper is a chain of four fixed vectors turned by the
 * body angles (the "virtual manipulator"): r_g - C = sum_k R(phi_k) v_k with
 * v_0 = r_m m_0 / M and v_k = L_k (m_0 + ... + m_k) / M - m_k c_k / M
 * (L_k = [l_k, 0], c_k link k's CoM in its frame, M the total mass).
 * The target fixes phi_3 = psi_T, so the gripper at the target leaves one
 * free parameter, the chaser orientation phi_0; for each phi_0 the two-link
 * inverse kinematics of v_1, v_2 gives phi_1, phi_2 (two elbow branches).
 */
static void virtual_vectors(const ffd_params *p, double v[4][2])
{
    double total = p->mass, partial = p->mass;
    for (int k = 0; k < 3; k++) {
        total += p->link[k].mass;
    }
    v[0][0] = p->mount[0] * p->mass / total;
    v[0][1] = p->mount[1] * p->mass / total;
    for (int k = 1; k <= 3; k++) {
        const ffd_link *l = &p->link[k - 1];
        partial += l->mass;
        v[k][0] = (l->length * partial - l->mass * l->com[0]) / total;
        v[k][1] = -l->mass * l->com[1] / total;
    }
}

static void rot(double a, const double v[2], double out[2])
{
    out[0] = cos(a) * v[0] - sin(a) * v[1];
    out[1] = sin(a) * v[0] + cos(a) * v[1];
}

/* Shifts a limited joint's angle by whole turns into its range where one fits; wraps an unlimited one. */
static double in_range(const ovf_problem *pr, int j, double th)
{
    if (!(isfinite(pr->joint_lo[j]) && isfinite(pr->joint_hi[j]))) {
        return ffd_wrap_angle(th);
    }
    th = pr->joint_lo[j] + fmod(fmod(th - pr->joint_lo[j], 2.0 * GOAL_PI) + 2.0 * GOAL_PI, 2.0 * GOAL_PI);
    return th;
}

/* The configuration with chaser orientation psi0 on elbow branch `elbow`
 * (+1 / -1); 0 when the two-link inverse kinematics has no solution. */
static int goal_config(const ovf_problem *pr, const double com[2], const double v[4][2], double psi0, double elbow,
                       double q[6])
{
    double a[2], b[2];
    rot(pr->target[2], v[3], a);
    rot(psi0, v[0], b);
    const double w[2] = {pr->target[0] - com[0] - a[0] - b[0], pr->target[1] - com[1] - a[1] - b[1]};
    const double n1 = hypot(v[1][0], v[1][1]), n2 = hypot(v[2][0], v[2][1]);
    const double c = (w[0] * w[0] + w[1] * w[1] - n1 * n1 - n2 * n2) / (2.0 * n1 * n2);
    if (!(fabs(c) <= 1.0)) {
        return 0;
    }
    const double delta = elbow * acos(c);
    const double a1 = atan2(w[1], w[0]) - atan2(n2 * sin(delta), n1 + n2 * cos(delta));
    const double phi1 = a1 - atan2(v[1][1], v[1][0]);
    const double phi2 = a1 + delta - atan2(v[2][1], v[2][0]);
    const double th[3] = {phi1 - psi0, phi2 - phi1, pr->target[2] - phi2};
    q[0] = 0.0;
    q[1] = 0.0;
    q[2] = psi0;
    for (int j = 0; j < 3; j++) {
        q[3 + j] = in_range(pr, j, th[j]);
    }
    double c0[2];
    ffd_system_com(&pr->params, q, c0);
    q[0] = com[0] - c0[0];
    q[1] = com[1] - c0[1];
    return 1;
}

/* Link 3 is fixed by the target pose: its clearance to each obstacle decides before any search. */
static int link3_blocked(const ovf_problem *pr, ovf_goal_result *res)
{
    const double l3 = pr->params.link[2].length;
    const double b[2] = {pr->target[0], pr->target[1]};
    const double a[2] = {b[0] - l3 * cos(pr->target[2]), b[1] - l3 * sin(pr->target[2])};
    for (int i = 0; i < pr->shape.n_obstacles; i++) {
        double on_seg[2], on_rect[2];
        const double d =
            ffd_segment_rect_closest(a, b, &pr->shape.obstacles[i], on_seg, on_rect) - 0.5 * pr->shape.width[2];
        if (d <= pr->shape.margin) {
            res->obstacle = i;
            res->link3_clearance = d;
            return 1;
        }
    }
    return 0;
}

/* The annulus about C that joint 3 can reach (chain v_0, v_1, v_2, free angles). */
static int out_of_reach(const ovf_problem *pr, const double com[2], const double v[4][2], ovf_goal_result *res)
{
    double a[2];
    rot(pr->target[2], v[3], a);
    res->need = hypot(pr->target[0] - com[0] - a[0], pr->target[1] - com[1] - a[1]);
    double sum = 0.0, big = 0.0;
    for (int k = 0; k < 3; k++) {
        const double n = hypot(v[k][0], v[k][1]);
        sum += n;
        big = fmax(big, n);
    }
    res->reach_max = sum;
    res->reach_min = fmax(0.0, 2.0 * big - sum);
    return !(res->need <= res->reach_max && res->need >= res->reach_min);
}

/* Why grid point q is not a goal: 0 free, else 1 + joint outside its range (1..3 -> 1), or 10 + kind. */
static int goal_defect(const ovf_problem *pr, const double q[6], int *joint)
{
    *joint = ovf_joint_outside(pr, q);
    if (*joint) {
        return 1;
    }
    ovf_clearances c;
    ovf_clearances_init(&c);
    ovf_state_clearances(&pr->params, &pr->shape, q, 0, &c);
    const int kind = ovf_collision(&pr->shape, &c);
    return kind ? 10 + kind - 1 : 0;
}

/* One pass over the grid, outwards from q0's chaser orientation: counts, and
 * with goals writes every spacing-th free configuration (two branches each). */
static int scan(const ovf_problem *pr, const double q0[6], const double com[2], const double v[4][2], int grid,
                double *goals, int cap, int spacing, ovf_goal_result *res, int joint_count[3],
                int kind_count[OVF_KINDS])
{
    int feasible = 0;
    for (int g = 0; g < grid; g++) {
        const int k = (g % 2 == 1) ? (g + 1) / 2 : -(g / 2);
        const double psi0 = ffd_wrap_angle(q0[2] + (2.0 * GOAL_PI * k) / grid);
        for (int e = 0; e < 2; e++) {
            double q[6];
            if (!goal_config(pr, com, v, psi0, e == 0 ? 1.0 : -1.0, q)) {
                continue;
            }
            int joint;
            const int defect = goal_defect(pr, q, &joint);
            if (defect == 1) {
                joint_count[joint - 1]++;
                continue;
            }
            res->in_range++;
            if (defect) {
                kind_count[defect - 10]++;
                continue;
            }
            if (goals != NULL && (feasible / 2) % spacing == 0 && res->written < cap) {
                memcpy(&goals[6L * res->written++], q, 6 * sizeof(double));
            }
            feasible++;
        }
    }
    return feasible;
}

static int argmax(const int *v, int n)
{
    int best = 0;
    for (int i = 1; i < n; i++) {
        best = v[i] > v[best] ? i : best;
    }
    return best;
}

void ovf_goal_configs(const ovf_problem *pr, const double q0[6], int grid, int spacing, double *goals, int cap,
                      ovf_goal_result *res)
{
    memset(res, 0, sizeof *res);
    res->obstacle = -1;
    res->kind = -1;
    double com[2], v[4][2];
    ffd_system_com(&pr->params, q0, com);
    virtual_vectors(&pr->params, v);
    if (out_of_reach(pr, com, v, res)) {
        res->status = OVF_GOAL_OUT_OF_REACH;
        return;
    }
    if (link3_blocked(pr, res)) {
        res->status = OVF_GOAL_LINK3;
        return;
    }
    int joint_count[3] = {0, 0, 0}, kind_count[OVF_KINDS] = {0, 0, 0, 0};
    res->feasible = scan(pr, q0, com, v, grid, goals, cap, spacing < 1 ? 1 : spacing, res, joint_count, kind_count);
    if (res->feasible == 0) {
        res->status = res->in_range == 0 ? OVF_GOAL_RANGES : OVF_GOAL_COLLIDES;
        res->joint = res->in_range == 0 ? 1 + argmax(joint_count, 3) : 0;
        res->kind = res->in_range == 0 ? -1 : argmax(kind_count, OVF_KINDS);
        return;
    }
    res->status = OVF_GOAL_OK;
}
