/* mismatch.c - seeded truth around the nominal model (see mismatch.h): draws, plant config, camera bias, air-bearing drag. */
#include "mismatch.h"

#include <math.h>
#include <string.h>

#define PI  3.14159265358979323846
#define DEG (PI / 180.0)

/* Viscous air film (mismatch.h): c = mu A / h, k = mu / h * integral r^2 dA. */
static void air_pads(double n_pads, double pad_diameter_m, double pad_radius_m, double *c, double *k)
{
    const double mu = 1.81e-5, film = 10e-6;
    double a = 0.5 * pad_diameter_m, area = PI * a * a;
    *c = n_pads * mu * area / film;
    /* A disc of radius a whose centre is at distance R: integral r^2 dA = A (R^2 + a^2 / 2). */
    *k = n_pads * mu / film * area * (pad_radius_m * pad_radius_m + 0.5 * a * a);
}

void hilp_uncertainty_default(hilp_uncertainty *u)
{
    memset(u, 0, sizeof *u);
    u->effects = HILP_MM_ALL;
    u->mass_rel = 0.05;
    u->inertia_rel = 0.20;
    u->com_m = 0.005;
    u->length_m = 0.001;
    u->mount_m = 0.002;
    air_pads(3.0, 0.080, 0.20, &u->drag_N_s_m[0], &u->drag_N_m_s[0]);
    for (int b = 1; b < 4; b++)
        air_pads(1.0, 0.040, 0.0, &u->drag_N_s_m[b], &u->drag_N_m_s[b]);
    u->drift_m_s = 0.002;
    u->drift_rad_s = 0.1 * DEG;
    u->encoder_zero_rad = 0.1 * DEG;
    u->vision_bias_m = 0.001;
    u->vision_bias_rad = 0.2 * DEG;
}

static int bound_ok(double b)
{
    return isfinite(b) && b >= 0.0;
}

ffd_status hilp_uncertainty_check(const hilp_uncertainty *u)
{
    if ((u->effects & ~(unsigned)HILP_MM_ALL) != 0) return FFD_BAD_ARG;
    if (!bound_ok(u->mass_rel) || u->mass_rel >= 1.0 || !bound_ok(u->inertia_rel) || u->inertia_rel >= 1.0)
        return FFD_BAD_ARG;
    if (!bound_ok(u->com_m) || !bound_ok(u->length_m) || !bound_ok(u->mount_m) || !bound_ok(u->drift_m_s) ||
        !bound_ok(u->drift_rad_s) || !bound_ok(u->encoder_zero_rad) || !bound_ok(u->vision_bias_m) ||
        !bound_ok(u->vision_bias_rad))
        return FFD_BAD_ARG;
    for (int b = 0; b < 4; b++)
        if (!bound_ok(u->drag_N_s_m[b]) || !bound_ok(u->drag_N_m_s[b])) return FFD_BAD_ARG;
    return FFD_OK;
}

static uint64_t splitmix64(uint64_t *state)
{
    uint64_t z = (*state += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
}

double hilp_rng_uniform(uint64_t *state)
{
    return (double)(splitmix64(state) >> 11) * 0x1.0p-53;
}

double hilp_rng_normal(uint64_t *state)
{
    double u1 = 1.0 - hilp_rng_uniform(state); /* (0, 1]: log is finite */
    double u2 = hilp_rng_uniform(state);
    return sqrt(-2.0 * log(u1)) * cos(2.0 * PI * u2);
}

/* Uniform in [-b, b] when the effect is on; the stream advances either way, so switching one
 * effect off leaves every other draw of the same seed as it was. */
static double draw(uint64_t *rng, unsigned effects, unsigned bit, double b)
{
    double v = (2.0 * hilp_rng_uniform(rng) - 1.0) * b;
    return (effects & bit) ? v : 0.0;
}

static const char *const names[HILP_MM_NDRAWN] = {
    "mass_chaser",    "mass_link1",    "mass_link2",    "mass_link3",     "inertia_chaser", "inertia_link1",
    "inertia_link2",  "inertia_link3", "com_link1_x",   "com_link1_y",    "com_link2_x",    "com_link2_y",
    "com_link3_x",    "com_link3_y",   "length_link1",  "length_link2",   "length_link3",   "mount_x",
    "mount_y",        "drift_vx",      "drift_vy",      "drift_omega",    "encoder_zero_1", "encoder_zero_2",
    "encoder_zero_3", "vision_bias_x", "vision_bias_y", "vision_bias_psi"};

const char *hilp_truth_name(int i)
{
    return i >= 0 && i < HILP_MM_NDRAWN ? names[i] : NULL;
}

ffd_status hilp_truth_draw(const hilp_uncertainty *u, const ffd_params *nominal, uint64_t seed, hilp_truth *t)
{
    if (hilp_uncertainty_check(u) != FFD_OK || ffd_params_check(nominal) != FFD_OK) return FFD_BAD_ARG;
    hilp_truth n;
    memset(&n, 0, sizeof n);
    n.seed = seed;
    n.body = *nominal;
    /* A distinct stream per seed: seeds 0, 1, 2 ... are decorrelated by splitmix64 itself. */
    uint64_t rng = seed ^ 0x6D69736D61746368ull;
    unsigned e = u->effects;
    double *d = n.drawn;
    int i = 0;
    d[i] = draw(&rng, e, HILP_MM_MASS, u->mass_rel) * nominal->mass;
    n.body.mass = nominal->mass + d[i++];
    for (int l = 0; l < 3; l++) {
        d[i] = draw(&rng, e, HILP_MM_MASS, u->mass_rel) * nominal->link[l].mass;
        n.body.link[l].mass = nominal->link[l].mass + d[i++];
    }
    d[i] = draw(&rng, e, HILP_MM_INERTIA, u->inertia_rel) * nominal->inertia;
    n.body.inertia = nominal->inertia + d[i++];
    for (int l = 0; l < 3; l++) {
        d[i] = draw(&rng, e, HILP_MM_INERTIA, u->inertia_rel) * nominal->link[l].inertia;
        n.body.link[l].inertia = nominal->link[l].inertia + d[i++];
    }
    for (int l = 0; l < 3; l++)
        for (int k = 0; k < 2; k++) {
            d[i] = draw(&rng, e, HILP_MM_COM, u->com_m);
            n.body.link[l].com[k] = nominal->link[l].com[k] + d[i++];
        }
    for (int l = 0; l < 3; l++) {
        d[i] = draw(&rng, e, HILP_MM_LENGTH, u->length_m);
        n.body.link[l].length = nominal->link[l].length + d[i++];
    }
    for (int k = 0; k < 2; k++) {
        d[i] = draw(&rng, e, HILP_MM_MOUNT, u->mount_m);
        n.body.mount[k] = nominal->mount[k] + d[i++];
    }
    /* Drift: uniform over the disc of radius drift_m_s, and +-drift_rad_s. */
    double r = u->drift_m_s * sqrt(hilp_rng_uniform(&rng)), a = 2.0 * PI * hilp_rng_uniform(&rng);
    double w = (2.0 * hilp_rng_uniform(&rng) - 1.0) * u->drift_rad_s;
    if (e & HILP_MM_DRIFT) {
        n.drift[0] = r * cos(a);
        n.drift[1] = r * sin(a);
        n.drift[2] = w;
    }
    for (int k = 0; k < 3; k++)
        d[i++] = n.drift[k];
    for (int j = 0; j < 3; j++) {
        n.encoder_zero_rad[j] = draw(&rng, e, HILP_MM_ENCODER, u->encoder_zero_rad);
        d[i++] = n.encoder_zero_rad[j];
    }
    for (int k = 0; k < 2; k++) {
        n.vision_bias[k] = draw(&rng, e, HILP_MM_VISION, u->vision_bias_m);
        d[i++] = n.vision_bias[k];
    }
    n.vision_bias[2] = draw(&rng, e, HILP_MM_VISION, u->vision_bias_rad);
    d[i++] = n.vision_bias[2];
    if (e & HILP_MM_DRAG)
        for (int b = 0; b < 4; b++) {
            n.drag_N_s_m[b] = u->drag_N_s_m[b];
            n.drag_N_m_s[b] = u->drag_N_m_s[b];
        }
    if (ffd_params_check(&n.body) != FFD_OK) return FFD_BAD_ARG; /* a CoM or length bound larger than the link itself */
    *t = n;
    return FFD_OK;
}

void hilp_truth_apply(const hilp_truth *t, hilp_config *c)
{
    c->body = t->body;
    for (int b = 0; b < 4; b++) {
        c->drag_N_s_m[b] = t->drag_N_s_m[b];
        c->drag_N_m_s[b] = t->drag_N_m_s[b];
    }
    for (int j = 0; j < 3; j++) {
        /* Reading offset + d theta cpr / 2 pi; the firmware subtracts its nominal offset, so a
         * shift of d e cpr / 2 pi makes it read theta + e. */
        const hilp_drive *dr = &c->drive[j];
        if (t->encoder_zero_rad[j] != 0.0)
            c->drive[j].offset_counts +=
                (double)dr->direction * t->encoder_zero_rad[j] * dr->counts_per_rev / (2.0 * PI);
    }
}

void hilp_camera_bias(const hilp_truth *t, const double centre[2], const double pose[3], double seen[3])
{
    double cb = cos(t->vision_bias[2]), sb = sin(t->vision_bias[2]);
    double dx = pose[0] - centre[0], dy = pose[1] - centre[1];
    seen[0] = centre[0] + cb * dx - sb * dy + t->vision_bias[0];
    seen[1] = centre[1] + sb * dx + cb * dy + t->vision_bias[1];
    seen[2] = ffd_wrap_angle(pose[2] + t->vision_bias[2]);
}

void hilp_drag_add(const ffd_params *p, const double c[4], const double k[4], const double q[6], const double qd[6],
                   double Q[6])
{
    /* Body b's CoM: r_b = x_ch + sum of the vectors w_k of its chain; a rotation of coordinate
     * 2 + m (m = 0: psi_ch, m = 1..3: theta_m) turns the vectors from joint m outwards, i.e.
     * d r_b / d q_{2+m} = S (r_b - o_m), o_0 = chaser CoM, o_m = joint m (S: +90 deg). The
     * angular rate of body b is qd_2 + ... + qd_{2+b}. Q_i += J_b,i . F_b + [i in 2..2+b] tau_b. */
    int any = 0;
    for (int b = 0; b < 4; b++)
        any |= c[b] != 0.0 || k[b] != 0.0;
    if (!any) return; /* no drag: Q untouched, bit for bit */
    double pts[8], o[4][2];
    ffd_joint_positions(p, q, pts);
    o[0][0] = q[0];
    o[0][1] = q[1];
    for (int m = 1; m < 4; m++) {
        o[m][0] = pts[2 * (m - 1)];
        o[m][1] = pts[2 * (m - 1) + 1];
    }
    for (int b = 0; b < 4; b++) {
        if (c[b] == 0.0 && k[b] == 0.0) continue;
        double r[2];
        (void)ffd_body_com(p, q, b, r); /* b in range */
        double v[2] = {qd[0], qd[1]}, omega = 0.0;
        for (int m = 0; m <= b; m++) {
            omega += qd[2 + m];
            v[0] += -(r[1] - o[m][1]) * qd[2 + m];
            v[1] += (r[0] - o[m][0]) * qd[2 + m];
        }
        double F[2] = {-c[b] * v[0], -c[b] * v[1]}, tau = -k[b] * omega;
        Q[0] += F[0];
        Q[1] += F[1];
        for (int m = 0; m <= b; m++)
            Q[2 + m] += -(r[1] - o[m][1]) * F[0] + (r[0] - o[m][0]) * F[1] + tau;
    }
}
