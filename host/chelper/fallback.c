/* fallback.c - the fallback planner (section 5's advice when OVF fails): goal-biased RRT in joint space under zero momentum. */
#include "ovf.h"

#include <math.h>
#include <stddef.h>
#include <string.h>

#include "ovf_util.h"

#define RRT_PI 3.14159265358979323846

/* splitmix64: deterministic under the seed, state owned by the caller. */
static double uniform(unsigned long long *s)
{
    unsigned long long z = (*s += 0x9E3779B97F4A7C15ULL);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
    z ^= z >> 31;
    return (double)(z >> 11) * (1.0 / 9007199254740992.0);
}

static int unlimited(const ovf_problem *pr, int j)
{
    return !(isfinite(pr->joint_lo[j]) && isfinite(pr->joint_hi[j]));
}

/* Joint displacement from a to b; wrapped for a joint without a range (it may turn any way). */
static void joint_delta(const ovf_problem *pr, const double a[3], const double b[3], double d[3])
{
    for (int j = 0; j < 3; j++) {
        d[j] = unlimited(pr, j) ? ffd_wrap_angle(b[j] - a[j]) : b[j] - a[j];
    }
}

static double norm3(const double d[3])
{
    return sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
}

/* A state the plan may pass through: inside the joint ranges and collision-free. */
static int state_free(const ovf_problem *pr, const double q[6])
{
    if (ovf_joint_outside(pr, q)) {
        return 0;
    }
    ovf_clearances c;
    ovf_clearances_init(&c);
    ovf_state_clearances(&pr->params, &pr->shape, q, 0, &c);
    return !ovf_collision(&pr->shape, &c);
}

/* Path rows being written (rows may be NULL: feasibility only). */
typedef struct {
    double *rows;
    int n;
    int cap;
} row_buf;

static void put_row(const ovf_problem *pr, row_buf *b, const double q[6])
{
    if (b->rows != NULL && b->n < b->cap) {
        double *row = &b->rows[(long)OVF_ROW * b->n];
        memcpy(row, q, 6 * sizeof(double));
        ffd_gripper_pose(&pr->params, q, &row[6]);
    }
    b->n++;
}

/* Moves q (updated) by the joint displacement d, the chaser following by
 * zero momentum, in checked sub-steps of at most sub_step; stops before the
 * first state that is not free. Returns the sub-steps done; *total gets the
 * sub-steps of the whole edge. */
static int follow_edge(const ovf_problem *pr, double sub_step, double q[6], const double d[3], row_buf *b, int *total)
{
    const int n = (int)fmax(1.0, ceil(norm3(d) / sub_step));
    const double thd[3] = {d[0] / n, d[1] / n, d[2] / n};
    *total = n;
    for (int k = 0; k < n; k++) {
        double qn[6], qd[6];
        memcpy(qn, q, sizeof qn);
        if (!ovf_kin_step(&pr->params, qn, qd, thd, 1.0) || !state_free(pr, qn)) {
            return k;
        }
        memcpy(q, qn, sizeof qn);
        put_row(pr, b, q);
    }
    return n;
}

/* Joint rates that move the gripper by dpose (eq. 10: J_D^-1), at most step_ang per joint. */
static int goal_rates(const ovf_problem *pr, const double q[6], const double dpose[3], double thd[3])
{
    ffd_zero_momentum z;
    double JD[9];
    if (ffd_zero_momentum_prepare(&pr->params, q, &z) != FFD_OK) {
        return 0;
    }
    ffd_zero_momentum_dynamic_jacobian(&z, JD);
    if (ffd_solve(3, JD, dpose, thd) != FFD_OK || !ovf_finite(thd, 3)) {
        return 0;
    }
    const double big = fmax(fabs(thd[0]), fmax(fabs(thd[1]), fabs(thd[2])));
    for (int j = 0; j < 3 && big > pr->step_ang; j++) {
        thd[j] *= pr->step_ang / big;
    }
    return 1;
}

/* The goal region: from q (updated) the gripper is steered straight to p_T,
 * psi_T, each step at most step_pos / step_ang. 1 when it arrives within the
 * tolerances through free states only. */
static int steer_to_goal(const ovf_problem *pr, double q[6], row_buf *b)
{
    double pose[3];
    ffd_gripper_pose(&pr->params, q, pose);
    const double e0 = hypot(pr->target[0] - pose[0], pr->target[1] - pose[1]);
    const double a0 = fabs(ffd_wrap_angle(pr->target[2] - pose[2]));
    const int max_steps = 4 * (int)(e0 / pr->step_pos + a0 / pr->step_ang) + 100;
    for (int k = 0; k <= max_steps; k++) {
        ffd_gripper_pose(&pr->params, q, pose);
        double e[3] = {pr->target[0] - pose[0], pr->target[1] - pose[1], ffd_wrap_angle(pr->target[2] - pose[2])};
        const double ep = hypot(e[0], e[1]), ea = fabs(e[2]);
        if (ep <= pr->tol_pos && ea <= pr->tol_psi) {
            return 1;
        }
        double scale = (ep > pr->step_pos) ? pr->step_pos / ep : 1.0;
        if (ea * scale > pr->step_ang) {
            scale = pr->step_ang / ea;
        }
        for (int c = 0; c < 3; c++) {
            e[c] *= scale;
        }
        double thd[3], qd[6];
        if (!goal_rates(pr, q, e, thd) || !ovf_kin_step(&pr->params, q, qd, thd, 1.0) || !state_free(pr, q)) {
            return 0;
        }
        put_row(pr, b, q);
    }
    return 0;
}

/* Joint values that put the gripper at the target with the chaser where it
 * is in q (planar inverse kinematics, elbow sign `elbow`); 0 when out of reach. */
static int target_joints(const ovf_problem *pr, const double q[6], double elbow, double th[3])
{
    const ffd_params *p = &pr->params;
    const double c = cos(q[2]), s = sin(q[2]);
    const double m[2] = {q[0] + c * p->mount[0] - s * p->mount[1], q[1] + s * p->mount[0] + c * p->mount[1]};
    const double l1 = p->link[0].length, l2 = p->link[1].length, l3 = p->link[2].length;
    const double w[2] = {pr->target[0] - l3 * cos(pr->target[2]) - m[0],
                         pr->target[1] - l3 * sin(pr->target[2]) - m[1]};
    const double c2 = (w[0] * w[0] + w[1] * w[1] - l1 * l1 - l2 * l2) / (2.0 * l1 * l2);
    if (!(fabs(c2) <= 1.0)) {
        return 0;
    }
    const double t2 = elbow * acos(c2);
    const double t1 = atan2(w[1], w[0]) - atan2(l2 * sin(t2), l1 + l2 * cos(t2)) - q[2];
    th[0] = ffd_wrap_angle(t1);
    th[1] = t2;
    th[2] = ffd_wrap_angle(pr->target[2] - q[2] - t1 - t2);
    for (int j = 0; j < 3; j++) {
        /* A limited joint: the turn of the same angle that lies in its range, if any. */
        while (!unlimited(pr, j) && th[j] < pr->joint_lo[j] && th[j] + 2.0 * RRT_PI <= pr->joint_hi[j]) {
            th[j] += 2.0 * RRT_PI;
        }
        while (!unlimited(pr, j) && th[j] > pr->joint_hi[j] && th[j] - 2.0 * RRT_PI >= pr->joint_lo[j]) {
            th[j] -= 2.0 * RRT_PI;
        }
    }
    return 1;
}

/* A joint-space sample: aimed at the target from the chaser pose of the node
 * nearest to it (goal bias; returns 1), else uniform over the ranges (a full
 * turn for an unlimited joint). */
static int sample(const ovf_problem *pr, const ovf_rrt_config *cfg, const double *best_q, unsigned long long *rng,
                  double th[3])
{
    if (uniform(rng) < cfg->goal_bias && target_joints(pr, best_q, uniform(rng) < 0.5 ? 1.0 : -1.0, th)) {
        return 1;
    }
    for (int j = 0; j < 3; j++) {
        const double lo = unlimited(pr, j) ? -RRT_PI : pr->joint_lo[j];
        const double hi = unlimited(pr, j) ? RRT_PI : pr->joint_hi[j];
        th[j] = lo + uniform(rng) * (hi - lo);
    }
    return 0;
}

static int nearest(const ovf_problem *pr, const double *nodes, int n, const double th[3])
{
    int best = 0;
    double best_d = INFINITY;
    for (int i = 0; i < n; i++) {
        double d[3];
        joint_delta(pr, &nodes[6L * i + 3], th, d);
        const double dd = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
        if (dd < best_d) {
            best_d = dd;
            best = i;
        }
    }
    return best;
}

/* The path through the joint waypoints of chain[0..m) (chain[0] the root,
 * q0), each edge re-integrated from where the previous one ended, then the
 * goal region. 1 when it is free and reaches the target. */
static int build_path(const ovf_problem *pr, const ovf_rrt_config *cfg, const double q0[6], const double *nodes,
                      const int *chain, int m, row_buf *b)
{
    double q[6];
    memcpy(q, q0, sizeof q);
    b->n = 0;
    put_row(pr, b, q);
    for (int i = 1; i < m; i++) {
        double d[3];
        int total;
        joint_delta(pr, &q[3], &nodes[6L * chain[i] + 3], d);
        if (follow_edge(pr, cfg->sub_step, q, d, b, &total) != total) {
            return 0;
        }
    }
    return steer_to_goal(pr, q, b) && (b->rows == NULL || b->n <= b->cap);
}

/* Extends the tree from node `from` towards the joint values th by at most
 * one edge; returns the new node, -1 when blocked at once. */
static int extend(const ovf_problem *pr, const ovf_rrt_config *cfg, double *nodes, int *parent, int from,
                  const double th[3], ovf_rrt_result *res)
{
    double d[3], q[6];
    joint_delta(pr, &nodes[6L * from + 3], th, d);
    const double len = norm3(d);
    for (int j = 0; j < 3 && len > cfg->step; j++) {
        d[j] *= cfg->step / len;
    }
    memcpy(q, &nodes[6L * from], sizeof q);
    row_buf none = {NULL, 0, 0};
    int total;
    if (res->nodes >= cfg->max_nodes || follow_edge(pr, cfg->sub_step, q, d, &none, &total) == 0) {
        return -1;
    }
    const int id = res->nodes++;
    memcpy(&nodes[6L * id], q, sizeof q);
    parent[id] = from;
    return id;
}

/* Whether node id reaches the goal region. It is tried from the nodes that
 * come closest to the target pose, and from every 16th node within reach. */
static int reaches_goal(const ovf_problem *pr, const ovf_rrt_config *cfg, const double q[6], int id, double *tried,
                        ovf_rrt_result *res)
{
    double pose[3];
    ffd_gripper_pose(&pr->params, q, pose);
    const double e = hypot(pr->target[0] - pose[0], pr->target[1] - pose[1]);
    if (e < res->best_pos_err) {
        res->best_pos_err = e;
        res->best_node = id;
    }
    const double metric = e + 0.1 * fabs(ffd_wrap_angle(pr->target[2] - pose[2]));
    if (!(e < cfg->connect_radius && (metric < *tried || id % 16 == 0))) {
        return 0;
    }
    *tried = fmin(*tried, metric);
    double qs[6];
    row_buf none = {NULL, 0, 0};
    memcpy(qs, q, sizeof qs);
    return steer_to_goal(pr, qs, &none);
}

/* Grows the tree until a node reaches the goal region; returns that node, -1
 * when the budget runs out. A sample aimed at the target is followed edge
 * after edge until blocked (the "connect" step of RRT-Connect). */
static int grow(const ovf_problem *pr, const ovf_rrt_config *cfg, double *nodes, int *parent, ovf_rrt_result *res)
{
    unsigned long long rng = cfg->seed;
    double tried = INFINITY;
    for (res->iterations = 0; res->iterations < cfg->max_iterations && res->nodes < cfg->max_nodes; res->iterations++) {
        double th[3];
        const int aimed = sample(pr, cfg, &nodes[6L * res->best_node], &rng, th);
        int id = nearest(pr, nodes, res->nodes, th);
        for (int rep = 0; rep < (aimed ? 32 : 1); rep++) {
            id = extend(pr, cfg, nodes, parent, id, th, res);
            if (id < 0) {
                break;
            }
            if (reaches_goal(pr, cfg, &nodes[6L * id], id, &tried, res)) {
                return id;
            }
        }
    }
    return -1;
}

/* Drops joint waypoints while the re-integrated path stays free and reaches
 * the target; trial (m ints) is scratch. */
static int shortcut(const ovf_problem *pr, const ovf_rrt_config *cfg, const double q0[6], const double *nodes,
                    int *chain, int m, int *trial)
{
    unsigned long long rng = cfg->seed ^ 0x5DEECE66DULL;
    row_buf none = {NULL, 0, 0};
    for (int s = 0; s < cfg->shortcuts && m > 2; s++) {
        int i = (int)(uniform(&rng) * m), j = (int)(uniform(&rng) * m);
        if (i > j) {
            const int t = i;
            i = j;
            j = t;
        }
        if (j - i < 2) {
            continue;
        }
        memcpy(trial, chain, sizeof(int) * (size_t)(i + 1));
        memcpy(&trial[i + 1], &chain[j], sizeof(int) * (size_t)(m - j));
        const int mt = m - (j - i - 1);
        if (build_path(pr, cfg, q0, nodes, trial, mt, &none)) {
            memcpy(chain, trial, sizeof(int) * (size_t)mt);
            m = mt;
        }
    }
    return m;
}

ovf_outcome ovf_rrt_plan(const ovf_problem *pr, const ovf_rrt_config *cfg, const double q0[6], double *nodes,
                         int *parent, int *chain, double *path, int path_rows, ovf_rrt_result *res)
{
    memset(res, 0, sizeof *res);
    res->outcome = OVF_BAD_ARG;
    res->best_pos_err = INFINITY;
    ovf_clearances_init(&res->clear);
    if (cfg->max_nodes < 1 || path_rows < 1 || !(cfg->step > 0.0 && cfg->sub_step > 0.0) ||
        !(pr->step_pos > 0.0 && pr->step_ang > 0.0) || ffd_params_check(&pr->params) != FFD_OK || !ovf_finite(q0, 6) ||
        !state_free(pr, q0)) {
        return OVF_BAD_ARG;
    }
    memcpy(nodes, q0, 6 * sizeof(double));
    parent[0] = -1;
    res->nodes = 1;
    res->outcome = OVF_BUDGET;
    const int goal = grow(pr, cfg, nodes, parent, res);
    if (goal < 0) {
        return OVF_BUDGET;
    }
    int m = 0;
    for (int i = goal; i >= 0; i = parent[i]) {
        chain[m++] = i;
    }
    for (int i = 0; i < m / 2; i++) {
        const int t = chain[i];
        chain[i] = chain[m - 1 - i];
        chain[m - 1 - i] = t;
    }
    m = shortcut(pr, cfg, q0, nodes, chain, m, parent); /* the tree's parents are no longer needed */
    row_buf b = {path, 0, path_rows};
    if (!build_path(pr, cfg, q0, nodes, chain, m, &b)) {
        return OVF_BUDGET; /* more rows than path_rows */
    }
    res->rows = b.n;
    res->waypoints = m;
    for (int r = 0; r < b.n; r++) {
        ovf_state_clearances(&pr->params, &pr->shape, &path[(long)OVF_ROW * r], r, &res->clear);
    }
    res->outcome = OVF_REACHED;
    return OVF_REACHED;
}
