/* control.c - eq. (23) tracking law with feed-forward, anti-windup joint PID, vision/encoder pose estimator. */
#include "control.h"

#include <math.h>
#include <string.h>

static void pose_error(const double pose[3], const double pose_ref[3], double err[3])
{
    err[0] = pose_ref[0] - pose[0];
    err[1] = pose_ref[1] - pose[1];
    err[2] = ffd_wrap_angle(pose_ref[2] - pose[2]);
}

ffd_status fw_control_law(const ffd_params *p, const double q[6], const double pose[3], const double pose_ref[3],
                          const double vel_ref[3], double g_c, int feedforward, double cond_max, double dtheta_cmd[3],
                          double *cond, double err_out[3])
{
    ffd_zero_momentum z;
    ffd_status s = ffd_zero_momentum_prepare(p, q, &z);
    if (s != FFD_OK) {
        pose_error(pose, pose_ref, err_out);
        dtheta_cmd[0] = dtheta_cmd[1] = dtheta_cmd[2] = 0.0;
        *cond = 0.0;
        return s;
    }
    return fw_control_law_at(&z, pose, pose_ref, vel_ref, g_c, feedforward, cond_max, dtheta_cmd, cond, err_out);
}

ffd_status fw_control_law_at(const ffd_zero_momentum *z, const double pose[3], const double pose_ref[3],
                             const double vel_ref[3], double g_c, int feedforward, double cond_max,
                             double dtheta_cmd[3], double *cond, double err_out[3])
{
    dtheta_cmd[0] = dtheta_cmd[1] = dtheta_cmd[2] = 0.0;
    *cond = 0.0;
    pose_error(pose, pose_ref, err_out);
    double v[3];
    for (int i = 0; i < 3; i++) {
        v[i] = g_c * err_out[i] + (feedforward ? vel_ref[i] : 0.0);
        if (!isfinite(v[i])) return FFD_NONFINITE;
    }
    double JD[9];
    ffd_zero_momentum_dynamic_jacobian(z, JD);
    for (int i = 0; i < 9; i++)
        if (!isfinite(JD[i])) return FFD_NONFINITE;
    double JDinv[9], x[3];
    if (ffd_inv3_cond(JD, JDinv, cond) != FFD_OK || !(*cond <= cond_max)) return FFD_SINGULAR;
    for (int i = 0; i < 3; i++) {
        x[i] = JDinv[3 * i] * v[0] + JDinv[3 * i + 1] * v[1] + JDinv[3 * i + 2] * v[2];
        if (!isfinite(x[i])) return FFD_NONFINITE;
    }
    memcpy(dtheta_cmd, x, sizeof x);
    return FFD_OK;
}

double fw_joint_damping(double kp, double kd, double inertia, double zeta)
{
    if (!(inertia > 0.0) || !isfinite(inertia) || !(kp > 0.0) || !(zeta > 0.0)) return kd;
    double k = 2.0 * zeta * sqrt(kp * inertia);
    return k > kd ? k : kd;
}

unsigned fw_joint_decouple(const double H[9], const double u[3], const double d[3], const double tau_max[3],
                           double tau[3])
{
    double w[3];
    int ok = 1;
    for (int j = 0; j < 3; j++) {
        ok &= H[4 * j] > 0.0 && isfinite(H[4 * j]) && isfinite(d[j]);
        w[j] = ok ? d[j] / H[4 * j] : 0.0;
    }
    unsigned clipped = 0;
    for (int i = 0; i < 3; i++) {
        double t = u[i] - d[i] + H[3 * i] * w[0] + H[3 * i + 1] * w[1] + H[3 * i + 2] * w[2];
        if (!ok || !isfinite(t)) t = u[i];
        if (t > tau_max[i]) {
            t = tau_max[i];
            clipped |= 1u << i;
        } else if (t < -tau_max[i]) {
            t = -tau_max[i];
            clipped |= 1u << i;
        }
        tau[i] = t;
    }
    return clipped;
}

void fw_settle_step(double integral[3], const double err[3], double g_c, double dt, const double vel_max[3],
                    double vel[3])
{
    double ki = 0.25 * g_c * g_c;
    for (int i = 0; i < 3; i++) {
        double x = integral[i] + err[i] * dt;
        double lim = ki > 0.0 ? vel_max[i] / ki : 0.0;
        if (!isfinite(x)) x = 0.0;
        if (x > lim) x = lim;
        if (x < -lim) x = -lim;
        integral[i] = x;
        vel[i] = ki * x;
    }
}

double fw_pid_step(fw_pid *pid, double e, double de, double dt, int *saturated)
{
    double i_lim = pid->ki > 0.0 ? pid->i_max / pid->ki : 0.0;
    double u_p = pid->kp * e + pid->kd * de;
    double u = u_p + pid->ki * pid->integral;
    int sat = fabs(u) > pid->out_max;
    /* Conditional integration: integrate unless saturated with e pushing further. */
    if (pid->ki > 0.0 && !(sat && e * u > 0.0)) {
        pid->integral += e * dt;
        if (pid->integral > i_lim) pid->integral = i_lim;
        if (pid->integral < -i_lim) pid->integral = -i_lim;
        u = u_p + pid->ki * pid->integral;
        sat = fabs(u) > pid->out_max;
    }
    if (u > pid->out_max) u = pid->out_max;
    if (u < -pid->out_max) u = -pid->out_max;
    if (saturated) *saturated = sat;
    return u;
}

ffd_status fw_estimator_fix(fw_estimator *e, const ffd_params *p, const double gripper[3], const double chaser[3],
                            const double theta[3], ffd_zero_momentum *z, int z_at_estimate)
{
    double q[6];
    ffd_q_from_pose(chaser, theta, q);
    if (z && z_at_estimate && e->have_fix) {
        /* The same joint angles, the chaser where it was seen: a rigid motion of the context. */
        const double d[3] = {chaser[0] - e->chaser[0], chaser[1] - e->chaser[1], chaser[2] - e->chaser[2]};
        ffd_zero_momentum_move(z, d);
    } else if (z) {
        ffd_status s = ffd_zero_momentum_prepare(p, q, z);
        if (s != FFD_OK) return s;
    }
    if (z) {
        /* The context's last kinematic pair is the gripper (eqs. 7-8). */
        e->fk_fix[0] = z->pts[6];
        e->fk_fix[1] = z->pts[7];
        e->fk_fix[2] = q[2] + q[3] + q[4] + q[5];
    } else {
        ffd_gripper_pose(p, q, e->fk_fix);
    }
    for (int i = 0; i < 3; i++)
        if (!isfinite(e->fk_fix[i])) return FFD_NONFINITE;
    if (e->have_fix && e->drift_tau_s > 0.0 && e->since_fix_s > 0.0) {
        /* Innovation over the time since the last fix; a step longer than the time constant
         * (a dropout) is taken as one time constant (no overshoot of the estimate). */
        double gain = 1.0 / (e->drift_tau_s > e->since_fix_s ? e->drift_tau_s : e->since_fix_s);
        double innov[3] = {gripper[0] - e->gripper[0], gripper[1] - e->gripper[1],
                           ffd_wrap_angle(gripper[2] - e->gripper[2])};
        for (int i = 0; i < 3; i++) {
            double d = e->drift[i] + gain * innov[i];
            e->drift[i] = isfinite(d) ? d : 0.0;
        }
    } else if (!(e->drift_tau_s > 0.0)) {
        e->drift[0] = e->drift[1] = e->drift[2] = 0.0;
    }
    e->since_fix_s = 0.0;
    memcpy(e->gripper_fix, gripper, sizeof e->gripper_fix);
    memcpy(e->gripper, gripper, sizeof e->gripper);
    memcpy(e->chaser, chaser, sizeof e->chaser);
    e->have_fix = 1;
    return FFD_OK;
}

ffd_status fw_estimator_propagate(fw_estimator *e, const ffd_params *p, const double theta[3], const double dtheta[3],
                                  double dt, ffd_zero_momentum *z)
{
    if (!e->have_fix) return FFD_BAD_ARG;
    double q[6], vch[3];
    /* Chaser reaction under zero momentum, eqs. (9)-(10), at the current estimate. */
    ffd_q_from_pose(e->chaser, theta, q);
    ffd_status s = ffd_zero_momentum_prepare(p, q, z);
    if (s != FFD_OK) return s;
    ffd_zero_momentum_chaser_velocity(z, dtheta, vch);
    for (int i = 0; i < 3; i++) {
        vch[i] *= dt;
        e->chaser[i] += vch[i];
    }
    /* The same joint angles at the moved chaser: the context moves rigidly (no second M(q)), and
     * its last kinematic pair is the gripper (eqs. 7-8). */
    ffd_zero_momentum_move(z, vch);
    const double fk[3] = {z->pts[6], z->pts[7], e->chaser[2] + theta[0] + theta[1] + theta[2]};
    /* Keep the vision fix's absolute pose, move it by the kinematic change and the drift since. */
    e->since_fix_s += dt;
    for (int i = 0; i < 2; i++)
        e->gripper[i] = e->gripper_fix[i] + fk[i] - e->fk_fix[i] + e->drift[i] * e->since_fix_s;
    e->gripper[2] =
        ffd_wrap_angle(e->gripper_fix[2] + ffd_wrap_angle(fk[2] - e->fk_fix[2]) + e->drift[2] * e->since_fix_s);
    for (int i = 0; i < 3; i++)
        if (!isfinite(e->gripper[i]) || !isfinite(e->chaser[i])) return FFD_NONFINITE;
    return FFD_OK;
}
