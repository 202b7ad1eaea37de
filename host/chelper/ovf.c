/* ovf.c - the per-step loop of the OVF planner: eqs. (11)-(20) forces, eq. (21) rates, eq. (22) torques, RK4 of eq. (4). */
#include "ovf.h"

#include <math.h>
#include <string.h>

#include "ovf_util.h"

#define OVF_PI 3.14159265358979323846

int ovf_gamma(int z, int i)
{
    /* eq. (18): gamma_i = (-1)^floor((z + 2^(i-1) - 1) / 2^(i-1)) */
    long p = 1L << (i - 1);
    long e = ((long)z + p - 1) / p;
    return (e % 2 == 0) ? 1 : -1;
}

/* The closest pair between link j (segment a-b) and obstacle i, against the
 * obstacle inflated by the link's half width plus the margin (the safe zone
 * of section 3.1): returns that inflated distance, (p_D) on the safe zone's
 * boundary. */
static double safe_zone_closest(const ovf_shape *s, int i, int j, const double a[2], const double b[2],
                                double on_seg[2], double on_zone[2])
{
    const double inflate = 0.5 * s->width[j] + s->margin;
    const double raw = ffd_segment_rect_closest(a, b, &s->obstacles[i], on_seg, on_zone);
    if (inflate > 0.0 && raw > 0.0) {
        for (int c = 0; c < 2; c++) {
            on_zone[c] += inflate * (on_seg[c] - on_zone[c]) / raw;
        }
    }
    return raw - inflate;
}

/* Closest points (p_r)_i, (p_D)_i between the links and each obstacle's safe
 * zone (eq. 11); the link nearest to it carries the force (eq. 21). Also sets
 * blocked[i] (the segment r_g p_T meets the safe zone of link 3, the
 * gripper's) and attraction_off (eq. 11, second case). */
static void closest_points(const ovf_problem *pr, const double pts[8], const double rg[2], const double pT[2],
                           ovf_forces *f)
{
    const ovf_shape *s = &pr->shape;
    for (int i = 0; i < s->n_obstacles; i++) {
        double best = 1e300;
        for (int j = 0; j < 3; j++) {
            double a[2] = {pts[2 * j], pts[2 * j + 1]};
            double b[2] = {pts[2 * j + 2], pts[2 * j + 3]};
            double on_seg[2], on_zone[2];
            double d = safe_zone_closest(s, i, j, a, b, on_seg, on_zone);
            if (d < best) {
                best = d;
                f->pr[i][0] = on_seg[0];
                f->pr[i][1] = on_seg[1];
                f->pD[i][0] = on_zone[0];
                f->pD[i][1] = on_zone[1];
                f->link[i] = j + 1;
            }
        }
        f->d[i] = best;
        double on_seg[2], on_rect[2];
        f->blocked[i] =
            ffd_segment_rect_closest(rg, pT, &s->obstacles[i], on_seg, on_rect) <= 0.5 * s->width[2] + s->margin;
        /* eq. (11): no attraction while an obstacle within d_a lies on the way. */
        if (best <= pr->k.da && f->blocked[i]) {
            f->attraction_off = 1;
        }
    }
}

/* Attraction, eqs. (12)-(13), and its joint rates (eq. 21, attractive term
 * J_D^-1 g_v [F_A; tau_A]), kept as the force and torque parts so the
 * kinematic limit can bound its step. e = ||p_T - r_g||, (ex, ey) = p_T - r_g,
 * dpsi = psi_T - psi_g wrapped. With torque_blocked, eq. (11) switches off
 * F_A only, and tau_A keeps acting while the gripper goes round the obstacle. */
static ffd_status attraction(const ovf_coeffs *k, int torque_blocked, double e, double ex, double ey, double dpsi,
                             ovf_forces *f)
{
    if (!f->attraction_off && e > 0.0) {
        const double mag = k->gA1 * (exp(-k->gA2 * e) + k->gA3);
        f->FA[0] = mag * ex / e;
        f->FA[1] = mag * ey / e;
    }
    if ((!f->attraction_off || torque_blocked) && dpsi != 0.0) {
        /* eq. (13) prints only the magnitude; the torque acts to reduce
         * the orientation error: sign of (psi_T - psi_g), wrapped. */
        const double mag = k->gA1 * (exp(-k->gA4 * fabs(dpsi)) + k->gA5);
        f->FA[2] = (dpsi > 0.0) ? mag : -mag;
    }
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
    return FFD_OK;
}

/* (F_R)_i of eqs. (14)-(20) for obstacle i into f->FR[i]; 0 when it vanishes
 * (outside d_0, or a zero direction). e = ||p_T - r_g||. */
static int repulsive_force(const ovf_coeffs *k, int gamma_i, int i, double e, ovf_forces *f)
{
    const double d = f->d[i];
    if (!(d > 0.0 && d < k->d0)) {
        return 0; /* eq. (14): U_i = 0 */
    }
    const double inv = 1.0 / d - 1.0 / k->d0;
    const double U = 0.5 * k->gP * inv * inv; /* eq. (15) */
    /* eq. (16): the unit vector of the potential's gradient, taken as the
     * text says pointing away from the obstacle, from (p_D)_i to (p_r)_i. */
    const double eta[2] = {(f->pr[i][0] - f->pD[i][0]) / d, (f->pr[i][1] - f->pD[i][1]) / d};
    /* eq. (17): zeta_i = T(gamma_i pi/2) eta_i, a +-90 degree rotation. */
    const double g = (double)gamma_i;
    const double zeta[2] = {-g * eta[1], g * eta[0]};
    /* eq. (19) */
    double c_eta = 1.0;
    if (f->blocked[i]) {
        c_eta = -atan(k->gw * (d - k->dv)) / (0.5 * OVF_PI);
    }
    double v[2] = {c_eta * eta[0] + k->gh * zeta[0], c_eta * eta[1] + k->gh * zeta[1]};
    const double nv = hypot(v[0], v[1]);
    if (!(nv > 0.0)) {
        return 0;
    }
    /* eq. (20) */
    const double mag = k->gR1 * (-exp(-k->gR2 * e) + k->gR3) * U;
    f->FR[i][0] = mag * v[0] / nv;
    f->FR[i][1] = mag * v[1] / nv;
    return 1;
}

/* Repulsion, eqs. (14)-(20), and the repulsive terms of eq. (21) summed into f->th_rep. */
static ffd_status repulsion(const ovf_problem *pr, const int gamma[8], const ffd_zero_momentum *z, double e,
                            ovf_forces *f)
{
    double *th = f->th_rep;
    for (int i = 0; i < pr->shape.n_obstacles; i++) {
        if (!repulsive_force(&pr->k, gamma[i], i, e, f)) {
            continue;
        }
        /* eq. (21): J_Di^# g_v T(phi_i) (F_R)_i. ffd returns J_Di in the
         * inertial frame, where T(phi_i) is the identity (the pseudo-inverse is
         * rotation-equivariant, so the product is frame independent). The
         * point is treated as the end of link j: only joints 1..j move. */
        const int j = f->link[i];
        double Jp[6], Jpinv[6];
        if (ffd_zero_momentum_point_jacobian(z, f->pr[i], j, Jp) != FFD_OK) {
            return FFD_BAD_ARG;
        }
        if (ffd_pinv_2xn(Jp, j, Jpinv) != FFD_OK) {
            continue; /* zero Jacobian: the point cannot move */
        }
        const double fr0 = pr->k.gv * f->FR[i][0], fr1 = pr->k.gv * f->FR[i][1];
        for (int r = 0; r < 3; r++) {
            th[r] += Jpinv[2 * r] * fr0 + Jpinv[2 * r + 1] * fr1;
        }
    }
    return FFD_OK;
}

/* Joint ranges in the field: within joint_band of an end of its range a
 * joint's rate towards that end is scaled by its distance / joint_band, so
 * the joint comes to rest at the end instead of passing it (the rate away
 * from it is unchanged). Factors into f->stop_lo / stop_hi (1: free). */
static void joint_stops(const ovf_problem *pr, const double q[6], ovf_forces *f)
{
    for (int j = 0; j < 3; j++) {
        f->stop_lo[j] = 1.0;
        f->stop_hi[j] = 1.0;
        if (pr->joint_band > 0.0 && isfinite(pr->joint_lo[j]) && isfinite(pr->joint_hi[j])) {
            f->stop_lo[j] = fmin(1.0, fmax(0.0, (q[3 + j] - pr->joint_lo[j]) / pr->joint_band));
            f->stop_hi[j] = fmin(1.0, fmax(0.0, (pr->joint_hi[j] - q[3 + j]) / pr->joint_band));
        }
    }
}

/* thd with the joint stops applied (identity for unlimited joints). */
static void apply_stops(const ovf_forces *f, double thd[3])
{
    for (int j = 0; j < 3; j++) {
        const double s = thd[j] < 0.0 ? f->stop_lo[j] : f->stop_hi[j];
        if (s < 1.0) {
            thd[j] *= s;
        }
    }
}

ffd_status ovf_desired_rates(const ovf_problem *pr, const int gamma[8], const double q[6], double thd_des[3],
                             ovf_forces *forces)
{
    ovf_forces local;
    ovf_forces *f = (forces != NULL) ? forces : &local;
    memset(f, 0, sizeof *f);

    /* One mass matrix per state gives J_D, the point Jacobians and the chaser reaction. */
    ffd_zero_momentum z;
    if (ffd_zero_momentum_prepare(&pr->params, q, &z) != FFD_OK) {
        return FFD_SINGULAR;
    }
    const double *pts = z.pts;
    const double pose[3] = {pts[6], pts[7], q[2] + q[3] + q[4] + q[5]}; /* eqs. (7)-(8) */
    const double rg[2] = {pose[0], pose[1]};
    const double pT[2] = {pr->target[0], pr->target[1]};
    const double ex = pT[0] - rg[0], ey = pT[1] - rg[1];
    const double e = hypot(ex, ey); /* ||p_T - r_g|| */
    const double dpsi = ffd_wrap_angle(pr->target[2] - pose[2]);

    closest_points(pr, pts, rg, pT, f);
    ffd_zero_momentum_dynamic_jacobian(&z, f->JD);
    ffd_status st = attraction(&pr->k, pr->torque_blocked, e, ex, ey, dpsi, f);
    if (st == FFD_OK) {
        st = repulsion(pr, gamma, &z, e, f);
    }
    if (st != FFD_OK) {
        return st;
    }
    for (int r = 0; r < 3; r++) {
        thd_des[r] = f->th_force[r] + f->th_torque[r] + f->th_rep[r];
    }
    joint_stops(pr, q, f);
    apply_stops(f, thd_des);
    if (!ovf_finite(thd_des, 3)) {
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
    ffd_q_from_pose(cv, thd, qdot);
    return 1;
}

/* One RK4 step of the kinematic limit with thd held over the step. */
int ovf_kin_step(const ffd_params *p, double q[6], double qd[6], const double thd[3], double h)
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
    return ovf_finite(q, 6);
}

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
static double kinematic_step(const ovf_problem *pr, const ovf_forces *f, double thd_des[3], double epos, double epsi)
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
        apply_stops(f, thd);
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

int ovf_joint_outside(const ovf_problem *pr, const double q[6])
{
    for (int j = 0; j < 3; j++) {
        if (!(q[3 + j] >= pr->joint_lo[j] && q[3 + j] <= pr->joint_hi[j])) {
            return j + 1;
        }
    }
    return 0;
}

static int plan_args_ok(const ovf_problem *pr, const double q0[6], int path_rows)
{
    return !(pr->shape.n_obstacles < 0 || pr->shape.n_obstacles > OVF_MAX_OBSTACLES || pr->max_steps < 0 ||
             path_rows < pr->max_steps + 1 || ffd_params_check(&pr->params) != FFD_OK ||
             (pr->mode == OVF_DYNAMIC && !(pr->h > 0.0)) ||
             (pr->mode == OVF_KINEMATIC && !(pr->step_pos > 0.0 && pr->step_ang > 0.0)) || !ovf_finite(q0, 6) ||
             (pr->mode != OVF_DYNAMIC && pr->mode != OVF_KINEMATIC));
}

/* Progress of the loop towards the target: the stall detector's state. */
typedef struct {
    double best_metric;
    int since_best;
} ovf_progress;

/* Termination tests of one stored state (collision, target, stall, budget,
 * numeric failure, in that order); -1 to go on. Updates the result's
 * clearances and closest approach. */
static int stop_reason(const ovf_problem *pr, const double q[6], const double pose[3], ffd_status rates, int step,
                       ovf_progress *pg, ovf_result *res)
{
    const double rho = 0.1; /* m per rad: weight of orientation in the progress measure */
    ovf_state_clearances(&pr->params, &pr->shape, q, step, &res->clear);
    res->min_clearance = res->clear.clearance[OVF_KIND_OBSTACLE];
    const double epos = hypot(pr->target[0] - pose[0], pr->target[1] - pose[1]);
    const double epsi = fabs(ffd_wrap_angle(pr->target[2] - pose[2]));
    if (epos < res->best_pos_err) {
        res->best_pos_err = epos;
        res->best_psi_err = epsi;
    }
    const int hit = ovf_collision(&pr->shape, &res->clear);
    if (hit) {
        res->collision_kind = hit - 1;
        return OVF_COLLISION;
    }
    res->limit_joint = ovf_joint_outside(pr, q);
    if (res->limit_joint) {
        return OVF_JOINT_LIMIT;
    }
    if (epos <= pr->tol_pos && epsi <= pr->tol_psi) {
        return OVF_REACHED;
    }
    const double metric = epos + rho * epsi;
    if (metric < 0.99 * pg->best_metric) {
        pg->best_metric = metric;
        pg->since_best = 0;
    } else if (pr->stall_steps > 0 && ++pg->since_best >= pr->stall_steps) {
        return OVF_STALLED;
    }
    if (step >= pr->max_steps) {
        return OVF_BUDGET;
    }
    return rates != FFD_OK ? OVF_NUMERIC : -1;
}

/* One step of the loop from (q, qd) under thd_des over h: eq. (22) torques
 * and RK4 of eq. (4), or the kinematic limit. 0 on a numeric failure. */
static int advance(const ovf_problem *pr, double q[6], double qd[6], const double thd_des[3], double h)
{
    if (pr->mode == OVF_KINEMATIC) {
        return ovf_kin_step(&pr->params, q, qd, thd_des, h);
    }
    /* eq. (22): tau_m = g_u (thd_des - thd); no external forces on the chaser. */
    double Q[6] = {0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
    for (int i = 0; i < 3; i++) {
        Q[3 + i] = pr->k.gu * (thd_des[i] - qd[3 + i]);
    }
    /* eq. (4) integrated with RK4, Q held over the step. */
    return ffd_rk4_step(&pr->params, q, qd, Q, h) == FFD_OK && ovf_finite(q, 6) && ovf_finite(qd, 6);
}

ovf_outcome ovf_plan(const ovf_problem *pr, const int gamma[8], const double q0[6], double *path, int path_rows,
                     ovf_result *res)
{
    memset(res, 0, sizeof *res);
    res->outcome = OVF_BAD_ARG;
    res->min_clearance = 1e300;
    res->best_pos_err = 1e300;
    res->collision_kind = -1;
    ovf_clearances_init(&res->clear);
    if (!plan_args_ok(pr, q0, path_rows)) {
        return OVF_BAD_ARG;
    }
    double q[6], qd[6] = {0.0, 0.0, 0.0, 0.0, 0.0, 0.0}, pose[3];
    memcpy(q, q0, sizeof q);
    ovf_progress pg = {1e300, 0};
    int out = -1;
    int step = 0;
    for (;;) {
        store_row(&pr->params, q, &path[(long)OVF_ROW * step], pose);
        double thd_des[3];
        ovf_forces f;
        const ffd_status rates = ovf_desired_rates(pr, gamma, q, thd_des, &f);
        out = stop_reason(pr, q, pose, rates, step, &pg, res);
        if (out >= 0) {
            break;
        }
        double h = pr->h;
        if (pr->mode == OVF_KINEMATIC) {
            const double epos = hypot(pr->target[0] - pose[0], pr->target[1] - pose[1]);
            h = kinematic_step(pr, &f, thd_des, epos, fabs(ffd_wrap_angle(pr->target[2] - pose[2])));
            if (!(h > 0.0)) {
                out = OVF_STALLED; /* the field vanishes: nothing drives the arm */
                break;
            }
        }
        for (int i = 0; i < 3; i++) {
            if (fabs(thd_des[i]) > res->max_rate) {
                res->max_rate = fabs(thd_des[i]);
            }
        }
        if (!advance(pr, q, qd, thd_des, h)) {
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
    res->final_err[2] = ffd_wrap_angle(pr->target[2] - pose[2]);
    return (ovf_outcome)out;
}
