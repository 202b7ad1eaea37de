/* chain.h - internal: the kinematic chain of one point as a sum of rotated vectors (eq. 7), shared by kinematics, dynamics and Jacobians. */
#ifndef FFD_CHAIN_H
#define FFD_CHAIN_H

#include "ffd.h"

/*
 * A point of the system is r = r_ch + sum_k R(phi_k) v_k (eq. 7), with
 * phi_0 = psi_ch (v_0 = r_m) and phi_k the absolute angle of link k.
 * w[k] = R(phi_k) v_k in the inertial frame; the point depends on joint j
 * through the vectors k >= j only.
 */
typedef struct {
    int n;          /* number of vectors: 0 for the chaser CoM, up to 4 */
    double w[4][2]; /* inertial-frame vectors, w[k] rotated by phi_k */
} ffd_chain;

/* cos and sin of the absolute body angles phi_0..3 (phi_0 = psi_ch): every chain of one
 * configuration turns its vectors by these, so callers that build several chains of the same q
 * (the inertia matrix, the zero-momentum context) compute them once. */
typedef struct {
    double c[FFD_NB], s[FFD_NB];
} ffd_rotations;
void ffd_rotations_of(const double q[6], ffd_rotations *rot);

/* The chain of the point at local offset `local` in the frame of body
 * `body` (0 chaser: offset from the chaser CoM; 1..3 link frames), from the rotations of q. */
void ffd_chain_of_rot(const ffd_params *p, const ffd_rotations *rot, int body, const double local[2], ffd_chain *c);
/* ffd_joint_positions from the rotations of q. */
void ffd_joint_positions_rot(const ffd_params *p, const double q[6], const ffd_rotations *rot, double pts[8]);
/* ffd_mass_matrix from the rotations of q (M depends on q only through them). */
void ffd_mass_matrix_rot(const ffd_params *p, const ffd_rotations *rot, double M[36]);

/* Position of the chain's point. */
void ffd_chain_point(const double q[6], const ffd_chain *c, double r[2]);

/* Linear velocity Jacobian (2x6, row-major) of the chain's point. */
void ffd_chain_jacobian(const ffd_chain *c, double J[12]);

/* Velocity-product acceleration Jdot*qd = -sum_k phidot_k^2 w_k. */
void ffd_chain_bias(const ffd_chain *c, const double qd[6], double a[2]);

/* Absolute angular rate of body b: omega_ch + sum_{j<=b} dtheta_j. */
double ffd_body_rate(const double qd[6], int body);

#endif
