/* testutil.h - helpers for the shared-dynamics C tests: a local PRNG, small vector ops (the paper's initial state: paper.h). */
#ifndef TESTUTIL_H
#define TESTUTIL_H
#include <math.h>
#include <stdint.h>

#include "ffd.h"
#include "paper.h"

/* xorshift64*: deterministic, state owned by the caller. */
static inline double rnd_uniform(uint64_t *s, double lo, double hi)
{
    *s ^= *s >> 12;
    *s ^= *s << 25;
    *s ^= *s >> 27;
    const uint64_t v = *s * 2685821657736338717ULL;
    return lo + (hi - lo) * ((double)(v >> 11) / 9007199254740992.0);
}

static inline void rnd_config(uint64_t *s, double q[6])
{
    q[0] = rnd_uniform(s, -1.0, 1.0);
    q[1] = rnd_uniform(s, -1.0, 1.0);
    for (int i = 2; i < 6; i++)
        q[i] = rnd_uniform(s, -M_PI, M_PI);
}

static inline double norm(int n, const double *v)
{
    double s = 0.0;
    for (int i = 0; i < n; i++)
        s += v[i] * v[i];
    return sqrt(s);
}
#endif
