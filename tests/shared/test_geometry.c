/* test_geometry.c - segment/rotated-rectangle closest points and intersection against brute-force sampling. */
#include <stdio.h>

#include "ctest.h"
#include "ffd.h"
#include "testutil.h"

CTEST_STATE;

/* Exact distance from x to the filled rectangle (0 inside), by clamping in its frame. */
static double point_rect_distance(const double x[2], const ffd_rect *r)
{
    const double c = cos(r->angle), s = sin(r->angle);
    const double dx = x[0] - r->center[0], dy = x[1] - r->center[1];
    const double lx = c * dx + s * dy, ly = -s * dx + c * dy;
    const double ex = fmax(fabs(lx) - r->width / 2, 0.0), ey = fmax(fabs(ly) - r->height / 2, 0.0);
    return hypot(ex, ey);
}

int main(void)
{
    uint64_t s = 2024;
    int agree_hit = 0, trials = 400, hits = 0;
    double worst = 0.0;
    for (int t = 0; t < trials; t++) {
        const ffd_rect r = {.center = {rnd_uniform(&s, -0.5, 0.5), rnd_uniform(&s, -0.5, 0.5)},
                            .width = rnd_uniform(&s, 0.05, 0.5),
                            .height = rnd_uniform(&s, 0.05, 0.5),
                            .angle = rnd_uniform(&s, -M_PI, M_PI)};
        const double a[2] = {rnd_uniform(&s, -1, 1), rnd_uniform(&s, -1, 1)};
        const double b[2] = {rnd_uniform(&s, -1, 1), rnd_uniform(&s, -1, 1)};
        double ps[2], pr[2];
        const double d = ffd_segment_rect_closest(a, b, &r, ps, pr);
        const int hit = ffd_segment_rect_intersects(a, b, &r);
        hits += hit;
        /* Brute force: dense samples along the segment. */
        const int n = 4000;
        double brute = INFINITY;
        int brute_hit = 0;
        for (int i = 0; i <= n; i++) {
            const double x[2] = {a[0] + (b[0] - a[0]) * i / n, a[1] + (b[1] - a[1]) * i / n};
            brute_hit |= ffd_point_in_rect(x, &r);
            brute = fmin(brute, point_rect_distance(x, &r));
        }
        /* Sampling overestimates by at most half the sample spacing. */
        const double spacing = hypot(b[0] - a[0], b[1] - a[1]) / n;
        worst = fmax(worst, fabs(d - brute));
        CHECK(d <= brute + 1e-12);
        CHECK(brute - d <= spacing);
        agree_hit += (hit == brute_hit) || (brute_hit == 0 && d < spacing);
        CHECK((d == 0.0) == (hit == 1));
        /* The reported points realise the distance and lie on their sets. */
        CHECK_NEAR(hypot(ps[0] - pr[0], ps[1] - pr[1]), d, 1e-12);
        CHECK(point_rect_distance(pr, &r) < 1e-12);
        const double cross = (b[0] - a[0]) * (ps[1] - a[1]) - (b[1] - a[1]) * (ps[0] - a[0]);
        CHECK(fabs(cross) < 1e-9);
    }
    printf("  %d random segment/rectangle pairs (%d intersecting): worst |d - brute| %.2e m\n", trials, hits, worst);
    CHECK(agree_hit == trials);
    CHECK(hits > 20 && hits < trials - 20);

    /* The paper's obstacle and the segment from the initial gripper position to p_T cross it (eq. 11). */
    const ffd_rect obstacle = {.center = {1.2, 0.55}, .width = 0.12, .height = 0.22, .angle = 0.0};
    const double g[2] = {1.0009, 0.5496}, pt[2] = {1.35, 0.55};
    CHECK(ffd_segment_rect_intersects(g, pt, &obstacle));
    const double above[2] = {1.0, 0.7}, above2[2] = {1.4, 0.7};
    double ps[2], pr[2];
    CHECK_NEAR(ffd_segment_rect_closest(above, above2, &obstacle, ps, pr), 0.04, 1e-12);
    CHECK_NEAR(pr[1], 0.66, 1e-12);
    return CTEST_END("test_geometry");
}
