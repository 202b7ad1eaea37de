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
    OVF_MAX_OBSTACLES = 8, /* m <= 8, so at most 2^8 gamma sets (eq. 18) */
    OVF_ROW = 9            /* doubles per stored path row: q[6] then pose[3] */
};

typedef enum {
    OVF_REACHED = 0,     /* gripper within tolerance of p_T and psi_T */
    OVF_COLLISION = 1,   /* a collision of one of the ovf_kind kinds */
    OVF_BUDGET = 2,      /* step budget exhausted */
    OVF_STALLED = 3,     /* no progress towards the target for stall_steps steps */
    OVF_NUMERIC = 4,     /* singular dynamic Jacobian or non-finite state */
    OVF_BAD_ARG = 5,     /* invalid problem description */
    OVF_JOINT_LIMIT = 6, /* a joint left its range [joint_lo, joint_hi] */
    OVF_INFEASIBLE = 7   /* no free arm configuration puts the gripper at the target (ovf_goal_status) */
} ovf_outcome;

typedef enum {
    OVF_DYNAMIC = 0,  /* eqs. (21)-(22)-(4): torques g_u (thd_des - thd), RK4 of eq. (4) */
    OVF_KINEMATIC = 1 /* limit g_u -> inf: thd = thd_des, chaser from zero momentum;
                                  the step is chosen per step from step_pos/step_ang */
} ovf_mode;

typedef enum {
    OVF_KIND_OBSTACLE = 0, /* a link capsule within the margin of an obstacle */
    OVF_KIND_SELF = 1,     /* two non-adjacent link capsules touching (links 1 and 3) */
    OVF_KIND_CHASER = 2,   /* link 2 or 3 touching the chaser body */
    OVF_KIND_BODY = 3,     /* the chaser body within the margin of an obstacle */
    OVF_KINDS = 4
} ovf_kind;

/* The collision model (section 3.1's safe zones): what may not touch what. */
typedef struct {
    int n_obstacles;
    ffd_rect obstacles[8];
    double width[3];       /* m, link i is the capsule of its segment +- width[i] / 2 (0: a segment) */
    double chaser_size[2]; /* m, chaser body [w, h], a rectangle centred on its CoM in its frame (0: none) */
    double margin;         /* m, safety distance beyond the capsules and the body to the obstacles */
} ovf_shape;

/* Smallest surface distances per ovf_kind (1e300: nothing of that kind) and where they occur. */
typedef struct {
    double clearance[4]; /* m */
    int obstacle[4];     /* obstacle index (kinds OBSTACLE, BODY), else -1 */
    int link[4];         /* link 1..3 (OBSTACLE, CHASER; SELF: the outer one of the pair), else 0 */
    int row[4];          /* row of the path (or step) where it occurs */
} ovf_clearances;

/* The constant coefficients of section 4.2, in the paper's names. */
typedef struct {
    double gA1, gA2, gA3, gA4, gA5; /* attraction, eqs. (12)-(13) */
    double da;                      /* m, attraction cut-off distance, eq. (11) */
    double gP;                      /* FIRAS gain, eq. (15) */
    double d0;                      /* m, range of the potential, eq. (14) */
    double gw, gh;                  /* eq. (19) */
    double dv;                      /* m, eq. (19) */
    double gR1, gR2, gR3;           /* repulsion, eq. (20) */
    double gv;                      /* rate gain, eq. (21) (the overall gain scale) */
    double gu;                      /* torque gain, eq. (22) */
} ovf_coeffs;

typedef struct {
    ffd_params params;
    ovf_coeffs k;
    ovf_shape shape;    /* obstacles, capsule widths, chaser body, margin */
    double joint_lo[3]; /* rad, joint ranges (-inf / inf: unlimited) */
    double joint_hi[3];
    double joint_band;  /* rad, OVF brings a limited joint to rest within this distance of its range's ends (0: off) */
    double target[3];   /* p_T (m) and psi_T (rad) */
    double tol_pos;     /* m, termination tolerance on |p_T - r_g| */
    double tol_psi;     /* rad, termination tolerance on |psi_T - psi_g| (wrapped) */
    double h;           /* s, RK4 step of the dynamic loop */
    double step_pos;    /* m, kinematic limit: largest gripper displacement per step */
    double step_ang;    /* rad, kinematic limit: largest gripper/joint rotation per step */
    int max_steps;      /* step budget */
    int stall_steps;    /* give up when the best error has not improved for this many steps (0: never) */
    int mode;           /* ovf_mode */
    int torque_blocked; /* 0: eq. (11) as printed, F_A and tau_A vanish while an obstacle within d_a blocks
                           r_g p_T; 1: only F_A vanishes, tau_A goes on turning the gripper towards psi_T */
} ovf_problem;

/* What one evaluation of eqs. (11)-(21) found (for tests and diagnostics). */
typedef struct {
    double FA[3];        /* [F_A; tau_A], eqs. (11)-(13) */
    double FR[8][2];     /* (F_R)_i, eq. (20), inertial frame */
    double d[8];         /* d_i, closest distance link-obstacle */
    double pr[8][2];     /* (p_r)_i, point on the manipulator */
    double pD[8][2];     /* (p_D)_i, point on the obstacle */
    int link[8];         /* link (1..3) on which (p_r)_i lies */
    int blocked[8];      /* segment r_g p_T intersects obstacle i */
    int attraction_off;  /* eq. (11) second case */
    double th_force[3];  /* J_D^-1 g_v [F_A; 0]: joint rates of the attractive force */
    double th_torque[3]; /* J_D^-1 g_v [0; tau_A]: joint rates of the attractive torque */
    double th_rep[3];    /* sum of the repulsive terms of eq. (21) */
    double JD[9];        /* the dynamic Jacobian at q */
    double stop_lo[3];   /* factor (0..1) of a joint rate towards the lower end of its range (joint_band) */
    double stop_hi[3];   /* the same towards the upper end */
} ovf_forces;

typedef struct {
    int outcome;          /* ovf_outcome */
    int steps;            /* RK4 steps taken; the path has steps + 1 rows */
    double min_clearance; /* m, smallest link-obstacle distance along the path (1e300 without obstacles) */
    ovf_clearances clear; /* per kind along the path; on OVF_COLLISION the kind is collision_kind */
    int collision_kind;   /* ovf_kind of the collision that stopped the loop, -1 otherwise */
    int limit_joint;      /* joint (1..3) that left its range on OVF_JOINT_LIMIT, else 0 */
    double best_pos_err;  /* m, closest approach to p_T */
    double best_psi_err;  /* rad, |psi error| at the closest approach */
    double final_err[3];  /* x, y, psi (wrapped) errors target - gripper at the last row */
    double max_rate;      /* rad/s, largest |thd_des| seen */
    double plan_time;     /* s, time integrated (sum of the steps) */
} ovf_result;

/* gamma_i of eq. (18) for set z (1 .. 2^m), i = 1 .. m; returns -1 or +1. */
int ovf_gamma(int z, int i);

/* Evaluates eqs. (11)-(21) at state q: the desired joint rates thd_des.
 * gamma[i] in {-1, +1} for each obstacle. `forces` may be NULL. FFD_OK, or
 * FFD_SINGULAR / FFD_NONFINITE when J_D cannot be inverted. */
ffd_status ovf_desired_rates(const ovf_problem *pr, const int gamma[8], const double q[6], double thd_des[3],
                             ovf_forces *forces);

/* Runs the planning loop from rest at q0: eqs. (11)-(22) and RK4 of eq. (4)
 * (or the kinematic limit) until the gripper is within tolerance, collides,
 * stalls or the budget runs out. Rows q[6], pose[3] are written to path
 * (capacity path_rows rows, >= max_steps + 1). */
ovf_outcome ovf_plan(const ovf_problem *pr, const int gamma[8], const double q0[6], double *path, int path_rows,
                     ovf_result *res);

/* Free-floating simulation of a gripper reference (section 3.4 / eq. 10):
 * thd = J_D^-1 ([v_g; w_g]_ref + k_fb (pose_ref - pose)), chaser velocity from
 * zero momentum, over n output intervals of h: RK4 steps of m intervals, the
 * rows in between by cubic Hermite interpolation. ref has 2n + 1 rows of 6
 * doubles [x, y, psi, vx, vy, w] at times j h / 2. q_out gets n + 1 rows of 6.
 * Returns FFD_OK or the first ffd failure. */
ffd_status ovf_follow(const ffd_params *p, const double q0[6], int n, double h, int m, const double *ref, double k_fb,
                      double *q_out);

/* Resets c: no clearance known yet. */
void ovf_clearances_init(ovf_clearances *c);
/* Lowers c's entries to the clearances of state q (stored as `row`). */
void ovf_state_clearances(const ffd_params *p, const ovf_shape *s, const double q[6], int row, ovf_clearances *c);
/* Clearances over n rows of q (stride 6), from scratch. */
void ovf_path_clearances(const ffd_params *p, const ovf_shape *s, const double *q_rows, int n, ovf_clearances *c);
/* 1 + the first ovf_kind in collision (obstacles, body: <= margin; self, chaser: <= 0), 0 when none. */
int ovf_collision(const ovf_shape *s, const ovf_clearances *c);
/* The chaser body rectangle at q. */
void ovf_chaser_body(const ovf_shape *s, const double q[6], ffd_rect *body);
/* Second derivatives m (n x 3) at the knots u[0..n) of the natural cubic
 * spline through the rows y (n x 3); work holds n doubles (n >= 2). */
void ovf_spline_second(int n, const double *u, const double *y, double *m, double *work);

/* The re-timed gripper reference at the times t[0..nt): pose(u(t)) of that
 * spline and its time derivative, with the time law u = 10 tau^3 - 15 tau^4
 * + 6 tau^5, tau = t / t_f (zero speed and acceleration at both ends). out
 * rows: x, y, psi, vx, vy, omega. */
void ovf_spline_reference(int n, const double *u, const double *y, const double *m, double t_f, const double *t, int nt,
                          double *out);

/* Gripper poses (eqs. 7-8) of n rows of q (stride 6) into poses (stride 3). */
void ovf_gripper_poses(const ffd_params *p, const double *q_rows, int n, double *poses);
/* n RK4 steps of eq. (4) under constant Q (ffd_rk4_step), for timing from
 * Python without per-call overhead (make bench). */
ffd_status ovf_rk4_steps(const ffd_params *p, double q[6], double qd[6], const double Q[6], double h, int n);
/* Why the goal manifold has no free configuration (goal.c). */
typedef enum {
    OVF_GOAL_OK = 0,           /* free configurations with the gripper at the target exist */
    OVF_GOAL_OUT_OF_REACH = 1, /* joint 3 at the target lies outside the annulus the arm reaches about the fixed CoM */
    OVF_GOAL_LINK3 = 2,        /* link 3, fixed by the target pose, within the margin of an obstacle */
    OVF_GOAL_RANGES = 3,       /* every configuration at the target has a joint outside its range */
    OVF_GOAL_COLLIDES = 4      /* every configuration inside the ranges collides */
} ovf_goal_status;

typedef struct {
    int status;             /* ovf_goal_status */
    int feasible;           /* free configurations on the grid */
    int written;            /* of them written to the caller's buffer */
    int in_range;           /* configurations on the grid inside the joint ranges */
    double need;            /* m, distance from the system CoM at which joint 3 must be at the target */
    double reach_min;       /* m, the annulus joint 3 reaches about the CoM (any chaser pose) */
    double reach_max;       /* m */
    int obstacle;           /* OVF_GOAL_LINK3: the obstacle, else -1 */
    double link3_clearance; /* m, OVF_GOAL_LINK3: link 3's clearance to it */
    int joint;              /* OVF_GOAL_RANGES: the joint most often outside its range (1..3), else 0 */
    int kind;               /* OVF_GOAL_COLLIDES: the ovf_kind most often in collision, else -1 */
} ovf_goal_result;

/* The goal manifold: zero linear momentum from rest keeps the system CoM
 * where q0 has it, so the configurations with the gripper at p_T, psi_T form
 * a curve parameterised by the chaser orientation (two elbow branches). It
 * is sampled at `grid` chaser orientations, outwards from q0's; up to cap
 * free configurations (in the ranges, no collision of any kind), those of
 * every spacing-th orientation found free, are written to goals (cap x 6;
 * NULL: counting only), nearest to q0's chaser orientation first. res says
 * why there is none. */
void ovf_goal_configs(const ovf_problem *pr, const double q0[6], int grid, int spacing, double *goals, int cap,
                      ovf_goal_result *res);

/* The fallback planner (fallback.c): RRT-Connect in the space of the joint
 * angles and the chaser orientation, edges straight in joint space and
 * integrated under zero momentum (the chaser pose follows the joints, a
 * nonholonomic constraint), so every node carries the full q. One tree
 * grows from q0, the other from free configurations of the goal manifold
 * (ovf_goal_configs). Where the trees meet in joint space their chaser
 * orientations differ by some delta (the whole system then ends turned by
 * delta about its CoM); when that offsets the gripper by at most
 * connect_radius, the joint path through both branches is re-integrated from
 * q0 and the gripper steered straight to p_T, psi_T by J_D^-1 (eq. 10), the
 * goal region. The goal roots can be ranked by how nearly the straight joint
 * path from q0 arrives at their chaser orientation (root_candidates), the
 * start tree biased to them (goal_bias) and grown by task steps along
 * J_D^-1 towards the target pose (task_bias). The path found is shortcut
 * (joint waypoints dropped, the rest re-integrated). Deterministic under
 * seed; bounded by max_iterations. */
typedef struct {
    unsigned long long seed;
    int max_iterations;    /* step budget: tree edges, both trees */
    int max_nodes;         /* capacity of the caller's node buffers (both trees) */
    double step;           /* rad, largest joint-space length of one tree edge */
    double sub_step;       /* rad, largest joint change between two checked states */
    double goal_bias;      /* fraction of the start tree's samples that are goal configurations */
    double connect_radius; /* m, largest gripper offset the goal-region steering closes */
    int shortcuts;         /* shortcut attempts */
    int goal_grid;         /* chaser orientations sampled on the goal manifold */
    int goal_roots;        /* goal configurations rooting the second tree */
    int goal_spacing;      /* of every goal_spacing-th free grid orientation, nearest to q0's first */
    double cond_max;       /* largest condition number of J_D on the path (it is followed by J_D^-1) */
    double task_bias;      /* fraction of the start tree's turns that take its node nearest the target pose
                              (each node once) one edge along J_D^-1 of the pose error (eq. 10) */
    int root_candidates;   /* 0: the goal roots as above; n: of the free goal configurations of every
                              goal_spacing / 6-th grid orientation (up to n), the goal_roots whose chaser
                              orientation the straight joint path from q0 arrives at most nearly */
    int cycle_rounds;      /* 0: off; n: where the trees meet with their chaser orientations apart, a joint
                              cycle at the meeting (a closed joint path, plane normal to the curl of the
                              zero-momentum 1-form, up to n traversals) turns the chaser by the gap */
    double cycle_radius;   /* rad, largest radius of that cycle in joint space */
    double cycle_tol;      /* rad, largest chaser-orientation gap left after the cycle */
} ovf_rrt_config;

typedef struct {
    int outcome;          /* OVF_REACHED, OVF_BUDGET (no path within the budget), OVF_INFEASIBLE, OVF_BAD_ARG */
    int iterations;       /* tree edges used */
    int nodes;            /* nodes of both trees */
    int rows;             /* rows written to path */
    int waypoints;        /* joint waypoints of the final path */
    int connections;      /* meetings of the trees tried as a path */
    int cycles;           /* of them closed by a joint cycle */
    double best_pos_err;  /* m, closest gripper approach to p_T of the start tree */
    int best_node;        /* that node (its branch: parent) */
    int goals_apart;      /* free goal configurations checked and left out: cond(J_D) > cond_max there, or
                             det J_D of the other sign than at q0 (a dynamic singularity between); with
                             none left the outcome is OVF_INFEASIBLE although res.goal is OVF_GOAL_OK */
    ovf_clearances clear; /* along the final path */
    ovf_goal_result goal; /* the goal manifold */
} ovf_rrt_result;

/* Plans from q0 with the problem's target, collision model, joint ranges
 * and tolerances (step_pos / step_ang bound the goal-region steps). Buffers:
 * nodes and work (max_nodes x 6 each), parent and chain (max_nodes ints
 * each), path (path_rows x OVF_ROW). */
ovf_outcome ovf_rrt_plan(const ovf_problem *pr, const ovf_rrt_config *cfg, const double q0[6], double *nodes,
                         int *parent, int *chain, double *work, double *path, int path_rows, ovf_rrt_result *res);
/* cffi:end */

#endif /* OVF_H */
