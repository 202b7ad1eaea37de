/* paper.h - the paper's initial configuration (section 4.2, scenarios/paper.toml [initial]) for the C tests. */
#ifndef TESTS_PAPER_H
#define TESTS_PAPER_H

#include "ffd.h"

/* q = (x_ch, y_ch, psi_ch, theta1..3): chaser CoM (0.2, 0.7) m, psi_ch = 0,
 * theta = (80.50, -119.51, -51.00) deg. */
static inline void paper_initial_q(double q[6])
{
    const double deg = 3.14159265358979323846 / 180.0;
    q[0] = 0.2;
    q[1] = 0.7;
    q[2] = 0.0;
    q[3] = 80.50 * deg;
    q[4] = -119.51 * deg;
    q[5] = -51.00 * deg;
}

/* The paper's arm (ffd_params_paper) at that configuration: its zero-momentum context. */
static inline ffd_status paper_initial_context(ffd_zero_momentum *z)
{
    ffd_params p;
    double q[6];
    ffd_params_paper(&p);
    paper_initial_q(q);
    return ffd_zero_momentum_prepare(&p, q, z);
}

#endif /* TESTS_PAPER_H */
