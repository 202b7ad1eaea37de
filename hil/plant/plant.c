/* plant.c - HIL plant core (see plant.h): drive torque scaling, current-loop lag, friction, tilt, RK4 of eq. (4), encoders. */
#include "plant.h"

#include "mismatch.h"
#include "od.h"

#include <math.h>
#include <string.h>

#define TWO_PI 6.283185307179586476925286766559

/* Default value of a drive object (od.c's table, which drives/ovf-drive.eds is generated from). */
static double od_default(uint16_t index, uint8_t sub)
{
    od_desc e;
    return od_desc_of(hilp_od_slot(index, sub), &e) ? (double)e.def : 0.0;
}

void hilp_config_default(hilp_config *c)
{
    memset(c, 0, sizeof *c);
    ffd_params_paper(&c->body);
    /* the drive's scaling objects: gear ratio 0x6091, rated torque 0x6076, encoder resolution 0x608F
     * (increments per 0x608F sub 2 motor revolutions), polarity 0x607E, max torque 0x6072 */
    double gear = od_default(0x6091, 1) / od_default(0x6091, 2), rated = od_default(0x6076, 0);
    for (int j = 0; j < 3; j++) {
        c->drive[j].gear_ratio = gear;
        c->drive[j].rated_torque_mNm = rated;
        c->drive[j].direction = ((int)od_default(0x607E, 0) & 0xC0) ? -1 : 1;
        c->drive[j].counts_per_rev = od_default(0x608F, 1) / od_default(0x608F, 2) * gear;
        c->drive[j].offset_counts = 0.0;
        c->drive[j].velocity_lsb_rpm = 1.0;
    }
    c->effects = HILP_ALL_EFFECTS;
    c->current_lag_s = 0.002;
    c->torque_limit_Nm = od_default(0x6072, 0) * gear * rated * 1e-6;
    c->coulomb_Nm = 0.08;
    c->viscous_Nm_s = 0.05;
    c->friction_vel_rad_s = 0.01;
    c->encoder_step_counts = 4;
    c->tilt_force_N = 0.003;
    c->tilt_direction_rad = 30.0 * TWO_PI / 360.0;
    c->substep_s = 0.002;
}

static int pos_finite(double x)
{
    return isfinite(x) && x > 0.0;
}

ffd_status hilp_config_check(const hilp_config *c)
{
    if (ffd_params_check(&c->body) != FFD_OK) return FFD_BAD_ARG;
    for (int j = 0; j < 3; j++) {
        const hilp_drive *d = &c->drive[j];
        if (!pos_finite(d->gear_ratio) || !pos_finite(d->rated_torque_mNm) || !pos_finite(d->counts_per_rev) ||
            !isfinite(d->offset_counts) || !pos_finite(d->velocity_lsb_rpm) ||
            (d->direction != 1 && d->direction != -1))
            return FFD_BAD_ARG;
    }
    if ((c->effects & ~(unsigned)HILP_ALL_EFFECTS) != 0) return FFD_BAD_ARG;
    if (!isfinite(c->current_lag_s) || c->current_lag_s < 0.0 || !pos_finite(c->torque_limit_Nm) ||
        !isfinite(c->coulomb_Nm) || c->coulomb_Nm < 0.0 || !isfinite(c->viscous_Nm_s) || c->viscous_Nm_s < 0.0 ||
        !pos_finite(c->friction_vel_rad_s) || c->encoder_step_counts < 1 || !isfinite(c->tilt_force_N) ||
        !isfinite(c->tilt_direction_rad) || !pos_finite(c->substep_s))
        return FFD_BAD_ARG;
    for (int b = 0; b < 4; b++)
        if (!isfinite(c->drag_N_s_m[b]) || c->drag_N_s_m[b] < 0.0 || !isfinite(c->drag_N_m_s[b]) ||
            c->drag_N_m_s[b] < 0.0)
            return FFD_BAD_ARG;
    return FFD_OK;
}

/* 1 / max_j (M^-1)_jj over the joints: the smallest inertia a joint torque ever accelerates. */
static ffd_status joint_inertia_min(const ffd_params *p, const double q[6], double *out)
{
    double M[36], e[6], x[6];
    ffd_mass_matrix(p, q, M);
    double worst = 0.0;
    for (int j = 3; j < 6; j++) {
        memset(e, 0, sizeof e);
        e[j] = 1.0;
        ffd_status st = ffd_solve(6, M, e, x);
        if (st != FFD_OK) return st;
        if (!(x[j] > 0.0) || !isfinite(x[j])) return FFD_SINGULAR;
        if (x[j] > worst) worst = x[j];
    }
    *out = 1.0 / worst;
    return FFD_OK;
}

ffd_status hilp_init(hilp_state *s, const hilp_config *c, const double q0[6])
{
    if (hilp_config_check(c) != FFD_OK) return FFD_BAD_ARG;
    for (int i = 0; i < 6; i++)
        if (!isfinite(q0[i])) return FFD_NONFINITE;
    hilp_state n;
    memset(&n, 0, sizeof n);
    memcpy(n.q, q0, sizeof n.q);
    ffd_status st = joint_inertia_min(&c->body, n.q, &n.inertia_min);
    if (st != FFD_OK) return st;
    *s = n;
    return FFD_OK;
}

double hilp_torque_of_target(const hilp_config *c, int joint, int target_permille)
{
    if (joint < 0 || joint > 2) return 0.0;
    const hilp_drive *d = &c->drive[joint];
    return (double)d->direction * (double)target_permille * d->gear_ratio * d->rated_torque_mNm * 1e-6;
}

int hilp_target_of_torque(const hilp_config *c, int joint, double tau_Nm)
{
    if (joint < 0 || joint > 2 || !isfinite(tau_Nm)) return 0;
    const hilp_drive *d = &c->drive[joint];
    double v = round(1000.0 * (double)d->direction * tau_Nm / (d->gear_ratio * d->rated_torque_mNm / 1000.0));
    if (v > 32767.0) return 32767;
    if (v < -32767.0) return -32767;
    return (int)v;
}

/* Motor rpm of joint j in LSBs of the velocity objects, rounded (docs/can.md section 5). */
static double velocity_lsb(const hilp_state *s, const hilp_config *c, int joint)
{
    const hilp_drive *d = &c->drive[joint];
    double rpm = (double)d->direction * s->qd[3 + joint] * d->gear_ratio * 60.0 / TWO_PI;
    double v = round(rpm / d->velocity_lsb_rpm);
    return isnan(v) ? 0.0 : v;
}

void hilp_measure(const hilp_state *s, const hilp_config *c, int joint, int32_t *position, int16_t *velocity)
{
    if (joint < 0 || joint > 2) {
        *position = 0;
        *velocity = 0;
        return;
    }
    const hilp_drive *d = &c->drive[joint];
    double step = (c->effects & HILP_ENCODER_STEP) ? (double)c->encoder_step_counts : 1.0;
    double raw = d->offset_counts + (double)d->direction * s->q[3 + joint] * d->counts_per_rev / TWO_PI;
    double counts = floor(raw / step) * step;
    if (!isfinite(counts) || fabs(counts) > 9.0e15) counts = 0.0;
    /* A 32-bit position register wraps. */
    *position = (int32_t)(uint32_t)(uint64_t)(int64_t)counts;
    *velocity = (int16_t)fmax(-32767.0, fmin(32767.0, velocity_lsb(s, c, joint)));
}

int32_t hilp_velocity32(const hilp_state *s, const hilp_config *c, int joint)
{
    if (joint < 0 || joint > 2) return 0;
    return (int32_t)fmax(-2147483647.0, fmin(2147483647.0, velocity_lsb(s, c, joint)));
}

/* v += M^-1 E lambda with E the columns of the blocked joints and lambda such that v_j = 0 for every
 * blocked j: the joint constraint torque (on qdd) or the inelastic-lock impulse (on qd). Both are
 * joint-space generalized forces, internal to the system, so momentum stays conserved. */
static ffd_status constrain(const ffd_params *p, const double q[6], unsigned blocked, double v[6])
{
    int idx[3], nb = 0;
    for (int j = 0; j < 3; j++)
        if (blocked & (1u << j)) idx[nb++] = 3 + j;
    if (nb == 0) return FFD_OK;
    double M[36], E[18], X[18], A[9], r[3], lam[3];
    ffd_mass_matrix(p, q, M);
    memset(E, 0, sizeof E);
    for (int k = 0; k < nb; k++)
        E[idx[k] * 3 + k] = 1.0;
    ffd_status st = ffd_solve_multi(6, 3, M, E, X); /* X = M^-1 E (6 x 3, columns past nb unused) */
    if (st != FFD_OK) return st;
    for (int a = 0; a < nb; a++) {
        r[a] = -v[idx[a]];
        for (int b = 0; b < nb; b++)
            A[a * nb + b] = X[idx[a] * 3 + b];
    }
    if ((st = ffd_solve(nb, A, r, lam)) != FFD_OK) return st;
    for (int i = 0; i < 6; i++)
        for (int k = 0; k < nb; k++)
            v[i] += X[i * 3 + k] * lam[k];
    for (int k = 0; k < nb; k++)
        v[idx[k]] = 0.0; /* exactly, not to rounding */
    return FFD_OK;
}

/* Derivatives of (q, qd) with the joint torque tau (delivered, before friction). */
static ffd_status deriv(const hilp_config *c, unsigned blocked, const double q[6], const double qd[6],
                        const double tau[3], double dq[6], double dqd[6])
{
    double Q[6] = {0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
    if (c->effects & HILP_TILT) {
        Q[0] = c->tilt_force_N * cos(c->tilt_direction_rad);
        Q[1] = c->tilt_force_N * sin(c->tilt_direction_rad);
    }
    for (int j = 0; j < 3; j++) {
        double w = qd[3 + j], f = 0.0;
        if (c->effects & HILP_FRICTION) f = c->coulomb_Nm * tanh(w / c->friction_vel_rad_s) + c->viscous_Nm_s * w;
        Q[3 + j] = tau[j] - f;
    }
    hilp_drag_add(&c->body, c->drag_N_s_m, c->drag_N_m_s, q, qd, Q); /* nothing while the coefficients are 0 */
    memcpy(dq, qd, 6 * sizeof(double));
    ffd_status st = ffd_forward_dynamics(&c->body, q, qd, Q, dqd);
    return st == FFD_OK ? constrain(&c->body, q, blocked, dqd) : st;
}

/* Delivered torque t seconds into a sub-step that started at tau0 with command cmd. */
static void lagged(const hilp_config *c, const double tau0[3], const double cmd[3], double t, double out[3])
{
    int lag = (c->effects & HILP_CURRENT_LAG) && c->current_lag_s > 0.0;
    double k = lag ? exp(-t / c->current_lag_s) : 0.0;
    for (int j = 0; j < 3; j++)
        out[j] = cmd[j] + (tau0[j] - cmd[j]) * k;
}

static ffd_status rk4(const hilp_config *c, unsigned blocked, double q[6], double qd[6], double tau[3],
                      const double cmd[3], double h)
{
    double k1q[6], k1v[6], k2q[6], k2v[6], k3q[6], k3v[6], k4q[6], k4v[6], tq[6], tv[6];
    double ta[3], tm[3], tb[3];
    lagged(c, tau, cmd, 0.0, ta);
    lagged(c, tau, cmd, 0.5 * h, tm);
    lagged(c, tau, cmd, h, tb);
    ffd_status st = deriv(c, blocked, q, qd, ta, k1q, k1v);
    if (st != FFD_OK) return st;
    for (int i = 0; i < 6; i++) {
        tq[i] = q[i] + 0.5 * h * k1q[i];
        tv[i] = qd[i] + 0.5 * h * k1v[i];
    }
    if ((st = deriv(c, blocked, tq, tv, tm, k2q, k2v)) != FFD_OK) return st;
    for (int i = 0; i < 6; i++) {
        tq[i] = q[i] + 0.5 * h * k2q[i];
        tv[i] = qd[i] + 0.5 * h * k2v[i];
    }
    if ((st = deriv(c, blocked, tq, tv, tm, k3q, k3v)) != FFD_OK) return st;
    for (int i = 0; i < 6; i++) {
        tq[i] = q[i] + h * k3q[i];
        tv[i] = qd[i] + h * k3v[i];
    }
    if ((st = deriv(c, blocked, tq, tv, tb, k4q, k4v)) != FFD_OK) return st;
    for (int i = 0; i < 6; i++) {
        q[i] += h / 6.0 * (k1q[i] + 2.0 * k2q[i] + 2.0 * k3q[i] + k4q[i]);
        qd[i] += h / 6.0 * (k1v[i] + 2.0 * k2v[i] + 2.0 * k3v[i] + k4v[i]);
        if (!isfinite(q[i]) || !isfinite(qd[i])) return FFD_NONFINITE;
    }
    memcpy(tau, tb, 3 * sizeof(double));
    return FFD_OK;
}

ffd_status hilp_step(hilp_state *s, const hilp_config *c, const double tau_Nm[3], double h)
{
    if (!isfinite(h) || h < 0.0) return FFD_BAD_ARG;
    double cmd[3];
    for (int j = 0; j < 3; j++) {
        if (!isfinite(tau_Nm[j])) return FFD_NONFINITE;
        cmd[j] = tau_Nm[j];
        if (c->effects & HILP_TORQUE_LIMIT) cmd[j] = fmax(-c->torque_limit_Nm, fmin(c->torque_limit_Nm, cmd[j]));
    }
    /* Sub-steps: at most substep_s, and h * stiffness / inertia <= 1 for the friction's slope
     * at rest (RK4 is stable to 2.78 on the negative real axis; 1 keeps it accurate too). */
    double n = ceil(h / c->substep_s - 1e-9);
    if ((c->effects & HILP_FRICTION) && s->inertia_min > 0.0) {
        double k = c->coulomb_Nm / c->friction_vel_rad_s + c->viscous_Nm_s;
        n = fmax(n, ceil(h * k / s->inertia_min - 1e-9));
    }
    if (n < 1.0) n = 1.0;
    if (n > 1e6) return FFD_BAD_ARG;
    double q[6], qd[6], tau[3];
    memcpy(q, s->q, sizeof q);
    memcpy(qd, s->qd, sizeof qd);
    memcpy(tau, s->tau, sizeof tau);
    double hs = h / n;
    long steps = (long)n;
    unsigned blocked = s->blocked & 7u;
    for (long i = 0; i < steps && h > 0.0; i++) {
        ffd_status st = constrain(&c->body, q, blocked, qd); /* lock impact; then rounding only */
        if (st == FFD_OK) st = rk4(c, blocked, q, qd, tau, cmd, hs);
        if (st != FFD_OK) return st;
    }
    memcpy(s->q, q, sizeof q);
    memcpy(s->qd, qd, sizeof qd);
    memcpy(s->tau, tau, sizeof tau);
    memcpy(s->tau_cmd, cmd, sizeof cmd);
    s->t += h;
    s->substeps += h > 0.0 ? steps : 0;
    return FFD_OK;
}

ffd_status hilp_sync(hilp_state *s, const hilp_config *c, const int16_t target_permille[3], const int enabled[3],
                     double h, int32_t position[3], int16_t velocity[3])
{
    double tau[3];
    for (int j = 0; j < 3; j++) {
        hilp_measure(s, c, j, &position[j], &velocity[j]);
        tau[j] = enabled[j] ? hilp_torque_of_target(c, j, target_permille[j]) : 0.0;
    }
    ffd_status st = hilp_step(s, c, tau, h);
    if (st == FFD_OK) s->syncs++;
    return st;
}
