/* ovf_util.h - small helpers shared by the planner's C files (not part of the bound API). */
#ifndef OVF_UTIL_H
#define OVF_UTIL_H

#include <math.h>

#include "ovf.h"

/* 1 when every v[0..n) is finite. */
static inline int ovf_finite(const double *v, int n)
{
    for (int i = 0; i < n; i++) {
        if (!isfinite(v[i])) {
            return 0;
        }
    }
    return 1;
}

/* One RK4 step of the kinematic limit (chaser from zero momentum) with the
 * joint rates thd held over h; qd gets the rates at the start. 0 on failure. */
int ovf_kin_step(const ffd_params *p, double q[6], double qd[6], const double thd[3], double h);

/* The joint (1..3) of q outside the problem's ranges, 0 when all are inside. */
int ovf_joint_outside(const ovf_problem *pr, const double q[6]);

#endif /* OVF_UTIL_H */
