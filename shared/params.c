/* params.c - the paper's system parameters (Table 1, section 4.1) and their validation. */
#include <math.h>

#include "ffd.h"

void ffd_params_paper(ffd_params *p)
{
    /* Section 4.1: chaser mass, inertia and mounting point r_m in the chaser frame. */
    p->mass = 58.69;
    p->inertia = 2.418;
    p->mount[0] = 0.377;
    p->mount[1] = -0.001;
    /* Table 1: length, mass, CoM in the link frame, inertia about the CoM. */
    p->link[0] = (ffd_link){.length = 0.45, .mass = 2.81, .com = {0.136, -0.002}, .inertia = 0.0637};
    p->link[1] = (ffd_link){.length = 0.45, .mass = 2.82, .com = {0.134, -0.001}, .inertia = 0.0635};
    p->link[2] = (ffd_link){.length = 0.31, .mass = 4.64, .com = {0.151, 0.0}, .inertia = 0.0515};
}

static int positive(double v)
{
    return isfinite(v) && v > 0.0;
}

ffd_status ffd_params_check(const ffd_params *p)
{
    if (!positive(p->mass) || !positive(p->inertia) || !isfinite(p->mount[0]) || !isfinite(p->mount[1]))
        return FFD_BAD_ARG;
    for (int i = 0; i < FFD_NJ; i++) {
        const ffd_link *l = &p->link[i];
        if (!positive(l->length) || !positive(l->mass) || !positive(l->inertia) || !isfinite(l->com[0]) ||
            !isfinite(l->com[1]))
            return FFD_BAD_ARG;
    }
    return FFD_OK;
}
