/* kinematics.c - forward kinematics of the chaser and arm: joint positions, gripper pose (eqs. 7-8), centres of mass. */
#include <math.h>

#include "chain.h"
#include "ffd.h"

/* Absolute angles: phi[0] = psi_ch, phi[1..3] = link angles. */
static void body_angles(const double q[6], double phi[4])
{
    phi[0] = q[2];
    for (int i = 1; i <= FFD_NJ; i++)
        phi[i] = phi[i - 1] + q[2 + i];
}

void ffd_rotations_of(const double q[6], ffd_rotations *rot)
{
    double phi[4];
    body_angles(q, phi);
    for (int k = 0; k < FFD_NB; k++) {
        rot->c[k] = cos(phi[k]);
        rot->s[k] = sin(phi[k]);
    }
}

/* v turned by phi_k. */
static void rotate(const ffd_rotations *rot, int k, const double v[2], double out[2])
{
    const double c = rot->c[k], s = rot->s[k];
    out[0] = c * v[0] - s * v[1];
    out[1] = s * v[0] + c * v[1];
}

void ffd_chain_of_rot(const ffd_params *p, const ffd_rotations *rot, int body, const double local[2], ffd_chain *c)
{
    c->n = 0;
    if (body == 0) {
        if (local[0] != 0.0 || local[1] != 0.0) {
            rotate(rot, 0, local, c->w[0]);
            c->n = 1;
        }
        return;
    }
    /* Mounting point r_m in the chaser frame, then each full link before `body`. */
    rotate(rot, 0, p->mount, c->w[c->n++]);
    for (int k = 1; k < body; k++) {
        const double along[2] = {p->link[k - 1].length, 0.0};
        rotate(rot, k, along, c->w[c->n++]);
    }
    rotate(rot, body, local, c->w[c->n++]);
}

void ffd_chain_point(const double q[6], const ffd_chain *c, double r[2])
{
    r[0] = q[0];
    r[1] = q[1];
    for (int k = 0; k < c->n; k++) {
        r[0] += c->w[k][0];
        r[1] += c->w[k][1];
    }
}

void ffd_chain_jacobian(const ffd_chain *c, double J[12])
{
    /* d r / d q: identity for the chaser position; for psi_ch all vectors
     * rotate; for theta_j only the vectors k >= j do (S w is w turned 90 deg). */
    for (int i = 0; i < 12; i++)
        J[i] = 0.0;
    J[0 * 6 + 0] = 1.0;
    J[1 * 6 + 1] = 1.0;
    for (int k = 0; k < c->n; k++) {
        for (int col = 2; col <= 2 + k; col++) {
            J[0 * 6 + col] -= c->w[k][1];
            J[1 * 6 + col] += c->w[k][0];
        }
    }
}

double ffd_body_rate(const double qd[6], int body)
{
    double rate = qd[2];
    for (int j = 1; j <= body; j++)
        rate += qd[2 + j];
    return rate;
}

void ffd_chain_bias(const ffd_chain *c, const double qd[6], double a[2])
{
    a[0] = 0.0;
    a[1] = 0.0;
    for (int k = 0; k < c->n; k++) {
        /* Vector k rotates with body k (k = 0: the chaser). */
        const double rate = ffd_body_rate(qd, k);
        a[0] -= rate * rate * c->w[k][0];
        a[1] -= rate * rate * c->w[k][1];
    }
}

void ffd_joint_positions_rot(const ffd_params *p, const double q[6], const ffd_rotations *rot, double pts[8])
{
    double w[2];
    rotate(rot, 0, p->mount, w);
    pts[0] = q[0] + w[0];
    pts[1] = q[1] + w[1];
    for (int i = 1; i <= FFD_NJ; i++) {
        const double along[2] = {p->link[i - 1].length, 0.0};
        rotate(rot, i, along, w);
        pts[2 * i] = pts[2 * i - 2] + w[0];
        pts[2 * i + 1] = pts[2 * i - 1] + w[1];
    }
}

void ffd_joint_positions(const ffd_params *p, const double q[6], double pts[8])
{
    ffd_rotations rot;
    ffd_rotations_of(q, &rot);
    ffd_joint_positions_rot(p, q, &rot, pts);
}

void ffd_gripper_pose(const ffd_params *p, const double q[6], double pose[3])
{
    double pts[8];
    ffd_joint_positions(p, q, pts);
    pose[0] = pts[6];
    pose[1] = pts[7];
    pose[2] = q[2] + q[3] + q[4] + q[5]; /* eq. (8) */
}

ffd_status ffd_body_com(const ffd_params *p, const double q[6], int body, double com[2])
{
    static const double origin[2] = {0.0, 0.0};
    if (body < 0 || body >= FFD_NB) return FFD_BAD_ARG;
    ffd_chain c;
    ffd_rotations rot;
    ffd_rotations_of(q, &rot);
    ffd_chain_of_rot(p, &rot, body, body == 0 ? origin : p->link[body - 1].com, &c);
    ffd_chain_point(q, &c, com);
    return FFD_OK;
}

void ffd_system_com(const ffd_params *p, const double q[6], double com[2])
{
    double total = p->mass, r[2];
    com[0] = p->mass * q[0];
    com[1] = p->mass * q[1];
    for (int b = 1; b < FFD_NB; b++) {
        (void)ffd_body_com(p, q, b, r); /* b is in range by construction */
        com[0] += p->link[b - 1].mass * r[0];
        com[1] += p->link[b - 1].mass * r[1];
        total += p->link[b - 1].mass;
    }
    com[0] /= total;
    com[1] /= total;
}

double ffd_wrap_angle(double a)
{
    static const double pi = 3.14159265358979323846;
    if (a > pi || a <= -pi) {
        a = fmod(a + pi, 2.0 * pi);  /* (-2 pi, 2 pi), the sign of a + pi */
        if (a <= 0.0) a += 2.0 * pi; /* (0, 2 pi] */
        a -= pi;                     /* (-pi, pi] */
    }
    return a;
}

void ffd_q_from_pose(const double chaser[3], const double theta[3], double q[6])
{
    for (int i = 0; i < 3; i++) {
        q[i] = chaser[i];
        q[3 + i] = theta[i];
    }
}
