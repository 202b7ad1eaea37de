/* bench.c - timing helper for make bench-plan: RK4 steps of eq. (4) in a C loop, no per-call overhead. */
#include "ovf.h"

ffd_status ovf_rk4_steps(const ffd_params *p, double q[6], double qd[6], const double Q[6], double h, int n)
{
    for (int i = 0; i < n; i++) {
        const ffd_status st = ffd_rk4_step(p, q, qd, Q, h);
        if (st != FFD_OK) {
            return st;
        }
    }
    return FFD_OK;
}
