/* fallback.c - the fallback planner (section 5's advice when OVF fails): RRT-Connect in joint space under zero momentum. */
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

/* A state inside the joint ranges and collision-free. */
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

/* A state the plan may pass through: free, and J_D well enough conditioned
 * that the gripper reference can be followed by J_D^-1 (eq. 10). */
static int state_ok(const ovf_problem *pr, const ovf_rrt_config *cfg, const double q[6])
{
    double JD[9];
    return state_free(pr, q) && ffd_dynamic_jacobian(&pr->params, q, JD) == FFD_OK && ffd_cond3(JD) <= cfg->cond_max;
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
static int follow_edge(const ovf_problem *pr, const ovf_rrt_config *cfg, double q[6], const double d[3], row_buf *b,
                       int *total)
{
    const int n = (int)fmax(1.0, ceil(norm3(d) / cfg->sub_step));
    const double thd[3] = {d[0] / n, d[1] / n, d[2] / n};
    *total = n;
    for (int k = 0; k < n; k++) {
        double qn[6], qd[6];
        memcpy(qn, q, sizeof qn);
        if (!ovf_kin_step(&pr->params, qn, qd, thd, 1.0) || !state_ok(pr, cfg, qn)) {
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
static int steer_to_goal(const ovf_problem *pr, const ovf_rrt_config *cfg, double q[6], row_buf *b)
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
        if (!goal_rates(pr, q, e, thd) || !ovf_kin_step(&pr->params, q, qd, thd, 1.0) || !state_ok(pr, cfg, q)) {
            return 0;
        }
        put_row(pr, b, q);
    }
    return 0;
}

/* The two trees in one node buffer: the start tree (0) in [0, cap), the goal tree (1) in [cap, 2 cap). */
typedef struct {
    double *nodes; /* q[6] per node */
    int *parent;   /* -1 at a root */
    int base[2];
    int n[2];
    int cap;
    int circular[4]; /* psi_ch and the unlimited joints compare modulo a full turn */
    double psi_mid;  /* rad, chaser orientations sampled: psi_mid +- psi_half (the roots' span and 0.2 rad) */
    double psi_half;
    int scored; /* start-tree nodes whose task metric is known (task_candidate) */
    int cycle;  /* first node of the joint-cycle vertices, after both trees (CYCLE_VERTICES - 1 of them) */
} forest;

static double *node_q(const forest *f, int id)
{
    return &f->nodes[6L * id];
}

static double angle_gap(double d, int circular)
{
    d = fabs(d);
    return (circular && d > RRT_PI) ? 2.0 * RRT_PI - d : d;
}

/* Squared distance in (psi_ch, theta) between two nodes or a node and a sample (both wrapped where circular). */
static double gap2(const forest *f, const double a[4], const double b[4], double best)
{
    double sum = 0.0;
    for (int k = 0; k < 4 && sum < best; k++) {
        const double d = angle_gap(a[k] - b[k], f->circular[k]);
        sum += d * d;
    }
    return sum;
}

/* The node of tree t nearest to x[4] = (psi_ch, theta): a linear scan with early exit per coordinate. */
static int nearest(const forest *f, int t, const double x[4])
{
    int best = f->base[t];
    double best_d = INFINITY;
    for (int i = f->base[t]; i < f->base[t] + f->n[t]; i++) {
        const double d = gap2(f, &f->nodes[6L * i + 2], x, best_d);
        if (d < best_d) {
            best_d = d;
            best = i;
        }
    }
    return best;
}

/* Adds q to tree t under parent (angles wrapped where circular); -1 when the tree is full. */
static int add_node(forest *f, int t, const double q[6], int parent)
{
    if (f->n[t] >= f->cap) {
        return -1;
    }
    const int id = f->base[t] + f->n[t]++;
    double *x = node_q(f, id);
    memmove(x, q, 6 * sizeof(double)); /* q may be x itself (a goal root written in place) */
    for (int k = 0; k < 4; k++) {
        x[2 + k] = f->circular[k] ? ffd_wrap_angle(x[2 + k]) : x[2 + k];
    }
    f->parent[id] = parent;
    return id;
}

/* Extends tree t from node `from` towards the joint values th by at most one
 * edge; returns the new node (*arrived: it has th's joint values), -1 when
 * blocked at once. */
static int extend(const ovf_problem *pr, const ovf_rrt_config *cfg, forest *f, int t, int from, const double th[3],
                  int *arrived)
{
    double d[3], q[6];
    joint_delta(pr, &node_q(f, from)[3], th, d);
    const double len = norm3(d);
    *arrived = len <= cfg->step;
    for (int j = 0; j < 3 && !*arrived; j++) {
        d[j] *= cfg->step / len;
    }
    memcpy(q, node_q(f, from), sizeof q);
    row_buf none = {NULL, 0, 0};
    int total;
    const int done = follow_edge(pr, cfg, q, d, &none, &total);
    *arrived = *arrived && done == total;
    return done == 0 ? -1 : add_node(f, t, q, from);
}

/* The path from `start` (the state at waypoint `from` of chain[0..m)) through
 * the remaining joint waypoints, each edge re-integrated from where the
 * previous one ended, then the goal region. states (may be NULL) gets the
 * state at every waypoint k >= from. 1 when it is free and reaches the target. */
static int build_path(const ovf_problem *pr, const ovf_rrt_config *cfg, const double start[6], const forest *f,
                      const int *chain, int from, int m, row_buf *b, double *states)
{
    double q[6];
    memcpy(q, start, sizeof q);
    if (from == 0) {
        b->n = 0;
        put_row(pr, b, q);
    }
    if (states != NULL) {
        memcpy(&states[6L * from], q, sizeof q);
    }
    for (int i = from + 1; i < m; i++) {
        double d[3];
        int total;
        joint_delta(pr, &q[3], &node_q(f, chain[i])[3], d);
        if (follow_edge(pr, cfg, q, d, b, &total) != total) {
            return 0;
        }
        if (states != NULL) {
            memcpy(&states[6L * i], q, sizeof q);
        }
    }
    return steer_to_goal(pr, cfg, q, b) && (b->rows == NULL || b->n <= b->cap);
}

/* chain: the start tree's branch root .. a, then the goal tree's branch g .. its root. Returns its length. */
static int join_branches(const forest *f, int a, int g, int *chain)
{
    int m = 0;
    for (int i = a; i >= 0; i = f->parent[i]) {
        chain[m++] = i;
    }
    for (int i = 0; i < m / 2; i++) {
        const int t = chain[i];
        chain[i] = chain[m - 1 - i];
        chain[m - 1 - i] = t;
    }
    for (int i = g; i >= 0; i = f->parent[i]) {
        chain[m++] = i;
    }
    return m;
}

/* What the search knows: the lever |p_T - C| that turns a chaser-orientation
 * offset into a gripper offset, the closest approach, the last steering try. */
typedef struct {
    double lever;
    double tried;
} rrt_state;

/* Whether start-tree node a reaches the goal region by steering alone; tried
 * only from nodes nearer to the target pose than any before. */
static int steers_home(const ovf_problem *pr, const ovf_rrt_config *cfg, const forest *f, int a, rrt_state *st,
                       ovf_rrt_result *res)
{
    double pose[3], q[6];
    memcpy(q, node_q(f, a), sizeof q);
    ffd_gripper_pose(&pr->params, q, pose);
    const double e = hypot(pr->target[0] - pose[0], pr->target[1] - pose[1]);
    if (e < res->best_pos_err) {
        res->best_pos_err = e;
        res->best_node = a;
    }
    const double metric = e + 0.1 * fabs(ffd_wrap_angle(pr->target[2] - pose[2]));
    if (!(e < cfg->connect_radius && metric < st->tried)) {
        return 0;
    }
    st->tried = metric;
    row_buf none = {NULL, 0, 0};
    return steer_to_goal(pr, cfg, q, &none);
}

/* Joint cycles: the chaser turns by the line integral of the 1-form omega(theta) . dtheta (zero
 * angular momentum), so a closed joint path turns it by the curvature of omega over the area it
 * encloses and leaves the joints where they were: the holonomy of the free-floating base. */
enum { CYCLE_VERTICES = 16 };

/* A polygonal joint cycle through th0: vertex k = th0 + r ((1 - cos phi_k) u + sin phi_k v), phi_k = 2 pi k / N. */
typedef struct {
    double th0[3];
    double u[3];
    double v[3];
    double r;
} joint_cycle;

static void cycle_vertex(const joint_cycle *c, int k, double th[3])
{
    const double phi = 2.0 * RRT_PI * k / CYCLE_VERTICES;
    for (int j = 0; j < 3; j++) {
        th[j] = c->th0[j] + c->r * ((1.0 - cos(phi)) * c->u[j] + sin(phi) * c->v[j]);
    }
}

/* omega(theta): the chaser's turn per radian of each joint under zero momentum. */
static int turn_form(const ovf_problem *pr, const double th[3], double w[3])
{
    const double q[6] = {0.0, 0.0, 0.0, th[0], th[1], th[2]};
    ffd_zero_momentum z;
    if (ffd_zero_momentum_prepare(&pr->params, q, &z) != FFD_OK) {
        return 0;
    }
    memcpy(w, &z.reaction[6], 3 * sizeof(double));
    return ovf_finite(w, 3);
}

/* The curl (F_23, F_31, F_12) of omega at th by central differences: a small cycle of
 * oriented area A n turns the chaser by about A (curl . n). */
static int turn_curl(const ovf_problem *pr, const double th[3], double c[3])
{
    const double h = 1e-4;
    double dw[3][3]; /* dw[i][j] = d omega_j / d theta_i */
    for (int i = 0; i < 3; i++) {
        double a[3], b[3], wa[3], wb[3];
        memcpy(a, th, sizeof a);
        memcpy(b, th, sizeof b);
        a[i] += h;
        b[i] -= h;
        if (!turn_form(pr, a, wa) || !turn_form(pr, b, wb)) {
            return 0;
        }
        for (int j = 0; j < 3; j++) {
            dw[i][j] = (wa[j] - wb[j]) / (2.0 * h);
        }
    }
    c[0] = dw[1][2] - dw[2][1];
    c[1] = dw[2][0] - dw[0][2];
    c[2] = dw[0][1] - dw[1][0];
    return 1;
}

/* The chaser's turn over one traversal of c (3-point Gauss-Legendre on every side); NAN on failure. */
static double cycle_turn(const ovf_problem *pr, const joint_cycle *c)
{
    static const double node[3] = {0.11270166537925831, 0.5, 0.88729833462074169};
    static const double weight[3] = {5.0 / 18.0, 8.0 / 18.0, 5.0 / 18.0};
    double a[3], sum = 0.0;
    memcpy(a, c->th0, sizeof a);
    for (int k = 1; k <= CYCLE_VERTICES; k++) {
        double b[3];
        cycle_vertex(c, k, b);
        for (int g = 0; g < 3; g++) {
            double x[3], w[3];
            for (int j = 0; j < 3; j++) {
                x[j] = a[j] + node[g] * (b[j] - a[j]);
            }
            if (!turn_form(pr, x, w)) {
                return NAN;
            }
            sum += weight[g] * (w[0] * (b[0] - a[0]) + w[1] * (b[1] - a[1]) + w[2] * (b[2] - a[2]));
        }
        memcpy(a, b, sizeof a);
    }
    return sum;
}

/* Follows `rounds` traversals of c from q (updated) in checked sub-steps; 1 when every state is
 * free. *substeps counts the sub-steps. */
static int follow_cycle(const ovf_problem *pr, const ovf_rrt_config *cfg, double q[6], const joint_cycle *c, int rounds,
                        long *substeps)
{
    row_buf none = {NULL, 0, 0};
    for (int r = 0; r < rounds; r++) {
        for (int k = 1; k <= CYCLE_VERTICES; k++) {
            double th[3], d[3];
            int total;
            cycle_vertex(c, k, th);
            joint_delta(pr, &q[3], th, d);
            const int done = follow_edge(pr, cfg, q, d, &none, &total);
            *substeps += done;
            if (done != total) {
                return 0;
            }
        }
    }
    return 1;
}

/* The radius of c for which `rounds` traversals turn the chaser by dpsi (secant from r = c->r,
 * whose turn is h); 0 when it does not converge within the largest radius. */
static int cycle_radius(const ovf_problem *pr, const ovf_rrt_config *cfg, joint_cycle *c, double h, int rounds,
                        double dpsi)
{
    const double want = dpsi / rounds;
    double r0 = c->r, h0 = h;
    c->r = r0 * sqrt(want / h0);
    for (int it = 0; it < 12; it++) {
        const double hc = cycle_turn(pr, c);
        if (!isfinite(hc)) {
            return 0;
        }
        if (fabs(hc - want) * rounds <= 0.1 * cfg->cycle_tol) {
            return 1;
        }
        const double slope = (hc - h0) / (c->r - r0);
        double next = (fabs(slope) > 1e-12) ? c->r - (hc - want) / slope : c->r * sqrt(want / hc);
        if (!(next > 0.0 && next <= 1.5 * cfg->cycle_radius)) {
            return 0;
        }
        r0 = c->r;
        h0 = hc;
        c->r = next;
    }
    return 0;
}

/* A joint cycle at state q turning the chaser by dpsi in at most cfg->cycle_rounds traversals,
 * every state free: the cycle's plane is normal to the curl of omega at q's joints (the most
 * turn per area), placed on four sides of q in turn. 0 when none fits; *rounds gets the
 * traversals. The work is charged to res->iterations (sub-steps per edge). */
static int plan_cycle(const ovf_problem *pr, const ovf_rrt_config *cfg, const double q[6], double dpsi,
                      joint_cycle *out, int *rounds, ovf_rrt_result *res)
{
    double c[3];
    if (!turn_curl(pr, &q[3], c) || !(norm3(c) > 1e-9)) {
        return 0;
    }
    const double cn = norm3(c), n[3] = {c[0] / cn, c[1] / cn, c[2] / cn};
    int axis = 0; /* the axis least aligned with the normal */
    for (int j = 1; j < 3; j++) {
        axis = fabs(n[j]) < fabs(n[axis]) ? j : axis;
    }
    double u[3] = {0.0, 0.0, 0.0}, v[3];
    u[axis] = 1.0;
    const double un = n[axis];
    for (int j = 0; j < 3; j++) {
        u[j] -= un * n[j];
    }
    const double ul = norm3(u);
    for (int j = 0; j < 3; j++) {
        u[j] /= ul;
    }
    v[0] = n[1] * u[2] - n[2] * u[1];
    v[1] = n[2] * u[0] - n[0] * u[2];
    v[2] = n[0] * u[1] - n[1] * u[0];
    const int per_edge = (int)ceil(cfg->step / cfg->sub_step);
    for (int side = 0; side < 4 && res->iterations < cfg->max_iterations; side++) {
        const double ca = cos(0.5 * RRT_PI * side), sa = sin(0.5 * RRT_PI * side);
        joint_cycle cy;
        memcpy(cy.th0, &q[3], sizeof cy.th0);
        for (int j = 0; j < 3; j++) {
            cy.u[j] = ca * u[j] + sa * v[j];
            cy.v[j] = -sa * u[j] + ca * v[j];
        }
        cy.r = cfg->cycle_radius;
        double h = cycle_turn(pr, &cy);
        if (!(isfinite(h) && fabs(h) > 1e-9)) {
            continue;
        }
        if ((h > 0.0) != (dpsi > 0.0)) { /* the other way round */
            for (int j = 0; j < 3; j++) {
                cy.v[j] = -cy.v[j];
            }
            h = -h;
        }
        const int k = (int)ceil(fabs(dpsi) / fabs(h));
        if (k > cfg->cycle_rounds || !cycle_radius(pr, cfg, &cy, h, k, dpsi)) {
            continue;
        }
        double qc[6];
        long substeps = 0;
        memcpy(qc, q, sizeof qc);
        const int free = follow_cycle(pr, cfg, qc, &cy, k, &substeps);
        res->iterations += (int)((substeps + per_edge - 1) / per_edge);
        if (free && fabs(ffd_wrap_angle(qc[2] - q[2] - dpsi)) <= cfg->cycle_tol) {
            *out = cy;
            *rounds = k;
            return 1;
        }
    }
    return 0;
}

/* Writes the cycle's vertices into the forest's cycle block and splices `rounds` traversals into
 * chain after position k (chain[k] is the node the cycle starts and ends at). Returns the new
 * length, 0 when the chain buffer is too small. */
static int splice_cycle(const ovf_rrt_config *cfg, forest *f, int *chain, int m, int k, const joint_cycle *c,
                        int rounds)
{
    const int add = rounds * CYCLE_VERTICES - 1;
    if (m + add > cfg->max_nodes) {
        return 0;
    }
    for (int i = 1; i < CYCLE_VERTICES; i++) {
        double *x = node_q(f, f->cycle + i - 1);
        memcpy(x, node_q(f, chain[k]), 6 * sizeof(double));
        cycle_vertex(c, i, &x[3]);
    }
    memmove(&chain[k + 1 + add], &chain[k + 1], sizeof(int) * (size_t)(m - k - 1));
    int w = k + 1;
    for (int r = 0; r < rounds; r++) {
        for (int i = 1; i < CYCLE_VERTICES; i++) {
            chain[w++] = f->cycle + i - 1;
        }
        if (r + 1 < rounds) {
            chain[w++] = chain[k];
        }
    }
    return m + add;
}

/* Trees meeting at start-tree node a and goal-tree node g (same joint
 * values): a path when the chaser-orientation offset is small enough for
 * the goal region. Returns the chain length, 0 when not. */
static int try_meeting(const ovf_problem *pr, const ovf_rrt_config *cfg, forest *f, int a, int g, const rrt_state *st,
                       int *chain, ovf_rrt_result *res)
{
    const double delta = angle_gap(node_q(f, a)[2] - node_q(f, g)[2], 1);
    row_buf none = {NULL, 0, 0};
    int m = join_branches(f, a, g, chain);
    int k = 0;
    while (chain[k] != a) {
        k++;
    }
    /* The start tree's branch is free as grown; the goal tree's branch, turned by delta, and the goal region are checked. */
    if (delta * (st->lever + 0.1) <= cfg->connect_radius) {
        res->connections++;
        if (build_path(pr, cfg, node_q(f, a), f, chain, k, m, &none, NULL)) {
            return m;
        }
    }
    /* Else a joint cycle at a turns the chaser by the gap: the goal branch is then followed as grown. */
    joint_cycle cy;
    int rounds;
    if (cfg->cycle_rounds <= 0 ||
        !plan_cycle(pr, cfg, node_q(f, a), ffd_wrap_angle(node_q(f, g)[2] - node_q(f, a)[2]), &cy, &rounds, res)) {
        return 0;
    }
    res->connections++;
    res->cycles++;
    m = splice_cycle(cfg, f, chain, m, k, &cy, rounds);
    return m > 0 && build_path(pr, cfg, node_q(f, a), f, chain, k, m, &none, NULL) ? m : 0;
}

/* A sample (psi_ch, theta): with probability goal_bias for the start tree a
 * goal configuration, else uniform over the joint ranges (a full turn for an
 * unlimited joint) and the chaser orientations between the roots. */
static void sample(const ovf_problem *pr, const ovf_rrt_config *cfg, const forest *f, int t, unsigned long long *rng,
                   double x[4])
{
    if (t == 0 && uniform(rng) < cfg->goal_bias) {
        const int g = f->base[1] + (int)(uniform(rng) * f->n[1]) % f->n[1];
        memcpy(x, &node_q(f, g)[2], 4 * sizeof(double));
        return;
    }
    x[0] = ffd_wrap_angle(f->psi_mid + f->psi_half * (2.0 * uniform(rng) - 1.0));
    for (int j = 0; j < 3; j++) {
        const double lo = unlimited(pr, j) ? -RRT_PI : pr->joint_lo[j];
        const double hi = unlimited(pr, j) ? RRT_PI : pr->joint_hi[j];
        x[1 + j] = lo + uniform(rng) * (hi - lo);
    }
}

/* Tree u follows node `to` of the other tree edge after edge until blocked
 * or there (the "connect" step); returns the node of u that arrived, -1. */
static int connect(const ovf_problem *pr, const ovf_rrt_config *cfg, forest *f, int u, int to, ovf_rrt_result *res)
{
    int id = nearest(f, u, &node_q(f, to)[2]);
    double th[3];
    memcpy(th, &node_q(f, to)[3], sizeof th);
    while (res->iterations < cfg->max_iterations) {
        int arrived;
        res->iterations++;
        id = extend(pr, cfg, f, u, id, th, &arrived);
        if (id < 0) {
            return -1;
        }
        if (arrived) {
            return id;
        }
    }
    return -1;
}

/* The task-space metric of a state: gripper distance to p_T plus 0.1 m/rad x orientation error. */
static double task_metric(const ovf_problem *pr, const double q[6])
{
    double pose[3];
    ffd_gripper_pose(&pr->params, q, pose);
    return hypot(pr->target[0] - pose[0], pr->target[1] - pose[1]) +
           0.1 * fabs(ffd_wrap_angle(pr->target[2] - pose[2]));
}

/* The start-tree node nearest the target pose not yet taken by a task step
 * (metric[id] = INFINITY once taken); -1 when every node was. The metric of
 * the nodes added since the last call is computed first. */
static int task_candidate(const ovf_problem *pr, forest *f, double *metric)
{
    for (; f->scored < f->n[0]; f->scored++) {
        metric[f->base[0] + f->scored] = task_metric(pr, node_q(f, f->base[0] + f->scored));
    }
    int best = -1;
    for (int i = f->base[0]; i < f->base[0] + f->n[0]; i++) {
        if (isfinite(metric[i]) && (best < 0 || metric[i] < metric[best])) {
            best = i;
        }
    }
    return best;
}

/* The task step: the start tree's node nearest the target pose moves one
 * straight joint-space edge (at most cfg->step) along J_D^-1 of its pose
 * error, the Newton step of eq. (10) towards p_T, psi_T; the node is not
 * taken again. The edge is straight in joint space, so rebuilding the path
 * from its waypoints integrates the same states. Returns the new node, -1. */
static int task_step(const ovf_problem *pr, const ovf_rrt_config *cfg, forest *f, double *metric)
{
    const int from = task_candidate(pr, f, metric);
    if (from < 0) {
        return -1;
    }
    metric[from] = INFINITY;
    double q[6], pose[3], d[3];
    memcpy(q, node_q(f, from), sizeof q);
    ffd_gripper_pose(&pr->params, q, pose);
    const double e[3] = {pr->target[0] - pose[0], pr->target[1] - pose[1], ffd_wrap_angle(pr->target[2] - pose[2])};
    ffd_zero_momentum z;
    double JD[9];
    if (ffd_zero_momentum_prepare(&pr->params, q, &z) != FFD_OK) {
        return -1;
    }
    ffd_zero_momentum_dynamic_jacobian(&z, JD);
    if (ffd_solve(3, JD, e, d) != FFD_OK || !ovf_finite(d, 3)) {
        return -1;
    }
    const double len = norm3(d);
    for (int j = 0; j < 3 && len > cfg->step; j++) {
        d[j] *= cfg->step / len;
    }
    row_buf none = {NULL, 0, 0};
    int total;
    if (follow_edge(pr, cfg, q, d, &none, &total) == 0) {
        return -1;
    }
    return add_node(f, 0, q, from);
}

/* RRT-Connect: the trees take turns; the one extended towards a sample is
 * followed by the other. With probability task_bias the start tree's turn is
 * a task step instead. Returns the chain length of the path, 0 when the
 * budget runs out. metric (one double per node) is scratch. */
static int grow(const ovf_problem *pr, const ovf_rrt_config *cfg, forest *f, rrt_state *st, int *chain, double *metric,
                ovf_rrt_result *res)
{
    unsigned long long rng = cfg->seed;
    for (int t = 0; res->iterations < cfg->max_iterations; t = 1 - t) {
        double x[4];
        int arrived;
        int id;
        res->iterations++;
        if (t == 0 && cfg->task_bias > 0.0 && uniform(&rng) < cfg->task_bias) {
            id = task_step(pr, cfg, f, metric);
        } else {
            sample(pr, cfg, f, t, &rng, x);
            id = extend(pr, cfg, f, t, nearest(f, t, x), &x[1], &arrived);
        }
        if (id < 0) {
            continue;
        }
        if (t == 0 && steers_home(pr, cfg, f, id, st, res)) {
            return join_branches(f, id, -1, chain);
        }
        const int other = connect(pr, cfg, f, 1 - t, id, res);
        if (other < 0) {
            continue;
        }
        const int m = try_meeting(pr, cfg, f, t == 0 ? id : other, t == 0 ? other : id, st, chain, res);
        if (m > 0) {
            return m;
        }
    }
    return 0;
}

/* Drops joint waypoints while the re-integrated path stays free and reaches
 * the target; states (m x 6) holds the state at every waypoint of the
 * current chain, so a trial re-integrates only from the dropped span on;
 * trial (m ints) is scratch. */
static int shortcut(const ovf_problem *pr, const ovf_rrt_config *cfg, const forest *f, int *chain, int m,
                    double *states, int *trial)
{
    unsigned long long rng = cfg->seed ^ 0x5DEECE66DULL;
    row_buf none = {NULL, 0, 0};
    if (!build_path(pr, cfg, states, f, chain, 0, m, &none, states)) {
        return m;
    }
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
        if (build_path(pr, cfg, &states[6L * i], f, trial, i, mt, &none, NULL)) {
            memcpy(chain, trial, sizeof(int) * (size_t)mt);
            m = mt;
            (void)build_path(pr, cfg, &states[6L * i], f, chain, i, m, &none, states);
        }
    }
    return m;
}

/* The nodes kept back for the joint cycles spliced in at meetings (none without cycles). */
static int cycle_reserve(const ovf_rrt_config *cfg)
{
    return cfg->cycle_rounds > 0 ? cfg->cycle_rounds * CYCLE_VERTICES : 0;
}

static int rrt_args_ok(const ovf_problem *pr, const ovf_rrt_config *cfg, const double q0[6], int path_rows)
{
    return cfg->max_nodes >= 4 + cycle_reserve(cfg) && path_rows >= 1 && cfg->cycle_rounds >= 0 &&
           (cfg->cycle_rounds == 0 || (cfg->cycle_radius > 0.0 && cfg->cycle_tol > 0.0)) && cfg->step > 0.0 &&
           cfg->sub_step > 0.0 && cfg->goal_grid >= 1 && cfg->goal_roots >= 1 && cfg->cond_max >= 1.0 &&
           pr->step_pos > 0.0 && pr->step_ang > 0.0 && pr->shape.n_obstacles >= 0 &&
           pr->shape.n_obstacles <= OVF_MAX_OBSTACLES && ffd_params_check(&pr->params) == FFD_OK && ovf_finite(q0, 6) &&
           state_free(pr, q0);
}

/* How far the chaser orientation at which the straight joint path from q0
 * to the joints of goal configuration g arrives (zero momentum, steps of
 * 0.1 rad, no collision check) lies from g's own: the nonholonomic mismatch
 * a tree meeting near g would have to close. */
static double arrival_mismatch(const ovf_problem *pr, const double q0[6], const double g[6])
{
    double d[3], q[6], qd[6];
    joint_delta(pr, &q0[3], &g[3], d);
    const int n = (int)fmax(1.0, ceil(norm3(d) / 0.1));
    const double thd[3] = {d[0] / n, d[1] / n, d[2] / n};
    memcpy(q, q0, sizeof q);
    for (int k = 0; k < n; k++) {
        if (!ovf_kin_step(&pr->params, q, qd, thd, 1.0)) {
            return INFINITY;
        }
    }
    return angle_gap(ffd_wrap_angle(q[2] - g[2]), 1);
}

/* Orders the n goal configurations (rows of 6) by arrival_mismatch, the
 * first `keep` only (selection; score is n doubles of scratch). */
static void order_roots(const ovf_problem *pr, const double q0[6], double *goals, int n, int keep, double *score)
{
    for (int i = 0; i < n; i++) {
        score[i] = arrival_mismatch(pr, q0, &goals[6L * i]);
    }
    for (int i = 0; i < keep && i < n; i++) {
        int best = i;
        for (int k = i + 1; k < n; k++) {
            best = score[k] < score[best] ? k : best;
        }
        double row[6];
        memcpy(row, &goals[6L * i], sizeof row);
        memcpy(&goals[6L * i], &goals[6L * best], sizeof row);
        memcpy(&goals[6L * best], row, sizeof row);
        const double s = score[i];
        score[i] = score[best];
        score[best] = s;
    }
}

/* det J_D at q: a continuous function of the joint angles alone (zero momentum is invariant under
 * a rigid motion of the whole system), zero at a dynamic singularity; NAN on failure. */
static double dynamic_det(const ovf_problem *pr, const double q[6])
{
    double J[9];
    if (ffd_dynamic_jacobian(&pr->params, q, J) != FFD_OK) {
        return NAN;
    }
    return J[0] * (J[4] * J[8] - J[5] * J[7]) - J[1] * (J[3] * J[8] - J[5] * J[6]) + J[2] * (J[3] * J[7] - J[4] * J[6]);
}

/* Moves to the front the n goal configurations (rows of 6) a path on which cond(J_D) <= cond_max
 * can reach from q0 at all: state_ok, and det J_D of q0's sign (between opposite signs every
 * path passes det J_D = 0). Returns how many. */
static int reachable_goals(const ovf_problem *pr, const ovf_rrt_config *cfg, const double q0[6], double *goals, int n)
{
    const double d0 = dynamic_det(pr, q0);
    const int sided = state_ok(pr, cfg, q0) && isfinite(d0) && d0 != 0.0; /* else no side is known */
    int kept = 0;
    for (int i = 0; i < n; i++) {
        const double *g = &goals[6L * i];
        if (state_ok(pr, cfg, g) && (!sided || dynamic_det(pr, g) * d0 > 0.0)) {
            memmove(&goals[6L * kept++], g, 6 * sizeof(double));
        }
    }
    return kept;
}

/* The goal configurations rooting the second tree, written at the start of
 * its block; returns how many (res->goal says why none; res->goals_apart
 * counts those left out by reachable_goals). When none is left, every free
 * orientation of the grid is checked before the answer is none. */
static int goal_roots(const ovf_problem *pr, const ovf_rrt_config *cfg, const double q0[6], forest *f, double *score,
                      ovf_rrt_result *res)
{
    const int roots = cfg->goal_roots < f->cap ? cfg->goal_roots : f->cap;
    double *goals = node_q(f, f->base[1]);
    const int cand = cfg->root_candidates <= 0 ? roots : cfg->root_candidates < f->cap ? cfg->root_candidates : f->cap;
    const int spacing = cfg->root_candidates <= 0 ? cfg->goal_spacing : cfg->goal_spacing / 6;
    ovf_goal_configs(pr, q0, cfg->goal_grid, spacing, goals, cand, &res->goal);
    int kept = reachable_goals(pr, cfg, q0, goals, res->goal.written);
    if (kept == 0 && res->goal.status == OVF_GOAL_OK) {
        ovf_goal_configs(pr, q0, cfg->goal_grid, 1, goals, f->cap, &res->goal);
        kept = reachable_goals(pr, cfg, q0, goals, res->goal.written);
    }
    res->goals_apart = res->goal.written - kept;
    if (cfg->root_candidates <= 0) {
        return kept;
    }
    order_roots(pr, q0, goals, kept, roots, score);
    return kept < roots ? kept : roots;
}

/* The two trees: the start tree rooted at q0, the goal tree at free goal configurations. 0 when there is none. */
static int plant(const ovf_problem *pr, const ovf_rrt_config *cfg, const double q0[6], forest *f, double *score,
                 ovf_rrt_result *res)
{
    f->cap = (cfg->max_nodes - cycle_reserve(cfg)) / 2;
    f->base[0] = 0;
    f->base[1] = f->cap;
    f->cycle = 2 * f->cap;
    f->circular[0] = 1;
    for (int j = 0; j < 3; j++) {
        f->circular[1 + j] = unlimited(pr, j);
    }
    (void)add_node(f, 0, q0, -1);
    const int roots = goal_roots(pr, cfg, q0, f, score, res);
    f->psi_mid = ffd_wrap_angle(q0[2]);
    f->psi_half = 0.0;
    for (int i = 0; i < roots; i++) {
        if (state_ok(pr, cfg, node_q(f, f->base[1] + i))) { /* moved down over dropped ones, wrapped */
            const int id = add_node(f, 1, node_q(f, f->base[1] + i), -1);
            f->psi_half = fmax(f->psi_half, angle_gap(node_q(f, id)[2] - f->psi_mid, 1));
        }
    }
    f->psi_half = fmin(RRT_PI, f->psi_half + 0.2);
    return res->goal.status == OVF_GOAL_OK && f->n[1] > 0;
}

ovf_outcome ovf_rrt_plan(const ovf_problem *pr, const ovf_rrt_config *cfg, const double q0[6], double *nodes,
                         int *parent, int *chain, double *work, double *path, int path_rows, ovf_rrt_result *res)
{
    memset(res, 0, sizeof *res);
    res->outcome = OVF_BAD_ARG;
    res->best_pos_err = INFINITY;
    ovf_clearances_init(&res->clear);
    if (!rrt_args_ok(pr, cfg, q0, path_rows)) {
        return OVF_BAD_ARG;
    }
    forest f = {nodes, parent, {0, 0}, {0, 0}, 0, {0, 0, 0, 0}, 0.0, 0.0, 0, 0};
    if (!plant(pr, cfg, q0, &f, work, res)) {
        res->outcome = OVF_INFEASIBLE;
        return OVF_INFEASIBLE;
    }
    double com[2];
    ffd_system_com(&pr->params, q0, com);
    rrt_state st = {hypot(pr->target[0] - com[0], pr->target[1] - com[1]), INFINITY};
    res->outcome = OVF_BUDGET;
    int m = steers_home(pr, cfg, &f, 0, &st, res) ? join_branches(&f, 0, -1, chain) : 0;
    m = m > 0 ? m : grow(pr, cfg, &f, &st, chain, work, res); /* work: scratch until the shortcuts */
    res->nodes = f.n[0] + f.n[1];
    if (m == 0) {
        return OVF_BUDGET;
    }
    memcpy(work, q0, 6 * sizeof(double));
    m = shortcut(pr, cfg, &f, chain, m, work, parent); /* the trees' parents are no longer needed */
    row_buf b = {path, 0, path_rows};
    if (!build_path(pr, cfg, q0, &f, chain, 0, m, &b, NULL)) {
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
