/* clearance.c - collision checks of the planner: smallest link-obstacle distance at one state and along a path. */
#include "ovf.h"

#include <math.h>
#include <stddef.h>

/* Distance from point c to segment a-b. */
static double point_segment_distance(const double c[2], const double a[2], const double b[2])
{
    const double dx = b[0] - a[0], dy = b[1] - a[1];
    const double len2 = dx * dx + dy * dy;
    double t = len2 > 0.0 ? ((c[0] - a[0]) * dx + (c[1] - a[1]) * dy) / len2 : 0.0;
    t = t < 0.0 ? 0.0 : (t > 1.0 ? 1.0 : t);
    return hypot(a[0] + t * dx - c[0], a[1] + t * dy - c[1]);
}

/* Smallest link-obstacle distance at q if it is below `best`, else a value
 * >= best: a segment farther from the rectangle's centre than best plus its
 * half-diagonal cannot be closer than best, so the exact test is skipped. */
static double clearance_below(const ffd_params *p, const ffd_rect *obstacles, int n_obstacles, const double q[6],
                              double best)
{
    double pts[8];
    ffd_joint_positions(p, q, pts);
    for (int i = 0; i < n_obstacles; i++) {
        const double half_diag = 0.5 * hypot(obstacles[i].width, obstacles[i].height);
        for (int j = 0; j < 3; j++) {
            const double a[2] = {pts[2 * j], pts[2 * j + 1]};
            const double b[2] = {pts[2 * j + 2], pts[2 * j + 3]};
            if (point_segment_distance(obstacles[i].center, a, b) - half_diag >= best) {
                continue;
            }
            double on_seg[2], on_rect[2];
            const double d = ffd_segment_rect_closest(a, b, &obstacles[i], on_seg, on_rect);
            if (d < best) {
                best = d;
            }
        }
    }
    return best;
}

double ovf_clearance(const ffd_params *p, const ffd_rect *obstacles, int n_obstacles, const double q[6])
{
    return clearance_below(p, obstacles, n_obstacles, q, 1e300);
}

double ovf_path_clearance(const ffd_params *p, const ffd_rect *obstacles, int n_obstacles,
                          const double *q_rows, int n, int *worst_row)
{
    double best = 1e300;
    int worst = 0;
    for (int r = 0; r < n; r++) {
        const double d = clearance_below(p, obstacles, n_obstacles, &q_rows[6L * r], best);
        if (d < best) {
            best = d;
            worst = r;
        }
    }
    if (worst_row != NULL) {
        *worst_row = worst;
    }
    return best;
}
