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

/* Exact distance from x to segment a-b. */
static double point_segment(const double x[2], const double a[2], const double b[2])
{
    const double dx = b[0] - a[0], dy = b[1] - a[1], len2 = dx * dx + dy * dy;
    double t = len2 > 0.0 ? ((x[0] - a[0]) * dx + (x[1] - a[1]) * dy) / len2 : 0.0;
    t = fmax(0.0, fmin(1.0, t));
    return hypot(a[0] + t * dx - x[0], a[1] + t * dy - x[1]);
}

/* Segment-segment distance against dense samples of the first segment. */
static void test_segment_segment(uint64_t *s)
{
    int touching = 0;
    for (int t = 0; t < 400; t++) {
        double a[2], b[2], c[2], d[2];
        for (int i = 0; i < 2; i++) {
            a[i] = rnd_uniform(s, -1, 1), b[i] = rnd_uniform(s, -1, 1);
            c[i] = rnd_uniform(s, -1, 1), d[i] = rnd_uniform(s, -1, 1);
        }
        if (t % 10 == 0) { /* collinear overlapping and end-to-end cases */
            c[0] = a[0] + 0.5 * (b[0] - a[0]), c[1] = a[1] + 0.5 * (b[1] - a[1]);
            d[0] = b[0] + (t % 20 == 0 ? 0.3 : 0.0) * (b[0] - a[0]),
            d[1] = b[1] + (t % 20 == 0 ? 0.3 : 0.0) * (b[1] - a[1]);
        }
        const double dist = ffd_segment_segment_distance(a, b, c, d);
        CHECK_NEAR(dist, ffd_segment_segment_distance(d, c, b, a), 1e-12);
        const int n = 4000;
        double brute = INFINITY;
        for (int i = 0; i <= n; i++) {
            const double x[2] = {a[0] + (b[0] - a[0]) * i / n, a[1] + (b[1] - a[1]) * i / n};
            brute = fmin(brute, point_segment(x, c, d));
        }
        const double spacing = hypot(b[0] - a[0], b[1] - a[1]) / n;
        CHECK(dist <= brute + 1e-12);
        CHECK(brute - dist <= spacing);
        touching += dist == 0.0;
    }
    CHECK(touching > 40 && touching < 360);
}

/* Rectangle-rectangle distance against a grid over the filled first rectangle. */
static void test_rect_rect(uint64_t *s)
{
    int overlapping = 0;
    for (int t = 0; t < 300; t++) {
        ffd_rect r[2];
        for (int k = 0; k < 2; k++) {
            r[k].center[0] = rnd_uniform(s, -0.5, 0.5), r[k].center[1] = rnd_uniform(s, -0.5, 0.5);
            r[k].width = rnd_uniform(s, 0.02, 0.6), r[k].height = rnd_uniform(s, 0.02, 0.6);
            r[k].angle = rnd_uniform(s, -M_PI, M_PI);
        }
        const double d = ffd_rect_rect_distance(&r[0], &r[1]);
        CHECK_NEAR(d, ffd_rect_rect_distance(&r[1], &r[0]), 1e-12);
        const int n = 80;
        double brute = INFINITY, corners[8];
        ffd_rect_corners(&r[0], corners);
        const double ux[2] = {corners[2] - corners[0], corners[3] - corners[1]};
        const double uy[2] = {corners[6] - corners[0], corners[7] - corners[1]};
        for (int i = 0; i <= n; i++) {
            for (int j = 0; j <= n; j++) {
                const double x[2] = {corners[0] + ux[0] * i / n + uy[0] * j / n,
                                     corners[1] + ux[1] * i / n + uy[1] * j / n};
                brute = fmin(brute, point_rect_distance(x, &r[1]));
            }
        }
        const double cell = hypot(r[0].width, r[0].height) / n;
        CHECK(d <= brute + 1e-12);
        CHECK(brute - d <= cell);
        CHECK((d == 0.0) == (brute == 0.0) || brute < cell);
        overlapping += d == 0.0;
    }
    CHECK(overlapping > 20 && overlapping < 280);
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
    test_segment_segment(&s);
    test_rect_rect(&s);
    return CTEST_END("test_geometry");
}
