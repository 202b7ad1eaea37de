/* control.h - closed-loop tracking law of section 3.5: eq. (23) with feed-forward, joint PID, pose estimator. */
#ifndef FW_CONTROL_H
#define FW_CONTROL_H

#include "ffd.h"

/*
 * Pure functions of their arguments; all state lives in caller-owned structs.
 * The cffi section is bound into host._shared (host/_ffi_build.py) so that
 * the tests compare the C law with the same computation done in numpy.
 */

/* cffi:begin */
/* Eq. (23) with optional reference-velocity feed-forward:
 *   dtheta_cmd = J_D(q)^-1 ( g_c ([r_g,ref; psi_g,ref] - [r_g; psi_g]) + ff * v_ref )
 * q: measured configuration [x_ch, y_ch, psi_ch, theta1..3] (eq. 1); pose,
 * pose_ref: [x_g, y_g, psi_g]; vel_ref: reference gripper velocity
 * [vx, vy, omega]; the orientation error is wrapped to (-pi, pi].
 * Returns FFD_SINGULAR (dtheta_cmd zeroed) when cond(J_D) > cond_max or the
 * solve fails, FFD_NONFINITE on a non-finite input or result. *cond receives
 * cond(J_D) (2-norm). err_out (3) receives the pose error. */
ffd_status fw_control_law(const ffd_params *p, const double q[6], const double pose[3], const double pose_ref[3],
                          const double vel_ref[3], double g_c, int feedforward, double cond_max, double dtheta_cmd[3],
                          double *cond, double err_out[3]);

/* Per-joint PID tracking the integrated position set-point (section 3.5). */
typedef struct {
    double kp;       /* N m / rad */
    double ki;       /* N m / (rad s) */
    double kd;       /* N m s / rad */
    double i_max;    /* N m, anti-windup bound of |ki * integral| */
    double out_max;  /* N m, output limit */
    double integral; /* rad s, state */
} fw_pid;

/* tau = kp e + ki integral(e) + kd de, saturated to +-out_max; e = set-point
 * minus measured angle, de = set-point rate minus measured rate. Anti-windup:
 * the integral is clamped to +-i_max/ki and is not advanced while the output
 * is saturated in the direction of e (conditional integration).
 * *saturated = 1 when the output was clipped. */
double fw_pid_step(fw_pid *pid, double e, double de, double dt, int *saturated);

/* Derivative gain that damps joint j's loop at least with ratio zeta for the inertia its torque
 * meets: the free-floating arm's zero-momentum joint inertia H*_jj (ffd_zero_momentum.joint_inertia)
 * changes along the path and with the arm's true mass, and kp / kd tuned for one inertia leave a
 * larger one underdamped (tau = kp e + kd de on H s^2: zeta = kd / (2 sqrt(kp H))).
 * Returns max(kd, 2 zeta sqrt(kp inertia)); kd for a non-positive or non-finite inertia. */
double fw_joint_damping(double kp, double kd, double inertia, double zeta);

/* Decoupled joint damping: u (3) are the joint PIDs' torques, d (3) their damping parts
 * kd (dtheta_set - dtheta), each kd sized for the joint's own zero-momentum inertia H*_jj
 * (fw_joint_damping). tau = u + (H* diag(H*)^-1 - I) d: the damping acts on the arm as on three
 * separate joints of inertia H*_jj (H* from ffd_zero_momentum.joint_inertia, row-major). Without
 * it the coupled arm has a mode of smaller inertia than any H*_jj, damped by kd / H beyond what
 * the control period allows (kd T / H near 1: it oscillates at the loop's Nyquist rate). The
 * stiffness and integral parts stay per joint (a torque held against friction at rest is not
 * passed to the other joints). Each tau is clipped to +-tau_max[j]; returns a bit mask of the
 * clipped joints. A non-positive or non-finite diagonal leaves tau = u (clipped). */
unsigned fw_joint_decouple(const double H[9], const double u[3], const double d[3], const double tau_max[3],
                           double tau[3]);

/* Settling while the final reference is held: an integral on the Cartesian error added to
 * eq. (23)'s velocity, vel = k_i integral(err) with k_i = g_c^2 / 4 (the outer loop
 * s^2 + g_c s + k_i is then critically damped), so a constant disturbance (joint friction
 * against the PID, table tilt, drift) leaves no steady gripper error. integral (m s, m s, rad s)
 * is the caller's state, zeroed before the hold; each |k_i integral| is kept within
 * vel_max[i] (anti-windup). vel receives the velocity to add. */
void fw_settle_step(double integral[3], const double err[3], double g_c, double dt, const double vel_max[3],
                    double vel[3]);
/* cffi:end */

/* The smallest damping ratio of each joint loop (fw_joint_damping): 0.7, the fastest step
 * response without overshoot beyond 5 %. */
#define FW_JOINT_ZETA_MIN 0.7

/* fw_control_law at the configuration of a prepared zero-momentum context
 * (one M(q) per cycle for the estimator and the law): z gives J_D (eq. 10). */
ffd_status fw_control_law_at(const ffd_zero_momentum *z, const double pose[3], const double pose_ref[3],
                             const double vel_ref[3], double g_c, int feedforward, double cond_max,
                             double dtheta_cmd[3], double *cond, double err_out[3]);

/* Gripper/chaser pose estimator: vision fixes, propagated between and during
 * short dropouts from the encoders with zero-momentum chaser motion
 * (ffd_chaser_velocity, eqs. 9-10) and the kinematics (ffd_gripper_pose).
 *
 * Drift observer (drift_tau_s > 0): the zero-momentum model explains the gripper's motion by the
 * joints' only; what the camera sees beyond it (the system's momentum at release, drag, tilt) is
 * the drift velocity. Between fixes the estimate moves by it; at a fix the innovation (seen minus
 * predicted pose) corrects it, drift += innovation / drift_tau_s: a first-order estimate of a
 * constant drift with time constant drift_tau_s (its noise is about sqrt(2) sigma / drift_tau_s
 * for a camera noise sigma). Both poses of an innovation lag by the camera latency alike, so the
 * latency does not bias it. */
typedef struct {
    int have_fix;
    double gripper_fix[3]; /* vision gripper pose at the last fix */
    double fk_fix[3];      /* kinematic gripper pose at the last fix */
    double chaser[3];      /* current chaser pose estimate */
    double gripper[3];     /* current gripper pose estimate */
    double drift_tau_s;    /* drift observer time constant; 0: off (drift stays 0) */
    double drift[3];       /* gripper velocity the joints do not explain: m/s, m/s, rad/s */
    double since_fix_s;    /* time since the last fix */
} fw_estimator;

/* A vision fix with the joint angles theta measured in the same cycle. z: NULL, or receives the
 * zero-momentum context of (chaser, theta) for the control law of the same cycle; z_at_estimate:
 * z holds the context of the current estimate at the same theta (fw_estimator_propagate's of this
 * cycle), moved rigidly to the seen chaser instead of forming M(q) again. With a fix before it
 * (have_fix), the innovation against the current estimate updates the drift (drift_tau_s > 0):
 * propagate the estimate to this cycle first. */
ffd_status fw_estimator_fix(fw_estimator *e, const ffd_params *p, const double gripper[3], const double chaser[3],
                            const double theta[3], ffd_zero_momentum *z, int z_at_estimate);
/* Propagate one period dt with measured theta and dtheta (no fix this cycle).
 * z receives the zero-momentum context of the propagated estimate (chaser, theta). */
ffd_status fw_estimator_propagate(fw_estimator *e, const ffd_params *p, const double theta[3], const double dtheta[3],
                                  double dt, ffd_zero_momentum *z);

#endif /* FW_CONTROL_H */
