/* jacobian.c - zero-momentum (generalised) Jacobians: the chaser's reaction and the dynamic Jacobian J_D (eqs. 9-10, 21). */
#include <math.h>

#include "chain.h"
#include "ffd.h"

/*
 * With zero linear and angular momentum the first three rows of M qd vanish
 * (they are the generalised momenta of x_ch, y_ch, psi_ch), so
 *   [v_ch; omega_ch] = -M_ch^-1 M_ch/m dtheta              (eq. 6 blocks)
 * and any point velocity J_ch [v_ch; omega_ch] + J_m dtheta becomes
 *   (J_m - J_ch M_ch^-1 M_ch/m) dtheta = J_D dtheta         (eq. 10).
 * reaction[r*3 + j] = d(chaser velocity r)/d(dtheta_j).
 */
static ffd_status chaser_reaction(const ffd_params *p, const double q[6], double reaction[9])
{
    double M[36], Mch[9], Mchm[9];
    ffd_mass_matrix(p, q, M);
    for (int r = 0; r < 3; r++) {
        for (int s = 0; s < 3; s++) {
            Mch[r * 3 + s] = M[r * 6 + s];
            Mchm[r * 3 + s] = -M[r * 6 + 3 + s];
        }
    }
    return ffd_solve_multi(3, 3, Mch, Mchm, reaction);
}

ffd_status ffd_chaser_velocity(const ffd_params *p, const double q[6], const double dtheta[3],
                               double chaser_vel[3])
{
    double reaction[9];
    const ffd_status st = chaser_reaction(p, q, reaction);
    if (st != FFD_OK)
        return st;
    for (int r = 0; r < 3; r++)
        chaser_vel[r] = reaction[r * 3 + 0] * dtheta[0] + reaction[r * 3 + 1] * dtheta[1] +
                        reaction[r * 3 + 2] * dtheta[2];
    return FFD_OK;
}

/* Zero-momentum Jacobian rows of a point with linear Jacobian Jv (2x6). */
static void reduce(const double Jv[12], const double reaction[9], double out[6])
{
    for (int r = 0; r < 2; r++) {
        for (int j = 0; j < 3; j++) {
            double v = Jv[r * 6 + 3 + j];
            for (int k = 0; k < 3; k++)
                v += Jv[r * 6 + k] * reaction[k * 3 + j];
            out[r * 3 + j] = v;
        }
    }
}

ffd_status ffd_dynamic_jacobian(const ffd_params *p, const double q[6], double JD[9])
{
    double reaction[9], Jv[12], lin[6];
    const ffd_status st = chaser_reaction(p, q, reaction);
    if (st != FFD_OK)
        return st;
    const double tip[2] = {p->link[2].length, 0.0};
    ffd_chain c;
    ffd_chain_of(p, q, 3, tip, &c);
    ffd_chain_jacobian(&c, Jv);
    reduce(Jv, reaction, lin);
    for (int i = 0; i < 6; i++)
        JD[i] = lin[i];
    /* omega_g = omega_ch + sum dtheta (eq. 8 differentiated). */
    for (int j = 0; j < 3; j++)
        JD[6 + j] = 1.0 + reaction[2 * 3 + j];
    for (int i = 0; i < 9; i++) {
        if (!isfinite(JD[i]))
            return FFD_NONFINITE;
    }
    return FFD_OK;
}

ffd_status ffd_point_dynamic_jacobian(const ffd_params *p, const double q[6], int link, double s,
                                      double J[6])
{
    if (link < 1 || link > FFD_NJ || !isfinite(s))
        return FFD_BAD_ARG;
    double reaction[9], Jv[12];
    const ffd_status st = chaser_reaction(p, q, reaction);
    if (st != FFD_OK)
        return st;
    const double local[2] = {s, 0.0};
    ffd_chain c;
    ffd_chain_of(p, q, link, local, &c);
    ffd_chain_jacobian(&c, Jv);
    reduce(Jv, reaction, J);
    /* Eq. (21): the point is treated as the end of link `link`, so only joints
     * 1..link move it (and, through momentum, the chaser). */
    for (int r = 0; r < 2; r++) {
        for (int j = link; j < 3; j++)
            J[r * 3 + j] = 0.0;
    }
    return FFD_OK;
}
