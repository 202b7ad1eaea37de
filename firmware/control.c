/* control.c - eq. (23) tracking law with feed-forward, anti-windup joint PID, vision/encoder pose estimator. */
#include "control.h"

#include <math.h>
#include <string.h>

static const double pi = 3.14159265358979323846;

double fw_wrap_angle(double a)
{
    if (a > pi || a <= -pi) {
        a = fmod(a + pi, 2.0 * pi);
        if (a <= 0.0) a += 2.0 * pi;
        a -= pi;
    }
    return a;
}

ffd_status fw_control_law(const ffd_params *p, const double q[6], const double pose[3], const double pose_ref[3],
                          const double vel_ref[3], double g_c, int feedforward, double cond_max, double dtheta_cmd[3],
                          double *cond, double err_out[3])
{
    dtheta_cmd[0] = dtheta_cmd[1] = dtheta_cmd[2] = 0.0;
    *cond = 0.0;
    err_out[0] = pose_ref[0] - pose[0];
    err_out[1] = pose_ref[1] - pose[1];
    err_out[2] = fw_wrap_angle(pose_ref[2] - pose[2]);
    double v[3];
    for (int i = 0; i < 3; i++) {
        v[i] = g_c * err_out[i] + (feedforward ? vel_ref[i] : 0.0);
        if (!isfinite(v[i])) return FFD_NONFINITE;
    }
    double JD[9];
    ffd_status s = ffd_dynamic_jacobian(p, q, JD);
    if (s != FFD_OK) return s;
    *cond = ffd_cond3(JD);
    if (!(*cond <= cond_max)) return FFD_SINGULAR;
    double x[3];
    s = ffd_solve(3, JD, v, x);
    if (s != FFD_OK) return s;
    for (int i = 0; i < 3; i++)
        if (!isfinite(x[i])) return FFD_NONFINITE;
    memcpy(dtheta_cmd, x, sizeof x);
    return FFD_OK;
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

static void make_q(const double chaser[3], const double theta[3], double q[6])
{
    q[0] = chaser[0];
    q[1] = chaser[1];
    q[2] = chaser[2];
    q[3] = theta[0];
    q[4] = theta[1];
    q[5] = theta[2];
}

ffd_status fw_estimator_fix(fw_estimator *e, const ffd_params *p, const double gripper[3], const double chaser[3],
                            const double theta[3])
{
    double q[6];
    make_q(chaser, theta, q);
    ffd_gripper_pose(p, q, e->fk_fix);
    for (int i = 0; i < 3; i++)
        if (!isfinite(e->fk_fix[i])) return FFD_NONFINITE;
    memcpy(e->gripper_fix, gripper, sizeof e->gripper_fix);
    memcpy(e->gripper, gripper, sizeof e->gripper);
    memcpy(e->chaser, chaser, sizeof e->chaser);
    e->have_fix = 1;
    return FFD_OK;
}

ffd_status fw_estimator_propagate(fw_estimator *e, const ffd_params *p, const double theta[3], const double dtheta[3],
                                  double dt)
{
    if (!e->have_fix) return FFD_BAD_ARG;
    double q[6], vch[3];
    /* Chaser reaction under zero momentum, eqs. (9)-(10), at the current estimate. */
    make_q(e->chaser, theta, q);
    ffd_status s = ffd_chaser_velocity(p, q, dtheta, vch);
    if (s != FFD_OK) return s;
    for (int i = 0; i < 3; i++) e->chaser[i] += vch[i] * dt;
    make_q(e->chaser, theta, q);
    double fk[3];
    ffd_gripper_pose(p, q, fk);
    /* Keep the vision fix's absolute pose, move it by the kinematic change since. */
    for (int i = 0; i < 2; i++) e->gripper[i] = e->gripper_fix[i] + fk[i] - e->fk_fix[i];
    e->gripper[2] = fw_wrap_angle(e->gripper_fix[2] + fw_wrap_angle(fk[2] - e->fk_fix[2]));
    for (int i = 0; i < 3; i++)
        if (!isfinite(e->gripper[i]) || !isfinite(e->chaser[i])) return FFD_NONFINITE;
    return FFD_OK;
}
