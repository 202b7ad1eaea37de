/* ffd.h - free-floating dynamics of a planar chaser with a 3-link arm (Rybus et al., eqs. 1-10). */
#ifndef FFD_H
#define FFD_H

/*
 * One header for the firmware, the HIL plant and the host (cffi API mode).
 * Everything between the cffi:begin and cffi:end markers is parsed verbatim
 * by cffi (host/_ffi_build.py), so it must stay plain declarations: no
 * preprocessor lines, no macros, literal array sizes only.
 *
 * Conventions (all SI, radians):
 *   q  = [x_ch, y_ch, psi_ch, theta1, theta2, theta3]          eq. (1)
 *   qd = [vx_ch, vy_ch, omega_ch, dtheta1, dtheta2, dtheta3]   eq. (2)
 *   Q  = [Fx_ch, Fy_ch, tau_ch, tau1, tau2, tau3]              eq. (5)
 * Link i's frame has its origin at joint i and its x axis towards joint i+1,
 * which lies at (length, 0) in that frame; absolute link angle
 * phi_i = psi_ch + theta_1 + ... + theta_i, so psi_g = phi_3 (eq. 8).
 * Matrices are row-major flat arrays (M[r*6 + c]).
 * No heap, no globals: every function works on the caller's memory.
 */

/* cffi:begin */
enum {
    FFD_NQ = 6, /* generalised coordinates */
    FFD_NJ = 3, /* manipulator joints */
    FFD_NB = 4  /* rigid bodies: chaser + 3 links */
};

typedef enum {
    FFD_OK = 0,
    FFD_SINGULAR = 1, /* a matrix was (numerically) singular; outputs untouched or zeroed */
    FFD_BAD_ARG = 2,  /* out-of-range index or non-physical parameter */
    FFD_NONFINITE = 3 /* a non-finite number appeared in the inputs or results */
} ffd_status;

typedef struct {
    double length;  /* m, joint i to joint i+1 along the link x axis */
    double mass;    /* kg */
    double com[2];  /* m, centre of mass in the link frame */
    double inertia; /* kg m^2, about the link's own CoM */
} ffd_link;

typedef struct {
    double mass;      /* kg, chaser */
    double inertia;   /* kg m^2, chaser about its CoM */
    double mount[2];  /* m, manipulator mounting point in the chaser frame (r_m) */
    ffd_link link[3]; /* base outwards */
} ffd_params;

typedef struct {
    double center[2]; /* m, geometric centre in the inertial frame */
    double width;     /* m, along the rectangle's own x axis */
    double height;    /* m, along its own y axis */
    double angle;     /* rad, orientation of its x axis (alpha_i) */
} ffd_rect;

/* --- parameters (params.c) --- */
/* Table 1 and section 4.1 of the paper. */
void ffd_params_paper(ffd_params *p);
/* FFD_OK if every mass/inertia/length is finite and > 0 and offsets finite. */
ffd_status ffd_params_check(const ffd_params *p);

/* --- kinematics (kinematics.c), eqs. (7)-(8) --- */
/* Angle a wrapped to the half-open interval (-pi, pi]: pi stays pi, -pi becomes pi.
 * The one wrapping convention of the project (errors of eq. 23, the planner's psi error). */
double ffd_wrap_angle(double a);
/* q of eq. (1) from the chaser pose [x_ch, y_ch, psi_ch] and the joint angles theta[0..2]. */
void ffd_q_from_pose(const double chaser[3], const double theta[3], double q[6]);
/* Kinematic pairs: pts[0..1] mounting point (joint 1), pts[2..3] joint 2,
 * pts[4..5] joint 3, pts[6..7] gripper. Link i is the segment pts[i] - pts[i+1]. */
void ffd_joint_positions(const ffd_params *p, const double q[6], double pts[8]);
/* Gripper pose [x_g, y_g, psi_g]. */
void ffd_gripper_pose(const ffd_params *p, const double q[6], double pose[3]);
/* Centre of mass of body b (0 chaser, 1..3 links), inertial frame. */
ffd_status ffd_body_com(const ffd_params *p, const double q[6], int body, double com[2]);
/* Centre of mass of the whole system. */
void ffd_system_com(const ffd_params *p, const double q[6], double com[2]);

/* --- dynamics (dynamics.c), eqs. (4)-(6) --- */
/* Generalised inertia matrix M(q), 6x6, symmetric positive definite. */
void ffd_mass_matrix(const ffd_params *p, const double q[6], double M[36]);
/* Coriolis/centrifugal vector c = C(q, qd) qd. */
void ffd_coriolis(const ffd_params *p, const double q[6], const double qd[6], double c[6]);
/* qdd = M^-1 (Q - C qd), eq. (4). */
ffd_status ffd_forward_dynamics(const ffd_params *p, const double q[6], const double qd[6], const double Q[6],
                                double qdd[6]);
/* One classical RK4 step of eq. (4) with Q held constant over the step; q and
 * qd are updated in place only when the whole step succeeds. */
ffd_status ffd_rk4_step(const ffd_params *p, double q[6], double qd[6], const double Q[6], double h);
/* Total linear momentum and angular momentum about the inertial origin. */
void ffd_momentum(const ffd_params *p, const double q[6], const double qd[6], double lin[2], double *ang);
/* Kinetic energy 0.5 qd^T M qd. */
double ffd_kinetic_energy(const ffd_params *p, const double q[6], const double qd[6]);

/* --- zero-momentum (generalised) Jacobians (jacobian.c), eqs. (9)-(10) --- */
/* Everything the zero-momentum Jacobians of one configuration need, from one
 * mass matrix: callers that want several Jacobians at the same q (the
 * planner's loop, the firmware's estimator) prepare it once. */
typedef struct {
    double reaction[9];      /* d[v_ch; omega_ch]/d dtheta under zero momentum, 3x3 row-major */
    double pts[8];           /* kinematic pairs as ffd_joint_positions */
    double chaser[2];        /* chaser CoM */
    double joint_inertia[9]; /* H* = M_tt + M_tc reaction (3x3): the inertia a joint torque meets under zero
                                momentum; 0.5 dtheta^T H* dtheta is the kinetic energy of eqs. (9)-(10)'s motion */
} ffd_zero_momentum;
ffd_status ffd_zero_momentum_prepare(const ffd_params *p, const double q[6], ffd_zero_momentum *z);
/* Linear Jacobian (2x3) of the inertial point x carried by link `link`
 * (1..3): joints 1..link move it, columns link+1..3 are zero (eq. 21). */
ffd_status ffd_zero_momentum_point_jacobian(const ffd_zero_momentum *z, const double x[2], int link, double J[6]);
/* J_D (3x3) of the gripper (eq. 10). */
void ffd_zero_momentum_dynamic_jacobian(const ffd_zero_momentum *z, double JD[9]);
/* The chaser's reaction [vx, vy, omega] to the joint rates dtheta. */
void ffd_zero_momentum_chaser_velocity(const ffd_zero_momentum *z, const double dtheta[3], double chaser_vel[3]);
/* The context of the same joint angles after the chaser moved rigidly by
 * d = [dx, dy, dpsi] (the whole system turned by dpsi about the chaser CoM,
 * then shifted): zero momentum is invariant under a rigid motion, so the
 * reaction's linear rows turn with the system and no new M(q) is needed. */
void ffd_zero_momentum_move(ffd_zero_momentum *z, const double d[3]);

/* Chaser velocity [vx, vy, omega] that keeps zero linear and angular momentum
 * for the joint rates dtheta (the free-floating base's reaction). */
ffd_status ffd_chaser_velocity(const ffd_params *p, const double q[6], const double dtheta[3], double chaser_vel[3]);
/* Dynamic Jacobian J_D (3x3): [v_g; omega_g] = J_D dtheta under zero momentum. */
ffd_status ffd_dynamic_jacobian(const ffd_params *p, const double q[6], double JD[9]);
/* Linear part (2x3) of the dynamic Jacobian of the point at distance s along
 * the x axis of link `link` (1..3) from its joint, taking only joints 1..link
 * into account (eq. 21): columns link+1..3 are zero. */
ffd_status ffd_point_dynamic_jacobian(const ffd_params *p, const double q[6], int link, double s, double J[6]);

/* --- small fixed-size linear algebra (linalg.c) --- */
/* Solve A x = b (A n x n, n <= 6) by partial-pivot Gaussian elimination;
 * FFD_SINGULAR if a pivot is below rel_tol * max|A|. A and b are not modified. */
ffd_status ffd_solve(int n, const double *A, const double *b, double *x);
/* Solve A X = B for k right-hand-side columns (B is n x k row-major). */
ffd_status ffd_solve_multi(int n, int k, const double *A, const double *B, double *X);
/* 3x3 inverse; FFD_SINGULAR when det is negligible. */
ffd_status ffd_inv3(const double A[9], double Ainv[9]);
/* 2-norm condition number of a 3x3 matrix (INFINITY-free: returns 1e300 if singular). */
double ffd_cond3(const double A[9]);
/* ffd_cond3 together with the inverse it is computed from, for callers that also solve
 * with A: the status of ffd_inv3 (Ainv valid only when FFD_OK), *cond as ffd_cond3. */
ffd_status ffd_inv3_cond(const double A[9], double Ainv[9], double *cond);
/* Moore-Penrose pseudo-inverse of the 2 x n leading block (n = 1..3 columns
 * used) of the 2x3 matrix J; Jp is 3x2, rows >= n zero. Rank deficiency is
 * handled (singular values below tol*max are dropped); FFD_SINGULAR if J is zero. */
ffd_status ffd_pinv_2xn(const double J[6], int n, double Jp[6]);

/* --- planar geometry (geometry.c) --- */
/* Closest points between segment a-b and the filled rectangle r. Returns the
 * distance (0 when they intersect; then both points are one common point). */
double ffd_segment_rect_closest(const double a[2], const double b[2], const ffd_rect *r, double on_segment[2],
                                double on_rect[2]);
/* 1 if segment a-b shares at least one point with the filled rectangle r. */
int ffd_segment_rect_intersects(const double a[2], const double b[2], const ffd_rect *r);
/* 1 if point x lies inside or on the filled rectangle r. */
int ffd_point_in_rect(const double x[2], const ffd_rect *r);
/* Distance between segments a-b and c-d (0 when they share a point). */
double ffd_segment_segment_distance(const double a[2], const double b[2], const double c[2], const double d[2]);
/* The four corners of r, counter-clockwise from its local (-w/2, -h/2): x0 y0 ... x3 y3. */
void ffd_rect_corners(const ffd_rect *r, double corners[8]);
/* Distance between the filled rectangles r1 and r2 (0 when they overlap). */
double ffd_rect_rect_distance(const ffd_rect *r1, const ffd_rect *r2);
/* cffi:end */

#endif /* FFD_H */
