/* clearance.c - the planner's collision model: capsule links, the chaser body, obstacles and self-collision, per kind. */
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

/* Lowers entry `kind` of c to d (with its obstacle, link and row) when d is smaller. */
static void lower(ovf_clearances *c, int kind, double d, int obstacle, int link, int row)
{
    if (d < c->clearance[kind]) {
        c->clearance[kind] = d;
        c->obstacle[kind] = obstacle;
        c->link[kind] = link;
        c->row[kind] = row;
    }
}

/* Links against obstacles: a capsule farther from the rectangle's centre than
 * the current best plus its half-diagonal and half width cannot be closer,
 * so the exact test is skipped. */
static void link_obstacle(const ovf_shape *s, const double pts[8], int row, ovf_clearances *c)
{
    for (int i = 0; i < s->n_obstacles; i++) {
        const double half_diag = 0.5 * hypot(s->obstacles[i].width, s->obstacles[i].height);
        for (int j = 0; j < 3; j++) {
            const double a[2] = {pts[2 * j], pts[2 * j + 1]};
            const double b[2] = {pts[2 * j + 2], pts[2 * j + 3]};
            const double r = 0.5 * s->width[j];
            if (point_segment_distance(s->obstacles[i].center, a, b) - half_diag - r >=
                c->clearance[OVF_KIND_OBSTACLE]) {
                continue;
            }
            double on_seg[2], on_rect[2];
            lower(c, OVF_KIND_OBSTACLE, ffd_segment_rect_closest(a, b, &s->obstacles[i], on_seg, on_rect) - r, i, j + 1,
                  row);
        }
    }
}

void ovf_chaser_body(const ovf_shape *s, const double q[6], ffd_rect *body)
{
    body->center[0] = q[0];
    body->center[1] = q[1];
    body->width = s->chaser_size[0];
    body->height = s->chaser_size[1];
    body->angle = q[2];
}

/* Self-collision (links 1 and 3, the only non-adjacent pair), links 2 and 3
 * against the chaser body, the chaser body against the obstacles. */
static void arm_and_body(const ovf_shape *s, const double q[6], const double pts[8], int row, ovf_clearances *c)
{
    const double d13 = ffd_segment_segment_distance(&pts[0], &pts[2], &pts[4], &pts[6]);
    lower(c, OVF_KIND_SELF, d13 - 0.5 * (s->width[0] + s->width[2]), -1, 3, row);
    if (!(s->chaser_size[0] > 0.0 && s->chaser_size[1] > 0.0)) {
        return;
    }
    ffd_rect body;
    ovf_chaser_body(s, q, &body);
    for (int j = 1; j < 3; j++) {
        double on_seg[2], on_rect[2];
        const double d = ffd_segment_rect_closest(&pts[2 * j], &pts[2 * j + 2], &body, on_seg, on_rect);
        lower(c, OVF_KIND_CHASER, d - 0.5 * s->width[j], -1, j + 1, row);
    }
    for (int i = 0; i < s->n_obstacles; i++) {
        lower(c, OVF_KIND_BODY, ffd_rect_rect_distance(&body, &s->obstacles[i]), i, 0, row);
    }
}

void ovf_clearances_init(ovf_clearances *c)
{
    for (int k = 0; k < OVF_KINDS; k++) {
        c->clearance[k] = 1e300;
        c->obstacle[k] = -1;
        c->link[k] = 0;
        c->row[k] = 0;
    }
}

void ovf_state_clearances(const ffd_params *p, const ovf_shape *s, const double q[6], int row, ovf_clearances *c)
{
    double pts[8];
    ffd_joint_positions(p, q, pts);
    link_obstacle(s, pts, row, c);
    arm_and_body(s, q, pts, row, c);
}

int ovf_collision(const ovf_shape *s, const ovf_clearances *c)
{
    /* Obstacles keep the margin; the arm and the chaser may not touch themselves. */
    const double limit[OVF_KINDS] = {s->margin, 0.0, 0.0, s->margin};
    for (int k = 0; k < OVF_KINDS; k++) {
        if (c->clearance[k] <= limit[k]) {
            return k + 1;
        }
    }
    return 0;
}

void ovf_path_clearances(const ffd_params *p, const ovf_shape *s, const double *q_rows, int n, ovf_clearances *c)
{
    ovf_clearances_init(c);
    for (int r = 0; r < n; r++) {
        ovf_state_clearances(p, s, &q_rows[6L * r], r, c);
    }
}
