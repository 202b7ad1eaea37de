/* dynamics.c - inertia matrix, Coriolis/centrifugal term, forward dynamics and RK4 of eq. (4), momentum and energy. */
#include <math.h>

#include "chain.h"
#include "ffd.h"

/* Mass and inertia of body b (0 chaser, 1..3 links). */
static double body_mass(const ffd_params *p, int b)
{
    return b == 0 ? p->mass : p->link[b - 1].mass;
}

static double body_inertia(const ffd_params *p, int b)
{
    return b == 0 ? p->inertia : p->link[b - 1].inertia;
}

/* The chain of body b's centre of mass. */
static void com_chain(const ffd_params *p, const ffd_rotations *rot, int b, ffd_chain *c)
{
    static const double origin[2] = {0.0, 0.0};
    ffd_chain_of_rot(p, rot, b, b == 0 ? origin : p->link[b - 1].com, c);
}

void ffd_mass_matrix(const ffd_params *p, const double q[6], double M[36])
{
    ffd_rotations rot;
    ffd_rotations_of(q, &rot);
    ffd_mass_matrix_rot(p, &rot, M);
}

/* v turned by the body angle phi_k. */
static void turn(const ffd_rotations *rot, int k, double v0, double v1, double out[2])
{
    out[0] = rot->c[k] * v0 - rot->s[k] * v1;
    out[1] = rot->s[k] * v0 + rot->c[k] * v1;
}

void ffd_mass_matrix_rot(const ffd_params *p, const ffd_rotations *rot, double M[36])
{
    /* M = sum_b m_b Jv_b^T Jv_b + I_b Jw_b^T Jw_b, with Jw_b = [0 0 1 1..1 0..0] (body b turns with
     * psi_ch and joints 1..b). Link b's CoM is r_ch + w_0 + ... + w_b (its chain: the mounting
     * point, the links before it, its own CoM offset), so Jv_b = [I_2, S W_0, ..., S W_b, 0] with
     * the tail sums W_j = w_j + ... + w_b (S: the 90 degree turn): the position block is
     * m_total I_2, the position-angle entries m_b S W_j and the angle block m_b W_i . W_j + I_b for
     * i, j <= b, summed over the bodies (the chaser's CoM is r_ch: it adds only its mass and I_0).
     * Only the upper triangle is formed (M is symmetric) and the zeros of Jv_b are skipped. */
    double mt = p->mass, lin[2][4] = {{0.0}}, ang[4][4] = {{p->inertia}};
    double head[4][2]; /* head[j] = w_j + ... + w_{b-1}: the chain up to joint b, from vector j on */
    turn(rot, 0, p->mount[0], p->mount[1], head[0]);
    for (int b = 1; b < FFD_NB; b++) {
        const ffd_link *l = &p->link[b - 1];
        double W[4][2], w[2];
        turn(rot, b, l->com[0], l->com[1], w);
        for (int j = 0; j < b; j++) {
            W[j][0] = head[j][0] + w[0];
            W[j][1] = head[j][1] + w[1];
        }
        W[b][0] = w[0];
        W[b][1] = w[1];
        mt += l->mass;
        for (int i = 0; i <= b; i++) {
            lin[0][i] += l->mass * -W[i][1];
            lin[1][i] += l->mass * W[i][0];
            for (int j = i; j <= b; j++)
                ang[i][j] = ang[i][j] + l->mass * (W[i][1] * W[j][1] + W[i][0] * W[j][0]) + l->inertia;
        }
        if (b + 1 < FFD_NB) { /* the full link b joins the head of the next link's chain */
            turn(rot, b, l->length, 0.0, w);
            for (int j = 0; j < b; j++) {
                head[j][0] += w[0];
                head[j][1] += w[1];
            }
            head[b][0] = w[0];
            head[b][1] = w[1];
        }
    }
    M[0] = M[7] = mt;
    M[1] = M[6] = 0.0;
    for (int j = 0; j < 4; j++) {
        M[2 + j] = M[(2 + j) * 6] = lin[0][j];
        M[6 + 2 + j] = M[(2 + j) * 6 + 1] = lin[1][j];
        for (int i = 0; i <= j; i++)
            M[(2 + i) * 6 + 2 + j] = M[(2 + j) * 6 + 2 + i] = ang[i][j];
    }
}

void ffd_coriolis(const ffd_params *p, const double q[6], const double qd[6], double c_out[6])
{
    /* Projected Newton-Euler (Kane): C(q, qd) qd = sum_b m_b Jv_b^T (dJv_b/dt qd).
     * The angular Jacobians are constant in the plane, so they add nothing. */
    ffd_rotations rot;
    ffd_rotations_of(q, &rot);
    for (int i = 0; i < 6; i++)
        c_out[i] = 0.0;
    for (int b = 0; b < FFD_NB; b++) {
        ffd_chain c;
        double J[12], a[2];
        com_chain(p, &rot, b, &c);
        ffd_chain_jacobian(&c, J);
        ffd_chain_bias(&c, qd, a);
        const double m = body_mass(p, b);
        for (int r = 0; r < 6; r++)
            c_out[r] += m * (J[r] * a[0] + J[6 + r] * a[1]);
    }
}

static int all_finite(int n, const double *v)
{
    for (int i = 0; i < n; i++) {
        if (!isfinite(v[i])) return 0;
    }
    return 1;
}

ffd_status ffd_forward_dynamics(const ffd_params *p, const double q[6], const double qd[6], const double Q[6],
                                double qdd[6])
{
    if (!all_finite(6, q) || !all_finite(6, qd) || !all_finite(6, Q)) return FFD_NONFINITE;
    double M[36], c[6], rhs[6];
    ffd_mass_matrix(p, q, M);
    ffd_coriolis(p, q, qd, c);
    for (int i = 0; i < 6; i++)
        rhs[i] = Q[i] - c[i];
    const ffd_status st = ffd_solve(6, M, rhs, qdd); /* eq. (4) */
    if (st != FFD_OK) return st;
    return all_finite(6, qdd) ? FFD_OK : FFD_NONFINITE;
}

ffd_status ffd_rk4_step(const ffd_params *p, double q[6], double qd[6], const double Q[6], double h)
{
    if (!isfinite(h)) return FFD_NONFINITE;
    /* State x = [qd; q], xdot = [qdd; qd] (eq. 4); classical RK4 with Q constant. */
    double kq[4][6], kv[4][6], qs[6], vs[6];
    static const double stage[4] = {0.0, 0.5, 0.5, 1.0};
    for (int s = 0; s < 4; s++) {
        for (int i = 0; i < 6; i++) {
            qs[i] = s == 0 ? q[i] : q[i] + stage[s] * h * kq[s - 1][i];
            vs[i] = s == 0 ? qd[i] : qd[i] + stage[s] * h * kv[s - 1][i];
        }
        const ffd_status st = ffd_forward_dynamics(p, qs, vs, Q, kv[s]);
        if (st != FFD_OK) return st;
        for (int i = 0; i < 6; i++)
            kq[s][i] = vs[i];
    }
    double qn[6], vn[6];
    for (int i = 0; i < 6; i++) {
        qn[i] = q[i] + h / 6.0 * (kq[0][i] + 2.0 * kq[1][i] + 2.0 * kq[2][i] + kq[3][i]);
        vn[i] = qd[i] + h / 6.0 * (kv[0][i] + 2.0 * kv[1][i] + 2.0 * kv[2][i] + kv[3][i]);
    }
    if (!all_finite(6, qn) || !all_finite(6, vn)) return FFD_NONFINITE;
    for (int i = 0; i < 6; i++) {
        q[i] = qn[i];
        qd[i] = vn[i];
    }
    return FFD_OK;
}

void ffd_momentum(const ffd_params *p, const double q[6], const double qd[6], double lin[2], double *ang)
{
    ffd_rotations rot;
    ffd_rotations_of(q, &rot);
    lin[0] = lin[1] = 0.0;
    *ang = 0.0;
    for (int b = 0; b < FFD_NB; b++) {
        ffd_chain c;
        double J[12], r[2], v[2] = {0.0, 0.0};
        com_chain(p, &rot, b, &c);
        ffd_chain_point(q, &c, r);
        ffd_chain_jacobian(&c, J);
        for (int i = 0; i < 6; i++) {
            v[0] += J[i] * qd[i];
            v[1] += J[6 + i] * qd[i];
        }
        const double m = body_mass(p, b);
        lin[0] += m * v[0];
        lin[1] += m * v[1];
        /* About the inertial origin: orbital part r x m v plus spin I phidot. */
        *ang += m * (r[0] * v[1] - r[1] * v[0]) + body_inertia(p, b) * ffd_body_rate(qd, b);
    }
}

double ffd_kinetic_energy(const ffd_params *p, const double q[6], const double qd[6])
{
    double M[36], e = 0.0;
    ffd_mass_matrix(p, q, M);
    for (int r = 0; r < 6; r++) {
        for (int s = 0; s < 6; s++)
            e += qd[r] * M[r * 6 + s] * qd[s];
    }
    return 0.5 * e;
}
