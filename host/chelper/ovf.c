/* ovf.c - the per-step loop of the OVF planner: eqs. (11)-(20) forces, eq. (21) rates, eq. (22) torques, RK4 of eq. (4). */
#include "ovf.h"

#include <math.h>
#include <string.h>

#define OVF_PI 3.14159265358979323846

/* Angle wrapped to (-pi, pi]. */
static double wrap_angle(double a)
{
    double w = fmod(a + OVF_PI, 2.0 * OVF_PI);
    if (w < 0.0) {
        w += 2.0 * OVF_PI;
    }
    return w - OVF_PI;
}

int ovf_gamma(int z, int i)
{
    /* eq. (18): gamma_i = (-1)^floor((z + 2^(i-1) - 1) / 2^(i-1)) */
    long p = 1L << (i - 1);
    long e = ((long)z + p - 1) / p;
    return (e % 2 == 0) ? 1 : -1;
}

static int finite_n(const double *v, int n)
{
    for (int i = 0; i < n; i++) {
        if (!isfinite(v[i])) {
            return 0;
        }
    }
    return 1;
}

/* Distance from point c to segment a-b. */
static double point_segment_distance(const double c[2], const double a[2], const double b[2])
{
    const double dx = b[0] - a[0], dy = b[1] - a[1];
    const double len2 = dx * dx + dy * dy;
    double t = len2 > 0.0 ? ((c[0] - a[0]) * dx + (c[1] - a[1]) * dy) / len2 : 0.0;
    t = t < 0.0 ? 0.0 : (t > 1.0 ? 1.0 : t);
    return hypot(a[0] + t * dx - c[0], a[1] + t * dy - c[1]);
}

/* Smallest link-obstacle distance at q if it is below `best`, else a value
 * >= best: a segment farther from the rectangle's centre than best plus its
 * half-diagonal cannot be closer than best, so the exact test is skipped. */
static double clearance_below(const ffd_params *p, const ffd_rect *obstacles, int n_obstacles, const double q[6],
                              double best)
{
    double pts[8];
    ffd_joint_positions(p, q, pts);
    for (int i = 0; i < n_obstacles; i++) {
        const double half_diag = 0.5 * hypot(obstacles[i].width, obstacles[i].height);
        for (int j = 0; j < 3; j++) {
            const double a[2] = {pts[2 * j], pts[2 * j + 1]};
            const double b[2] = {pts[2 * j + 2], pts[2 * j + 3]};
            if (point_segment_distance(obstacles[i].center, a, b) - half_diag >= best) {
                continue;
            }
            double on_seg[2], on_rect[2];
            const double d = ffd_segment_rect_closest(a, b, &obstacles[i], on_seg, on_rect);
            if (d < best) {
                best = d;
            }
        }
    }
    return best;
}

double ovf_clearance(const ffd_params *p, const ffd_rect *obstacles, int n_obstacles, const double q[6])
{
    return clearance_below(p, obstacles, n_obstacles, q, 1e300);
}

double ovf_path_clearance(const ffd_params *p, const ffd_rect *obstacles, int n_obstacles,
                          const double *q_rows, int n, int *worst_row)
{
    double best = 1e300;
    int worst = 0;
    for (int r = 0; r < n; r++) {
        const double d = clearance_below(p, obstacles, n_obstacles, &q_rows[6L * r], best);
        if (d < best) {
            best = d;
            worst = r;
        }
    }
    if (worst_row != NULL) {
        *worst_row = worst;
    }
    return best;
}

ffd_status ovf_desired_rates(const ovf_problem *pr, const int gamma[8], const double q[6],
                             double thd_des[3], ovf_forces *forces)
{
    const ovf_coeffs *k = &pr->k;
    const ffd_params *p = &pr->params;
    ovf_forces local;
    ovf_forces *f = (forces != NULL) ? forces : &local;
    memset(f, 0, sizeof *f);

    /* One mass matrix per state gives J_D, the point Jacobians and the chaser reaction. */
    ffd_zero_momentum z;
    if (ffd_zero_momentum_prepare(p, q, &z) != FFD_OK) {
        return FFD_SINGULAR;
    }
    const double *pts = z.pts;
    const double pose[3] = {pts[6], pts[7], q[2] + q[3] + q[4] + q[5]};   /* eqs. (7)-(8) */
    const double rg[2] = {pose[0], pose[1]};
    const double pT[2] = {pr->target[0], pr->target[1]};
    const double ex = pT[0] - rg[0], ey = pT[1] - rg[1];
    const double e = hypot(ex, ey);                 /* ||p_T - r_g|| */
    const double dpsi = wrap_angle(pr->target[2] - pose[2]);

    /* Closest points (p_r)_i, (p_D)_i between the links and each obstacle
     * (eq. 11); the link nearest to the obstacle carries the force (eq. 21). */
    for (int i = 0; i < pr->n_obstacles; i++) {
        double best = 1e300;
        for (int j = 0; j < 3; j++) {
            double a[2] = {pts[2 * j], pts[2 * j + 1]};
            double b[2] = {pts[2 * j + 2], pts[2 * j + 3]};
            double on_seg[2], on_rect[2];
            double d = ffd_segment_rect_closest(a, b, &pr->obstacles[i], on_seg, on_rect);
            if (d < best) {
                best = d;
                f->pr[i][0] = on_seg[0];
                f->pr[i][1] = on_seg[1];
                f->pD[i][0] = on_rect[0];
                f->pD[i][1] = on_rect[1];
                f->link[i] = j + 1;
            }
        }
        f->d[i] = best;
        f->blocked[i] = ffd_segment_rect_intersects(rg, pT, &pr->obstacles[i]);
        /* eq. (11): no attraction while an obstacle within d_a lies on the way. */
        if (best <= k->da && f->blocked[i]) {
            f->attraction_off = 1;
        }
    }

    /* Attraction, eqs. (12)-(13). */
    if (!f->attraction_off) {
        if (e > 0.0) {
            const double mag = k->gA1 * (exp(-k->gA2 * e) + k->gA3);
            f->FA[0] = mag * ex / e;
            f->FA[1] = mag * ey / e;
        }
        if (dpsi != 0.0) {
            /* eq. (13) prints only the magnitude; the torque acts to reduce
             * the orientation error: sign of (psi_T - psi_g), wrapped. */
            const double mag = k->gA1 * (exp(-k->gA4 * fabs(dpsi)) + k->gA5);
            f->FA[2] = (dpsi > 0.0) ? mag : -mag;
        }
    }

    /* eq. (21), attractive term: J_D^-1 g_v [F_A; tau_A], kept as the
     * force and torque parts so the kinematic limit can bound its step. */
    ffd_zero_momentum_dynamic_jacobian(&z, f->JD);
    if (f->FA[0] != 0.0 || f->FA[1] != 0.0) {
        const double w[3] = {k->gv * f->FA[0], k->gv * f->FA[1], 0.0};
        if (ffd_solve(3, f->JD, w, f->th_force) != FFD_OK) {
            return FFD_SINGULAR;
        }
    }
    if (f->FA[2] != 0.0) {
        const double w[3] = {0.0, 0.0, k->gv * f->FA[2]};
        if (ffd_solve(3, f->JD, w, f->th_torque) != FFD_OK) {
            return FFD_SINGULAR;
        }
    }
    double *th = f->th_rep;

    /* Repulsion, eqs. (14)-(20), and the repulsive terms of eq. (21). */
    for (int i = 0; i < pr->n_obstacles; i++) {
        const double d = f->d[i];
        if (!(d > 0.0 && d < k->d0)) {
            continue;                                   /* eq. (14): U_i = 0 */
        }
        const double inv = 1.0 / d - 1.0 / k->d0;
        const double U = 0.5 * k->gP * inv * inv;       /* eq. (15) */
        /* eq. (16): the unit vector of the potential's gradient, taken as the
         * text says pointing away from the obstacle, from (p_D)_i to (p_r)_i. */
        const double eta[2] = {(f->pr[i][0] - f->pD[i][0]) / d, (f->pr[i][1] - f->pD[i][1]) / d};
        /* eq. (17): zeta_i = T(gamma_i pi/2) eta_i, a +-90 degree rotation. */
        const double g = (double)gamma[i];
        const double zeta[2] = {-g * eta[1], g * eta[0]};
        /* eq. (19) */
        double c_eta = 1.0;
        if (f->blocked[i]) {
            c_eta = -atan(k->gw * (d - k->dv)) / (0.5 * OVF_PI);
        }
        double v[2] = {c_eta * eta[0] + k->gh * zeta[0], c_eta * eta[1] + k->gh * zeta[1]};
        const double nv = hypot(v[0], v[1]);
        if (!(nv > 0.0)) {
            continue;
        }
        /* eq. (20) */
        const double mag = k->gR1 * (-exp(-k->gR2 * e) + k->gR3) * U;
        f->FR[i][0] = mag * v[0] / nv;
        f->FR[i][1] = mag * v[1] / nv;
        /* eq. (21): J_Di^# g_v T(phi_i) (F_R)_i. ffd returns J_Di in the
         * inertial frame, where T(phi_i) is the identity (the pseudo-inverse is
         * rotation-equivariant, so the product is frame independent). The
         * point is treated as the end of link j: only joints 1..j move. */
        const int j = f->link[i];
        double Jp[6], Jpinv[6];
        if (ffd_zero_momentum_point_jacobian(&z, f->pr[i], j, Jp) != FFD_OK) {
            return FFD_BAD_ARG;
        }
        if (ffd_pinv_2xn(Jp, j, Jpinv) != FFD_OK) {
            continue;                                   /* zero Jacobian: the point cannot move */
        }
        const double fr0 = k->gv * f->FR[i][0], fr1 = k->gv * f->FR[i][1];
        for (int r = 0; r < 3; r++) {
            th[r] += Jpinv[2 * r] * fr0 + Jpinv[2 * r + 1] * fr1;
        }
    }
    for (int r = 0; r < 3; r++) {
        thd_des[r] = f->th_force[r] + f->th_torque[r] + th[r];
    }
    if (!finite_n(thd_des, 3)) {
        return FFD_NONFINITE;
    }
    return FFD_OK;
}

/* Kinematic-limit derivative: qdot = [chaser velocity from zero momentum; thd]. */
static int kin_deriv(const ffd_params *p, const double q[6], const double thd[3], double qdot[6])
{
    double cv[3];
    ffd_zero_momentum z;
    if (ffd_zero_momentum_prepare(p, q, &z) != FFD_OK) {
        return 0;
    }
    ffd_zero_momentum_chaser_velocity(&z, thd, cv);
    qdot[0] = cv[0];
    qdot[1] = cv[1];
    qdot[2] = cv[2];
    qdot[3] = thd[0];
    qdot[4] = thd[1];
    qdot[5] = thd[2];
    return 1;
}

/* One RK4 step of the kinematic limit with thd held over the step. */
static int kin_step(const ffd_params *p, double q[6], double qd[6], const double thd[3], double h)
{
    double k1[6], k2[6], k3[6], k4[6], qt[6];
    if (!kin_deriv(p, q, thd, k1)) {
        return 0;
    }
    for (int i = 0; i < 6; i++) {
        qt[i] = q[i] + 0.5 * h * k1[i];
    }
    if (!kin_deriv(p, qt, thd, k2)) {
        return 0;
    }
    for (int i = 0; i < 6; i++) {
        qt[i] = q[i] + 0.5 * h * k2[i];
    }
    if (!kin_deriv(p, qt, thd, k3)) {
        return 0;
    }
    for (int i = 0; i < 6; i++) {
        qt[i] = q[i] + h * k3[i];
    }
    if (!kin_deriv(p, qt, thd, k4)) {
        return 0;
    }
    for (int i = 0; i < 6; i++) {
        q[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        qd[i] = k1[i];
    }
    return finite_n(q, 6);
}

/* The kinematic limit's step: the time step h_k is chosen so that the gripper
 * moves at most step_pos and no joint or the gripper turns more than step_ang
 * (the path then does not depend on g_v, which only sets its time scale).
 * Within one step of the target the attractive terms are scaled down so the
 * step lands on p_T / psi_T instead of jumping over it: the discrete form of
 * the sliding motion that eqs. (12)-(13) produce at the target. thd_des is
 * updated accordingly. Returns h_k (0 when nothing moves). */
/* Step h_k that moves the gripper at most step_pos and turns no joint and
 * not the gripper by more than step_ang under the rates thd (0: no motion). */
static double step_for_rates(const ovf_problem *pr, const double JD[9], const double thd[3])
{
    double v[3];
    for (int r = 0; r < 3; r++) {
        v[r] = JD[3 * r] * thd[0] + JD[3 * r + 1] * thd[1] + JD[3 * r + 2] * thd[2];
    }
    double ang = fabs(v[2]);
    for (int r = 0; r < 3; r++) {
        if (fabs(thd[r]) > ang) {
            ang = fabs(thd[r]);
        }
    }
    const double rate = fmax(hypot(v[0], v[1]) / pr->step_pos, ang / pr->step_ang); /* 1 / h_k */
    if (!(rate > 0.0) || !isfinite(rate)) {
        return 0.0;
    }
    return 1.0 / rate;
}

/* The kinematic limit's step: the time step h_k is chosen so that the gripper
 * moves at most step_pos and no joint or the gripper turns more than step_ang
 * (the path then does not depend on g_v, which only sets its time scale).
 * Within one step of the target the attractive terms are scaled down so the
 * step lands on p_T / psi_T instead of jumping over it: the discrete form of
 * the sliding motion that eqs. (12)-(13) produce at the target. Scaling the
 * attraction lets h_k grow again, so h_k and the scale factors are iterated
 * to their fixed point a few times. thd_des is updated. Returns h_k (0 when
 * nothing moves). */
static double kinematic_step(const ovf_problem *pr, const ovf_forces *f, double thd_des[3], double epos,
                             double epsi)
{
    const double fa = hypot(f->FA[0], f->FA[1]);
    const double ta = fabs(f->FA[2]);
    double h = step_for_rates(pr, f->JD, thd_des);
    for (int it = 0; it < 6 && h > 0.0; it++) {
        /* Attractive displacement per step is exactly g_v h F_A (J_D J_D^-1 = I). */
        const double a_force = (fa > 0.0 && pr->k.gv * h * fa > epos) ? epos / (pr->k.gv * h * fa) : 1.0;
        const double a_torque = (ta > 0.0 && pr->k.gv * h * ta > epsi) ? epsi / (pr->k.gv * h * ta) : 1.0;
        double thd[3];
        for (int r = 0; r < 3; r++) {
            thd[r] = a_force * f->th_force[r] + a_torque * f->th_torque[r] + f->th_rep[r];
        }
        const double h_next = step_for_rates(pr, f->JD, thd);
        if (!(h_next > 0.0) || h_next <= h * (1.0 + 1e-9) || it == 5) {
            /* h_k no longer grows (or the last iteration): keep this pair. */
            for (int r = 0; r < 3; r++) {
                thd_des[r] = thd[r];
            }
            break;
        }
        h = h_next;
    }
    return h;
}

static void store_row(const ffd_params *p, const double q[6], double *row, double pose[3])
{
    ffd_gripper_pose(p, q, pose);
    memcpy(row, q, 6 * sizeof(double));
    row[6] = pose[0];
    row[7] = pose[1];
    row[8] = pose[2];
}

ovf_outcome ovf_plan(const ovf_problem *pr, const int gamma[8], const double q0[6], double *path,
                     int path_rows, ovf_result *res)
{
    memset(res, 0, sizeof *res);
    res->outcome = OVF_BAD_ARG;
    res->min_clearance = 1e300;
    res->best_pos_err = 1e300;
    if (pr->n_obstacles < 0 || pr->n_obstacles > OVF_MAX_OBSTACLES || pr->max_steps < 0 ||
        path_rows < pr->max_steps + 1 || ffd_params_check(&pr->params) != FFD_OK ||
        (pr->mode == OVF_DYNAMIC && !(pr->h > 0.0)) ||
        (pr->mode == OVF_KINEMATIC && !(pr->step_pos > 0.0 && pr->step_ang > 0.0)) ||
        !finite_n(q0, 6) || (pr->mode != OVF_DYNAMIC && pr->mode != OVF_KINEMATIC)) {
        return OVF_BAD_ARG;
    }
    const ffd_params *p = &pr->params;
    double q[6], qd[6] = {0.0, 0.0, 0.0, 0.0, 0.0, 0.0}, pose[3];
    memcpy(q, q0, sizeof q);
    const double rho = 0.1;     /* m per rad: weight of orientation in the progress measure */
    double best_metric = 1e300;
    int since_best = 0;
    ovf_outcome out = OVF_BUDGET;
    int step = 0;
    for (;;) {
        store_row(p, q, &path[(long)OVF_ROW * step], pose);
        /* The forces of this state; their closest distances d_i are also the
         * collision check (min over obstacles of the link-obstacle distance). */
        double thd_des[3];
        ovf_forces f;
        const ffd_status rates = ovf_desired_rates(pr, gamma, q, thd_des, &f);
        double clear = 1e300;
        if (rates == FFD_OK) {
            for (int i = 0; i < pr->n_obstacles; i++) {
                clear = fmin(clear, f.d[i]);
            }
        } else {
            clear = ovf_clearance(p, pr->obstacles, pr->n_obstacles, q);
        }
        if (clear < res->min_clearance) {
            res->min_clearance = clear;
        }
        const double epos = hypot(pr->target[0] - pose[0], pr->target[1] - pose[1]);
        const double epsi = fabs(wrap_angle(pr->target[2] - pose[2]));
        if (epos < res->best_pos_err) {
            res->best_pos_err = epos;
            res->best_psi_err = epsi;
        }
        if (clear <= pr->margin) {
            out = OVF_COLLISION;
            break;
        }
        if (epos <= pr->tol_pos && epsi <= pr->tol_psi) {
            out = OVF_REACHED;
            break;
        }
        const double metric = epos + rho * epsi;
        if (metric < 0.99 * best_metric) {
            best_metric = metric;
            since_best = 0;
        } else if (pr->stall_steps > 0 && ++since_best >= pr->stall_steps) {
            out = OVF_STALLED;
            break;
        }
        if (step >= pr->max_steps) {
            out = OVF_BUDGET;
            break;
        }
        if (rates != FFD_OK) {
            out = OVF_NUMERIC;
            break;
        }
        double h = pr->h;
        if (pr->mode == OVF_KINEMATIC) {
            h = kinematic_step(pr, &f, thd_des, epos, fabs(wrap_angle(pr->target[2] - pose[2])));
            if (!(h > 0.0)) {
                out = OVF_STALLED;      /* the field vanishes: nothing drives the arm */
                break;
            }
        }
        for (int i = 0; i < 3; i++) {
            if (fabs(thd_des[i]) > res->max_rate) {
                res->max_rate = fabs(thd_des[i]);
            }
        }
        if (pr->mode == OVF_DYNAMIC) {
            /* eq. (22): tau_m = g_u (thd_des - thd); no external forces on the chaser. */
            double Q[6] = {0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
            for (int i = 0; i < 3; i++) {
                Q[3 + i] = pr->k.gu * (thd_des[i] - qd[3 + i]);
            }
            /* eq. (4) integrated with RK4, Q held over the step. */
            if (ffd_rk4_step(p, q, qd, Q, h) != FFD_OK || !finite_n(q, 6) || !finite_n(qd, 6)) {
                out = OVF_NUMERIC;
                break;
            }
        } else if (!kin_step(p, q, qd, thd_des, h)) {
            out = OVF_NUMERIC;
            break;
        }
        res->plan_time += h;
        step++;
    }
    res->outcome = out;
    res->steps = step;
    res->final_err[0] = pr->target[0] - pose[0];
    res->final_err[1] = pr->target[1] - pose[1];
    res->final_err[2] = wrap_angle(pr->target[2] - pose[2]);
    return out;
}

/* Derivative of the reference-following simulation at one reference row. */
static ffd_status follow_deriv(const ffd_params *p, const double q[6], const double ref[6], double k_fb,
                               double qdot[6])
{
    double pose[3], JD[9], u[3], thd[3], cv[3];
    ffd_zero_momentum z;
    ffd_status st = ffd_zero_momentum_prepare(p, q, &z);
    if (st != FFD_OK) {
        return st;
    }
    pose[0] = z.pts[6];                        /* eqs. (7)-(8) from the same evaluation */
    pose[1] = z.pts[7];
    pose[2] = q[2] + q[3] + q[4] + q[5];
    ffd_zero_momentum_dynamic_jacobian(&z, JD);
    for (int i = 0; i < 3; i++) {
        u[i] = ref[3 + i] + k_fb * (ref[i] - pose[i]);
    }
    st = ffd_solve(3, JD, u, thd);            /* eq. (10): thd = J_D^-1 [v_g; w_g] */
    if (st != FFD_OK) {
        return st;
    }
    ffd_zero_momentum_chaser_velocity(&z, thd, cv); /* zero linear and angular momentum */
    qdot[0] = cv[0];
    qdot[1] = cv[1];
    qdot[2] = cv[2];
    qdot[3] = thd[0];
    qdot[4] = thd[1];
    qdot[5] = thd[2];
    return finite_n(qdot, 6) ? FFD_OK : FFD_NONFINITE;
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
    return finite_n(q, 6) ? FFD_OK : FFD_NONFINITE;
}

/*
 * RK4 steps of m output intervals (H = m h); the rows in between are the
 * cubic Hermite interpolant of the two nodes with the ODE's own derivatives
 * there (error O(H^4): below 1e-8 m on these smooth references at H = 10 ms).
 * A shorter last step takes the intervals that remain. The midpoint of every
 * step lies on the half-interval grid of ref.
 */
ffd_status ovf_follow(const ffd_params *p, const double q0[6], int n, double h, int m, const double *ref,
                      double k_fb, double *q_out)
{
    if (n < 0 || m < 1 || !(h > 0.0) || ffd_params_check(p) != FFD_OK || !finite_n(q0, 6)) {
        return FFD_BAD_ARG;
    }
    double q[6], d[6], d_prev[6];
    memcpy(q, q0, sizeof q);
    memcpy(q_out, q, sizeof q);
    int j = 0;                                   /* output index of the current node */
    int last = 0;                                /* intervals of the step into node j */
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

ffd_status ovf_rk4_steps(const ffd_params *p, double q[6], double qd[6], const double Q[6], double h, int n)
{
    for (int i = 0; i < n; i++) {
        const ffd_status st = ffd_rk4_step(p, q, qd, Q, h);
        if (st != FFD_OK) {
            return st;
        }
    }
    return FFD_OK;
}

void ovf_spline_second(int n, const double *u, const double *y, double *m, double *work)
{
    for (int i = 0; i < 3 * n; i++) {
        m[i] = 0.0;
    }
    if (n < 3) {
        return;
    }
    /* Rows k = 1..n-2: h_{k-1} m_{k-1} + 2 (h_{k-1} + h_k) m_k + h_k m_{k+1}
     * = 6 ((y_{k+1} - y_k) / h_k - (y_k - y_{k-1}) / h_{k-1}), m_0 = m_{n-1} = 0.
     * Thomas algorithm: work[k] holds the modified super-diagonal, m the
     * modified right-hand side, then back substitution in place. */
    for (int k = 1; k <= n - 2; k++) {
        const double hl = u[k] - u[k - 1], hr = u[k + 1] - u[k];
        const double denom = 2.0 * (hl + hr) - (k > 1 ? hl * work[k - 1] : 0.0);
        work[k] = hr / denom;
        for (int c = 0; c < 3; c++) {
            const double rhs = 6.0 * ((y[3 * (k + 1) + c] - y[3 * k + c]) / hr - (y[3 * k + c] - y[3 * (k - 1) + c]) / hl);
            m[3 * k + c] = (rhs - (k > 1 ? hl * m[3 * (k - 1) + c] : 0.0)) / denom;
        }
    }
    for (int k = n - 3; k >= 1; k--) {
        for (int c = 0; c < 3; c++) {
            m[3 * k + c] -= work[k] * m[3 * (k + 1) + c];
        }
    }
}

void ovf_spline_reference(int n, const double *u, const double *y, const double *m, double t_f, const double *t,
                          int nt, double *out)
{
    for (int r = 0; r < nt; r++) {
        double tau = t[r] / t_f;
        tau = tau < 0.0 ? 0.0 : (tau > 1.0 ? 1.0 : tau);
        const double uu = tau * tau * tau * (10.0 + tau * (-15.0 + 6.0 * tau));
        const double du = 30.0 * tau * tau * (1.0 - tau) * (1.0 - tau) / t_f;
        /* Interval i with u[i] <= uu < u[i + 1] (the last one for uu = 1). */
        int lo = 0, hi = n - 1;
        while (hi - lo > 1) {
            const int mid = (lo + hi) / 2;
            if (u[mid] <= uu) {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        const double h = u[lo + 1] - u[lo];
        const double a = (u[lo + 1] - uu) / h, b = 1.0 - a;
        double *o = &out[6L * r];
        for (int c = 0; c < 3; c++) {
            const double y0 = y[3 * lo + c], y1 = y[3 * (lo + 1) + c];
            const double m0 = m[3 * lo + c], m1 = m[3 * (lo + 1) + c];
            o[c] = a * y0 + b * y1 + ((a * a * a - a) * m0 + (b * b * b - b) * m1) * (h * h / 6.0);
            const double slope = (y1 - y0) / h + ((1.0 - 3.0 * a * a) * m0 + (3.0 * b * b - 1.0) * m1) * (h / 6.0);
            o[3 + c] = slope * du;
        }
    }
}
