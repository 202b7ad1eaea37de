/* ovf_util.h - small helpers shared by the planner's C files (not part of the bound API). */
#ifndef OVF_UTIL_H
#define OVF_UTIL_H

#include <math.h>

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

#endif /* OVF_UTIL_H */
