/* geometry.c - planar geometry for collision checks and the OVF (eq. 11, 14, 19): segments against rotated filled rectangles. */
#include <math.h>

#include "ffd.h"

/* World point -> rectangle frame (origin at its centre, axes along its sides). */
static void to_local(const ffd_rect *r, const double x[2], double out[2])
{
    const double c = cos(r->angle), s = sin(r->angle);
    const double dx = x[0] - r->center[0], dy = x[1] - r->center[1];
    out[0] = c * dx + s * dy;
    out[1] = -s * dx + c * dy;
}

static void to_world(const ffd_rect *r, const double x[2], double out[2])
{
    const double c = cos(r->angle), s = sin(r->angle);
    out[0] = r->center[0] + c * x[0] - s * x[1];
    out[1] = r->center[1] + s * x[0] + c * x[1];
}

/* Liang-Barsky clip of local segment a + t (b - a) against the box; returns
 * 1 with the entry parameter in *t_in when some t in [0, 1] is inside. */
static int clip(const double a[2], const double b[2], double hw, double hh, double *t_in)
{
    double t0 = 0.0, t1 = 1.0;
    const double d[2] = {b[0] - a[0], b[1] - a[1]};
    const double lo[2] = {-hw, -hh}, hi[2] = {hw, hh};
    for (int axis = 0; axis < 2; axis++) {
        if (d[axis] == 0.0) {
            if (a[axis] < lo[axis] || a[axis] > hi[axis]) return 0;
            continue;
        }
        double ta = (lo[axis] - a[axis]) / d[axis], tb = (hi[axis] - a[axis]) / d[axis];
        if (ta > tb) {
            const double t = ta;
            ta = tb;
            tb = t;
        }
        t0 = fmax(t0, ta);
        t1 = fmin(t1, tb);
        if (t0 > t1) return 0;
    }
    *t_in = t0;
    return 1;
}

/* Closest point of the local box to local point x. */
static void box_closest(const double x[2], double hw, double hh, double out[2])
{
    out[0] = fmax(-hw, fmin(hw, x[0]));
    out[1] = fmax(-hh, fmin(hh, x[1]));
}

/* Closest point of segment a-b to point x. */
static void segment_closest(const double a[2], const double b[2], const double x[2], double out[2])
{
    const double d[2] = {b[0] - a[0], b[1] - a[1]};
    const double len2 = d[0] * d[0] + d[1] * d[1];
    double t = 0.0;
    if (len2 > 0.0) t = fmax(0.0, fmin(1.0, ((x[0] - a[0]) * d[0] + (x[1] - a[1]) * d[1]) / len2));
    out[0] = a[0] + t * d[0];
    out[1] = a[1] + t * d[1];
}

double ffd_segment_rect_closest(const double a[2], const double b[2], const ffd_rect *r, double on_segment[2],
                                double on_rect[2])
{
    const double hw = 0.5 * r->width, hh = 0.5 * r->height;
    double la[2], lb[2], t;
    to_local(r, a, la);
    to_local(r, b, lb);
    if (clip(la, lb, hw, hh, &t)) {
        const double hit[2] = {la[0] + t * (lb[0] - la[0]), la[1] + t * (lb[1] - la[1])};
        to_world(r, hit, on_segment);
        on_rect[0] = on_segment[0];
        on_rect[1] = on_segment[1];
        return 0.0;
    }
    /* Disjoint convex sets in the plane: the closest pair has a vertex of one
     * of them, so it is an endpoint against the box or a corner against the segment. */
    double best = INFINITY, bs[2] = {0, 0}, br[2] = {0, 0}, cand[2];
    const double *ends[2] = {la, lb};
    for (int i = 0; i < 2; i++) {
        box_closest(ends[i], hw, hh, cand);
        const double dd = hypot(ends[i][0] - cand[0], ends[i][1] - cand[1]);
        if (dd < best) {
            best = dd;
            bs[0] = ends[i][0], bs[1] = ends[i][1];
            br[0] = cand[0], br[1] = cand[1];
        }
    }
    for (int k = 0; k < 4; k++) {
        const double corner[2] = {(k & 1) ? hw : -hw, (k & 2) ? hh : -hh};
        segment_closest(la, lb, corner, cand);
        const double dd = hypot(corner[0] - cand[0], corner[1] - cand[1]);
        if (dd < best) {
            best = dd;
            bs[0] = cand[0], bs[1] = cand[1];
            br[0] = corner[0], br[1] = corner[1];
        }
    }
    to_world(r, bs, on_segment);
    to_world(r, br, on_rect);
    return best;
}

int ffd_segment_rect_intersects(const double a[2], const double b[2], const ffd_rect *r)
{
    double la[2], lb[2], t;
    to_local(r, a, la);
    to_local(r, b, lb);
    return clip(la, lb, 0.5 * r->width, 0.5 * r->height, &t);
}

int ffd_point_in_rect(const double x[2], const ffd_rect *r)
{
    double l[2];
    to_local(r, x, l);
    return fabs(l[0]) <= 0.5 * r->width && fabs(l[1]) <= 0.5 * r->height;
}

/* Twice the signed area of the triangle o, a, b (> 0: counter-clockwise). */
static double orient(const double o[2], const double a[2], const double b[2])
{
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]);
}

/* x on segment a-b, given that the three points are collinear. */
static int on_collinear(const double a[2], const double b[2], const double x[2])
{
    return fmin(a[0], b[0]) <= x[0] && x[0] <= fmax(a[0], b[0]) && fmin(a[1], b[1]) <= x[1] && x[1] <= fmax(a[1], b[1]);
}

static int segments_intersect(const double a[2], const double b[2], const double c[2], const double d[2])
{
    const double o1 = orient(a, b, c), o2 = orient(a, b, d), o3 = orient(c, d, a), o4 = orient(c, d, b);
    if (((o1 > 0.0 && o2 < 0.0) || (o1 < 0.0 && o2 > 0.0)) && ((o3 > 0.0 && o4 < 0.0) || (o3 < 0.0 && o4 > 0.0)))
        return 1;
    return (o1 == 0.0 && on_collinear(a, b, c)) || (o2 == 0.0 && on_collinear(a, b, d)) ||
           (o3 == 0.0 && on_collinear(c, d, a)) || (o4 == 0.0 && on_collinear(c, d, b));
}

double ffd_segment_segment_distance(const double a[2], const double b[2], const double c[2], const double d[2])
{
    if (segments_intersect(a, b, c, d)) return 0.0;
    /* Disjoint segments: the closest pair has an endpoint of one of them. */
    const double *ends[4] = {a, b, c, d};
    double best = INFINITY, on[2];
    for (int i = 0; i < 4; i++) {
        if (i < 2)
            segment_closest(c, d, ends[i], on);
        else
            segment_closest(a, b, ends[i], on);
        best = fmin(best, hypot(ends[i][0] - on[0], ends[i][1] - on[1]));
    }
    return best;
}

void ffd_rect_corners(const ffd_rect *r, double corners[8])
{
    const double hw = 0.5 * r->width, hh = 0.5 * r->height;
    const double local[4][2] = {{-hw, -hh}, {hw, -hh}, {hw, hh}, {-hw, hh}};
    for (int k = 0; k < 4; k++)
        to_world(r, local[k], &corners[2 * k]);
}

double ffd_rect_rect_distance(const ffd_rect *r1, const ffd_rect *r2)
{
    /* r2 inside r1 touches none of r1's sides; every other overlap does. */
    if (ffd_point_in_rect(r2->center, r1)) return 0.0;
    double c[8], best = INFINITY, on_seg[2], on_rect[2];
    ffd_rect_corners(r1, c);
    /* Disjoint convex sets: the distance is that of r1's boundary to filled r2. */
    for (int k = 0; k < 4; k++) {
        const double *a = &c[2 * k], *b = &c[2 * ((k + 1) % 4)];
        best = fmin(best, ffd_segment_rect_closest(a, b, r2, on_seg, on_rect));
    }
    return best;
}
