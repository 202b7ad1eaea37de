/* bench_fw.c - cost of one control cycle (fw_core_step while RUNNING, no I/O): replays recorded closed-loop inputs. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "ctest.h"
#include "fw_sim.h"

CTEST_STATE;

static struct sim s;

/* The measured region: only the control core, inputs already in memory. Not inlined so that
 * callgrind --toggle-collect=replay and the qemu trace can isolate it. */
__attribute__((noinline)) static void replay(struct fw_core *c, const struct fw_in *rec, int n, struct fw_out *out)
{
    for (int i = 0; i < n; i++)
        fw_core_step(c, &rec[i], out);
}

static double now_s(void)
{
    struct timespec t;
    (void)clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

int main(int argc, char **argv)
{
    int n = argc > 1 ? atoi(argv[1]) : 2000;
    int reps = argc > 2 ? atoi(argv[2]) : 20;
    if (n < 1 || n > 4000 || reps < 0) {
        fprintf(stderr, "usage: bench_fw [CYCLES<=4000] [TIMING_REPEATS]\n");
        return 2;
    }
    if (sim_init(&s) != 0) return 1;
    const double d[3] = {0.08, 0.05, 10.0 * SIM_DEG};
    if (sim_make_traj(&s, 10.0, d) != 0 || sim_boot_and_run(&s) != 0) {
        fprintf(stderr, "bench_fw: closed loop did not start\n");
        return 1;
    }
    for (int k = 0; k < 100; k++)
        sim_step(&s);
    /* record n cycles of real inputs (frames, datagrams) together with the core state before them */
    struct fw_in *rec = malloc(sizeof(struct fw_in) * (size_t)n);
    struct fw_core *start = malloc(sizeof *start), *c = malloc(sizeof *c);
    struct fw_out *out = malloc(sizeof *out);
    if (!rec || !start || !c || !out) return 1;
    *start = s.core;
    for (int i = 0; i < n; i++) {
        sim_step(&s);
        rec[i] = s.in;
    }
    if (s.core.state != FW_STATE_RUNNING || s.core.faults) {
        fprintf(stderr, "bench_fw: left RUNNING while recording\n");
        return 1;
    }
    *c = *start;
    replay(c, rec, n, out);
    /* the replay reproduces the recorded run exactly */
    int same = c->state == s.core.state && c->sample == s.core.sample && c->torque[0] == s.core.torque[0] &&
               c->theta_set[2] == s.core.theta_set[2];
    if (!same) {
        fprintf(stderr, "bench_fw: replay diverged from the recorded run\n");
        return 1;
    }
    double best = 1e9;
    for (int r = 0; r < reps; r++) {
        *c = *start;
        double t0 = now_s();
        replay(c, rec, n, out);
        double t = (now_s() - t0) / n;
        if (t < best) best = t;
    }
    printf("bench_fw: %d cycles replayed (RUNNING, eq. 23 + PID + estimator + supervision)", n);
    if (reps > 0) printf(", best %.3f us/cycle", best * 1e6);
    printf("\n");
    free(rec);
    free(start);
    free(c);
    free(out);
    sim_free(&s);
    (void)ctest;
    return 0;
}
