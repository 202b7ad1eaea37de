/* mismatch.h - the plant's truth apart from the nominal model: seeded draws of body parameters, drag, drift, encoder zeros, camera bias. */
#ifndef HILP_MISMATCH_H
#define HILP_MISMATCH_H

#include <stdint.h>

#include "ffd.h"
#include "plant.h"

/*
 * The planner and the firmware use the nominal model (ffd_params, Table 1). The real table
 * differs: hilp_truth_draw() draws, from one seed, the TRUE parameters the plant integrates and
 * the errors of its sensors, each uniformly within the stated bound around the nominal value
 * (a tolerance, not a standard deviation: every draw lies within its bound).
 *
 *   effect (bit of hilp_uncertainty.effects)   default bound     why this default
 *   HILP_MM_MASS       every body mass          +-5 %             weighed with the cabling, air tanks, bolts
 *   HILP_MM_INERTIA    every body inertia       +-20 %            from CAD, never measured on the table
 *   HILP_MM_COM        link CoM (x, y)          +-5 mm            CAD CoM of links with motors and cables
 *   HILP_MM_LENGTH     link lengths             +-1 mm            machining and joint-bearing play
 *   HILP_MM_MOUNT      mounting point r_m       +-2 mm            bolted arm base on the chaser plate
 *   HILP_MM_DRAG       linear air-bearing drag  see below         viscous air film under the pads
 *   HILP_MM_DRIFT      chaser velocity at start <= 2 mm/s, <= 0.1 deg/s   release from the holding rig
 *   HILP_MM_ENCODER    joint encoder zeros      +-0.1 deg         zeroing against the mechanical reference
 *   HILP_MM_VISION     camera bias (x, y, psi)  +-1 mm, +-0.2 deg  camera-to-table calibration
 *
 * Drag (HILP_MM_DRAG): a body floating on air pads of total area A over a film of height h feels
 * the shear force F = -mu A / h v of its CoM velocity v (pads laid out around the CoM, so the
 * force acts there) and the torque -k omega, k = mu / h * integral r^2 dA. Defaults: air
 * mu = 1.81e-5 Pa s, film h = 10 um; chaser: three pads of 80 mm diameter 0.2 m from its CoM
 * (c = 0.0273 N s/m, k = 1.1e-3 N m s); each link: one pad of 40 mm diameter under its CoM
 * (c = 2.27e-3 N s/m, k = 4.5e-7 N m s). The generalised force is Q = sum_b J_b^T F_b +
 * J_w,b^T tau_b (J_b: Jacobian of body b's CoM, J_w,b: its angular rate row), so drag never does
 * positive work: dE/dt = qd^T Q = -sum (c_b |v_b|^2 + k_b omega_b^2) <= 0. The drag coefficients
 * are not drawn (the film height is set by the pad supply pressure); the bit switches drag on
 * (the plant has no drag while its coefficients are 0, as in hilp_config_default).
 *
 * A zero bound (or a cleared bit) leaves that parameter nominal: with every bit cleared the
 * truth is the nominal model bit for bit and hilp_truth_apply() leaves the plant config as it
 * was. The drift is a rigid motion of the whole system (joints at rest), so the system starts
 * with the momentum of that motion. The encoder zero error e_j makes the firmware read
 * theta_j + e_j. The camera bias is a rigid transform of the camera frame about centre (the
 * point the camera looks at): every reported pose is rotated by psi_b about centre and shifted
 * by (x_b, y_b); the loop cannot see it (it moves the gripper and the chaser alike).
 *
 * No heap, no globals, no I/O.
 */

/* cffi:begin */
enum {
    HILP_MM_MASS = 1,
    HILP_MM_INERTIA = 2,
    HILP_MM_COM = 4,
    HILP_MM_LENGTH = 8,
    HILP_MM_MOUNT = 16,
    HILP_MM_DRAG = 32,
    HILP_MM_DRIFT = 64,
    HILP_MM_ENCODER = 128,
    HILP_MM_VISION = 256,
    HILP_MM_ALL = 511,
    /* Drawn values, in the order of hilp_truth.drawn (names: hilp_truth_name). */
    HILP_MM_NDRAWN = 28
};

typedef struct {
    unsigned effects;        /* HILP_MM_* bits; a cleared bit leaves that part nominal */
    double mass_rel;         /* relative bound of every body mass */
    double inertia_rel;      /* relative bound of every body inertia */
    double com_m;            /* bound of each link CoM coordinate */
    double length_m;         /* bound of each link length */
    double mount_m;          /* bound of each mounting point coordinate */
    double drag_N_s_m[4];    /* linear drag coefficient c_b: chaser, links 1..3 */
    double drag_N_m_s[4];    /* rotational drag coefficient k_b */
    double drift_m_s;        /* largest initial chaser speed (uniform over the disc) */
    double drift_rad_s;      /* bound of the initial chaser angular rate */
    double encoder_zero_rad; /* bound of each joint encoder zero error */
    double vision_bias_m;    /* bound of each camera position bias coordinate */
    double vision_bias_rad;  /* bound of the camera orientation bias */
} hilp_uncertainty;

typedef struct {
    uint64_t seed;
    ffd_params body;      /* the true body the plant integrates */
    double drag_N_s_m[4]; /* 0 when drag is off */
    double drag_N_m_s[4];
    double drift[3];            /* initial chaser velocity [vx, vy, omega] */
    double encoder_zero_rad[3]; /* firmware reads theta_j + encoder_zero_rad[j] */
    double vision_bias[3];      /* camera bias [x_b, y_b, psi_b] */
    double drawn[28];           /* every drawn value minus its nominal (SI), order of hilp_truth_name */
} hilp_truth;

/* The documented defaults (above), every effect on. */
void hilp_uncertainty_default(hilp_uncertainty *u);
/* FFD_OK if every bound is finite and >= 0, relative bounds < 1 (masses and inertias stay
 * positive) and the effects are known bits. */
ffd_status hilp_uncertainty_check(const hilp_uncertainty *u);
/* Draws the truth around the nominal body from seed (same seed, same truth). FFD_BAD_ARG for
 * a bad bound or nominal body. */
ffd_status hilp_truth_draw(const hilp_uncertainty *u, const ffd_params *nominal, uint64_t seed, hilp_truth *t);
/* Name of drawn value i (0..HILP_MM_NDRAWN-1), e.g. "mass_chaser", "encoder_zero_2"; NULL outside. */
const char *hilp_truth_name(int i);
/* The plant config integrating the truth: true body, drag on, encoder offsets shifted by the
 * zero errors (in counts of each drive). Other fields are left as they are. */
void hilp_truth_apply(const hilp_truth *t, hilp_config *c);
/* The pose [x, y, psi] the biased camera reports for the true pose, camera centred on centre. */
void hilp_camera_bias(const hilp_truth *t, const double centre[2], const double pose[3], double seen[3]);

/* Generalised drag force (see above) at (q, qd) with coefficients c (linear, per body) and k
 * (rotational), ADDED to Q. */
void hilp_drag_add(const ffd_params *p, const double c[4], const double k[4], const double q[6], const double qd[6],
                   double Q[6]);

/* splitmix64 stream: uniform in [0, 1) and standard normal (Box-Muller). */
double hilp_rng_uniform(uint64_t *state);
double hilp_rng_normal(uint64_t *state);
/* cffi:end */

#endif /* HILP_MISMATCH_H */
