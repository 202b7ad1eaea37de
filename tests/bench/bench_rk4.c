/* bench_rk4.c - wall time of one RK4 step of eq. (4) in C, for comparison with the cffi binding (make bench). */
#include <stdio.h>
#include <time.h>

#include "ffd.h"

static double now_s(void)
{
    struct timespec ts;
    if (clock_gettime(CLOCK_MONOTONIC, &ts) != 0) {
        perror("clock_gettime");
        return 0.0;
    }
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

int main(void)
{
    ffd_params p;
    ffd_params_paper(&p);
    double q[6] = {0.2, 0.7, 0.0, 1.405, -2.086, -0.890}, qd[6] = {0}, Q[6] = {0, 0, 0, 0.01, -0.01, 0.005};
    const int n = 200000;
    double best = 1e30;
    for (int rep = 0; rep < 5; rep++) {
        const double t0 = now_s();
        for (int i = 0; i < n; i++) {
            if (ffd_rk4_step(&p, q, qd, Q, 1e-3) != FFD_OK) {
                fprintf(stderr, "bench_rk4: RK4 step failed\n");
                return 1;
            }
        }
        const double dt = (now_s() - t0) / n;
        best = dt < best ? dt : best;
    }
    printf("rk4_step_c_us %.4f\n", best * 1e6);
    return 0;
}
