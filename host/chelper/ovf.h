/* ovf.h - C core of the OVF planner (Rybus et al., eqs. 11-22): virtual forces, desired rates, the RK4 planning loop. */
#ifndef OVF_H
#define OVF_H

#include "ffd.h"

/*
 * Everything between the cffi markers is parsed by cffi (host/_ffi_build.py):
 * plain declarations, enums instead of macros, literal array sizes.
 * No heap, no globals: the caller owns every buffer.
 *
 * Conventions are those of ffd.h (q, qd, SI units, radians). A "pose" is the
 * gripper [x_g, y_g, psi_g] (eqs. 7-8).
 */

/* cffi:begin */
enum {
    OVF_MAX_OBSTACLES = 8,     /* m <= 8, so at most 2^8 gamma sets (eq. 18) */
    OVF_ROW = 9                /* doubles per stored path row: q[6] then pose[3] */
};

typedef enum {
    OVF_REACHED = 0,           /* gripper within tolerance of p_T and psi_T */
    OVF_COLLISION = 1,         /* a link came within the safety margin of an obstacle */
    OVF_BUDGET = 2,            /* step budget exhausted */
    OVF_STALLED = 3,           /* no progress towards the target for stall_steps steps */
    OVF_NUMERIC = 4,           /* singular dynamic Jacobian or non-finite state */
    OVF_BAD_ARG = 5            /* invalid problem description */
} ovf_outcome;

typedef enum {
    OVF_DYNAMIC = 0,           /* eqs. (21)-(22)-(4): torques g_u (thd_des - thd), RK4 of eq. (4) */
    OVF_KINEMATIC = 1          /* limit g_u -> inf: thd = thd_des, chaser from zero momentum;
                                  the step is chosen per step from step_pos/step_ang */
} ovf_mode;

/* The constant coefficients of section 4.2, in the paper's names. */
typedef struct {
    double gA1, gA2, gA3, gA4, gA5;   /* attraction, eqs. (12)-(13) */
    double da;                        /* m, attraction cut-off distance, eq. (11) */
    double gP;                        /* FIRAS gain, eq. (15) */
    double d0;                        /* m, range of the potential, eq. (14) */
    double gw, gh;                    /* eq. (19) */
    double dv;                        /* m, eq. (19) */
    double gR1, gR2, gR3;             /* repulsion, eq. (20) */
    double gv;                        /* rate gain, eq. (21) (the overall gain scale) */
    double gu;                        /* torque gain, eq. (22) */
} ovf_coeffs;

typedef struct {
    ffd_params params;
    ovf_coeffs k;
    int n_obstacles;
    ffd_rect obstacles[8];
    double target[3];          /* p_T (m) and psi_T (rad) */
    double margin;             /* m, safety margin: distance <= margin counts as collision */
    double tol_pos;            /* m, termination tolerance on |p_T - r_g| */
    double tol_psi;            /* rad, termination tolerance on |psi_T - psi_g| (wrapped) */
    double h;                  /* s, RK4 step of the dynamic loop */
    double step_pos;           /* m, kinematic limit: largest gripper displacement per step */
    double step_ang;           /* rad, kinematic limit: largest gripper/joint rotation per step */
    int max_steps;             /* step budget */
    int stall_steps;           /* give up when the best error has not improved for this many steps (0: never) */
    int mode;                  /* ovf_mode */
} ovf_problem;

/* What one evaluation of eqs. (11)-(21) found (for tests and diagnostics). */
typedef struct {
    double FA[3];              /* [F_A; tau_A], eqs. (11)-(13) */
    double FR[8][2];           /* (F_R)_i, eq. (20), inertial frame */
    double d[8];               /* d_i, closest distance link-obstacle */
    double pr[8][2];           /* (p_r)_i, point on the manipulator */
    double pD[8][2];           /* (p_D)_i, point on the obstacle */
    int link[8];               /* link (1..3) on which (p_r)_i lies */
    int blocked[8];            /* segment r_g p_T intersects obstacle i */
    int attraction_off;        /* eq. (11) second case */
    double th_force[3];        /* J_D^-1 g_v [F_A; 0]: joint rates of the attractive force */
    double th_torque[3];       /* J_D^-1 g_v [0; tau_A]: joint rates of the attractive torque */
    double th_rep[3];          /* sum of the repulsive terms of eq. (21) */
    double JD[9];              /* the dynamic Jacobian at q */
} ovf_forces;

typedef struct {
    int outcome;               /* ovf_outcome */
    int steps;                 /* RK4 steps taken; the path has steps + 1 rows */
    double min_clearance;      /* m, smallest link-obstacle distance along the path (1e300 without obstacles) */
    double best_pos_err;       /* m, closest approach to p_T */
    double best_psi_err;       /* rad, |psi error| at the closest approach */
    double final_err[3];       /* x, y, psi (wrapped) errors target - gripper at the last row */
    double max_rate;           /* rad/s, largest |thd_des| seen */
    double plan_time;          /* s, time integrated (sum of the steps) */
} ovf_result;

/* gamma_i of eq. (18) for set z (1 .. 2^m), i = 1 .. m; returns -1 or +1. */
int ovf_gamma(int z, int i);

/* Evaluates eqs. (11)-(21) at state q: the desired joint rates thd_des.
 * gamma[i] in {-1, +1} for each obstacle. `forces` may be NULL. FFD_OK, or
 * FFD_SINGULAR / FFD_NONFINITE when J_D cannot be inverted. */
ffd_status ovf_desired_rates(const ovf_problem *pr, const int gamma[8], const double q[6], double thd_des[3],
                             ovf_forces *forces);

/* Smallest distance between the three links and the obstacles at q (1e300 without obstacles). */
double ovf_clearance(const ffd_params *p, const ffd_rect *obstacles, int n_obstacles, const double q[6]);

/* Runs the planning loop from rest at q0: eqs. (11)-(22) and RK4 of eq. (4)
 * (or the kinematic limit) until the gripper is within tolerance, collides,
 * stalls or the budget runs out. Rows q[6], pose[3] are written to path
 * (capacity path_rows rows, >= max_steps + 1). */
ovf_outcome ovf_plan(const ovf_problem *pr, const int gamma[8], const double q0[6], double *path,
                     int path_rows, ovf_result *res);

/* Free-floating simulation of a gripper reference (section 3.4 / eq. 10):
 * thd = J_D^-1 ([v_g; w_g]_ref + k_fb (pose_ref - pose)), chaser velocity from
 * zero momentum, over n output intervals of h: RK4 steps of m intervals, the
 * rows in between by cubic Hermite interpolation. ref has 2n + 1 rows of 6
 * doubles [x, y, psi, vx, vy, w] at times j h / 2. q_out gets n + 1 rows of 6.
 * Returns FFD_OK or the first ffd failure. */
ffd_status ovf_follow(const ffd_params *p, const double q0[6], int n, double h, int m, const double *ref,
                      double k_fb, double *q_out);

/* Smallest link-obstacle distance over n rows of q (stride 6); *worst_row gets its row. */
double ovf_path_clearance(const ffd_params *p, const ffd_rect *obstacles, int n_obstacles,
                          const double *q_rows, int n, int *worst_row);
/* Second derivatives m (n x 3) at the knots u[0..n) of the natural cubic
 * spline through the rows y (n x 3); work holds n doubles (n >= 2). */
void ovf_spline_second(int n, const double *u, const double *y, double *m, double *work);

/* The re-timed gripper reference at the times t[0..nt): pose(u(t)) of that
 * spline and its time derivative, with the time law u = 10 tau^3 - 15 tau^4
 * + 6 tau^5, tau = t / t_f (zero speed and acceleration at both ends). out
 * rows: x, y, psi, vx, vy, omega. */
void ovf_spline_reference(int n, const double *u, const double *y, const double *m, double t_f, const double *t,
                          int nt, double *out);

/* Gripper poses (eqs. 7-8) of n rows of q (stride 6) into poses (stride 3). */
void ovf_gripper_poses(const ffd_params *p, const double *q_rows, int n, double *poses);
/* n RK4 steps of eq. (4) under constant Q (ffd_rk4_step), for timing from
 * Python without per-call overhead (make bench). */
ffd_status ovf_rk4_steps(const ffd_params *p, double q[6], double qd[6], const double Q[6], double h, int n);
/* cffi:end */

#endif /* OVF_H */
