/* main.c - campaign-run: seeded runs of one trajectory (campaign.h), one JSON line per run on stdout. */
#include <errno.h>
#include <stddef.h>
#include <inttypes.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "campaign.h"
#include "config.h"
#include "faults.h"
#include "keys.h"
#include "traj.h"

static const char usage[] =
    "usage: campaign-run --traj IMAGE [--config FILE] [--seeds FIRST COUNT] [--stride S]\n"
    "                    [--target X,Y,PSI] [--obstacle CX,CY,W,H,ANGLE]... [--set KEY=VALUE]...\n"
    "                    [--without NAME]... [--path FILE --decim N] [--list-keys]\n"
    "Runs seeds FIRST, FIRST+S, ... (COUNT runs) and prints one JSON object per run.\n";

/* Keys of --set: the campaign's own sizes, one table (docs/campaign.md lists them); the fields are 32 bits wide. */
_Static_assert(sizeof(unsigned) == 4 && sizeof(int) == 4, "FW_KEY_U32 and FW_KEY_I32 fields");
#define KD(n, f) {n, FW_KEY_F64, offsetof(cmp_setup, f), 0}
static const struct fw_key keys[] = {
    {"mm_effects", FW_KEY_U32, offsetof(cmp_setup, uncertainty.effects), 0},
    KD("mass_rel", uncertainty.mass_rel),
    KD("inertia_rel", uncertainty.inertia_rel),
    KD("com_m", uncertainty.com_m),
    KD("length_m", uncertainty.length_m),
    KD("mount_m", uncertainty.mount_m),
    KD("drift_m_s", uncertainty.drift_m_s),
    KD("drift_rad_s", uncertainty.drift_rad_s),
    KD("encoder_zero_rad", uncertainty.encoder_zero_rad),
    KD("vision_bias_m", uncertainty.vision_bias_m),
    KD("vision_bias_rad", uncertainty.vision_bias_rad),
    {"plant_effects", FW_KEY_U32, offsetof(cmp_setup, plant.effects), 0},
    KD("current_lag_s", plant.current_lag_s),
    KD("torque_limit_Nm", plant.torque_limit_Nm),
    KD("coulomb_Nm", plant.coulomb_Nm),
    KD("viscous_Nm_s", plant.viscous_Nm_s),
    KD("friction_vel_rad_s", plant.friction_vel_rad_s),
    {"encoder_step_counts", FW_KEY_I32, offsetof(cmp_setup, plant.encoder_step_counts), 0},
    KD("tilt_force_N", plant.tilt_force_N),
    KD("tilt_direction_rad", plant.tilt_direction_rad),
    KD("vision_rate_hz", vision_rate_hz),
    KD("vision_latency_s", vision_latency_s),
    KD("vision_noise_m", vision_noise_m),
    KD("vision_noise_rad", vision_noise_rad),
    KD("frame_loss", frame_loss),
    KD("settle_s", settle_s),
};

/* Effects that --without switches off, by name (docs/campaign.md). */
struct effect {
    const char *name;
    char group; /* 'm' truth (hilp_uncertainty.effects), 'p' plant (hilp_config.effects), 'c' camera / bus */
    unsigned bit;
};
static const struct effect effects[] = {
    {"mass", 'm', HILP_MM_MASS},
    {"inertia", 'm', HILP_MM_INERTIA},
    {"com", 'm', HILP_MM_COM},
    {"length", 'm', HILP_MM_LENGTH},
    {"mount", 'm', HILP_MM_MOUNT},
    {"drag", 'm', HILP_MM_DRAG},
    {"drift", 'm', HILP_MM_DRIFT},
    {"encoder-zero", 'm', HILP_MM_ENCODER},
    {"vision-bias", 'm', HILP_MM_VISION},
    {"mismatch", 'm', HILP_MM_ALL},
    {"lag", 'p', HILP_CURRENT_LAG},
    {"torque-limit", 'p', HILP_TORQUE_LIMIT},
    {"friction", 'p', HILP_FRICTION},
    {"encoder-step", 'p', HILP_ENCODER_STEP},
    {"tilt", 'p', HILP_TILT},
    {"vision-noise", 'c', 1},
    {"vision-latency", 'c', 2},
    {"frame-loss", 'c', 4},
    {"disturbances", 'c', 7},
};

static int without(cmp_setup *s, const char *name)
{
    for (size_t i = 0; i < sizeof effects / sizeof effects[0]; i++) {
        if (strcmp(effects[i].name, name) != 0) continue;
        unsigned b = effects[i].bit;
        if (effects[i].group == 'm') s->uncertainty.effects &= ~b;
        if (effects[i].group == 'p') s->plant.effects &= ~b;
        if (effects[i].group == 'c') {
            if (b & 1) s->vision_noise_m = s->vision_noise_rad = 0.0;
            if (b & 2) s->vision_latency_s = 0.0;
            if (b & 4) s->frame_loss = 0.0;
        }
        if (!strcmp(name, "disturbances")) s->plant.effects = 0;
        return 0;
    }
    return -1;
}

static int set_key(cmp_setup *s, const char *kv)
{
    char name[64];
    const char *eq = strchr(kv, '=');
    if (!eq || (size_t)(eq - kv) >= sizeof name) return -1;
    memcpy(name, kv, (size_t)(eq - kv));
    name[eq - kv] = '\0';
    const struct fw_key *k = fw_key_find(keys, sizeof keys / sizeof keys[0], name);
    return k ? fw_key_set(k, s, eq + 1) : -1;
}

static int parse_list(const char *text, double *out, int n)
{
    const char *p = text;
    for (int i = 0; i < n; i++) {
        char *end;
        errno = 0;
        out[i] = strtod(p, &end);
        if (end == p || errno || !isfinite(out[i])) return -1;
        if (i + 1 < n) {
            if (*end != ',') return -1;
            p = end + 1;
        } else if (*end) {
            return -1;
        }
    }
    return 0;
}

static int bad(const char *msg, const char *arg)
{
    fprintf(stderr, "campaign-run: %s%s%s (campaign-run --help)\n", msg, arg ? ": " : "", arg ? arg : "");
    return 2;
}

static void print_result(const cmp_result *r)
{
    printf("{\"seed\": %" PRIu64 ", \"completed\": %s, \"faults\": [", r->seed, r->completed ? "true" : "false");
    int first = 1;
    for (int b = 0; b < FW_FAULT_COUNT; b++)
        if (r->faults & (1u << b)) {
            printf("%s\"%s\"", first ? "" : ", ", fw_fault_name(1u << b));
            first = 0;
        }
    printf("], \"start_result\": %d, \"plant_status\": %d", r->start_result == UINT32_MAX ? -1 : (int)r->start_result,
           r->plant_status);
    printf(", \"final_error\": [%.9g, %.9g, %.9g], \"final_seen\": [%.9g, %.9g, %.9g]", r->final_error[0],
           r->final_error[1], r->final_error[2], r->final_seen[0], r->final_seen[1], r->final_seen[2]);
    printf(", \"rms_tracking_m\": %.9g, \"max_tracking_m\": %.9g", r->rms_tracking_m, r->max_tracking_m);
    if (isfinite(r->min_clearance_m))
        printf(", \"min_clearance_m\": %.9g", r->min_clearance_m);
    else
        printf(", \"min_clearance_m\": null");
    printf(", \"collision\": %s, \"t_end_s\": %.4f, \"cycles\": %ld, \"drawn\": {", r->collision ? "true" : "false",
           r->t_end_s, r->cycles);
    for (int i = 0; i < HILP_MM_NDRAWN; i++)
        printf("%s\"%s\": %.9g", i ? ", " : "", hilp_truth_name(i), r->truth.drawn[i]);
    printf("}}\n");
    fflush(stdout);
}

int main(int argc, char **argv)
{
    static struct fw_config cfg;
    static uint8_t image[TRAJ_MAX_BYTES];
    cmp_setup s;
    cmp_setup_default(&s);
    fw_config_defaults(&cfg);
    const char *traj_path = NULL, *path_out = NULL;
    long long first = 0, count = 1, stride = 1;
    int decim = 5;
    char err[256];
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        const char *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (!strcmp(a, "--help")) {
            fputs(usage, stdout);
            return 0;
        }
        if (!strcmp(a, "--list-keys")) {
            for (size_t k = 0; k < sizeof keys / sizeof keys[0]; k++)
                printf("set %s\n", keys[k].name);
            for (size_t k = 0; k < sizeof effects / sizeof effects[0]; k++)
                printf("without %s\n", effects[k].name);
            return 0;
        }
        if (!v) return bad("missing value after", a);
        if (!strcmp(a, "--traj")) {
            traj_path = v;
        } else if (!strcmp(a, "--config")) {
            if (fw_config_load(&cfg, v, err, sizeof err) != 0) return bad(err, v);
        } else if (!strcmp(a, "--seeds")) {
            if (i + 2 >= argc) return bad("--seeds needs FIRST COUNT", NULL);
            char *e1, *e2;
            first = strtoll(argv[i + 1], &e1, 0);
            count = strtoll(argv[i + 2], &e2, 0);
            if (*e1 || *e2 || first < 0 || count < 1)
                return bad("--seeds FIRST COUNT: integers, FIRST >= 0, COUNT >= 1", NULL);
            i++;
        } else if (!strcmp(a, "--stride")) {
            char *e;
            stride = strtoll(v, &e, 0);
            if (*e || stride < 1) return bad("--stride must be an integer >= 1", v);
        } else if (!strcmp(a, "--target")) {
            if (parse_list(v, s.target, 3) != 0) return bad("--target X,Y,PSI (m, m, rad)", v);
        } else if (!strcmp(a, "--obstacle")) {
            double o[5];
            if (parse_list(v, o, 5) != 0 || s.n_obstacles >= CMP_MAX_OBSTACLES)
                return bad("--obstacle CX,CY,W,H,ANGLE (m, rad), at most 8", v);
            s.obstacles[s.n_obstacles++] = (ffd_rect){{o[0], o[1]}, o[2], o[3], o[4]};
        } else if (!strcmp(a, "--set")) {
            if (set_key(&s, v) != 0) return bad("--set KEY=VALUE with a known key and a number (--list-keys)", v);
        } else if (!strcmp(a, "--without")) {
            if (without(&s, v) != 0) return bad("--without NAME with a known effect (--list-keys)", v);
        } else if (!strcmp(a, "--path")) {
            path_out = v;
        } else if (!strcmp(a, "--decim")) {
            char *e;
            long d = strtol(v, &e, 0);
            if (*e || d < 1) return bad("--decim must be an integer >= 1", v);
            decim = (int)d;
        } else {
            return bad("unknown option", a);
        }
        i++;
    }
    if (!traj_path) return bad("--traj is required", NULL);
    size_t len = 0;
    traj_header h;
    traj_status ts = traj_load_file(traj_path, image, sizeof image, &len, cfg.rate_hz, &h);
    if (ts != TRAJ_OK) {
        fprintf(stderr, "campaign-run: %s: not a valid trajectory image at %u Hz (traj_status %d)\n", traj_path,
                cfg.rate_hz, (int)ts);
        return 2;
    }
    s.cfg = &cfg;
    s.traj = image;
    s.traj_count = h.count;
    FILE *pf = NULL;
    if (path_out && !(pf = fopen(path_out, "w"))) {
        fprintf(stderr, "campaign-run: cannot write %s: %s\n", path_out, strerror(errno));
        return 1;
    }
    for (long long k = 0; k < count; k++) {
        cmp_result r;
        if (cmp_run(&s, (uint64_t)(first + k * stride), &r, pf, decim, err, sizeof err) != 0) {
            fprintf(stderr, "campaign-run: %s\n", err);
            if (pf) fclose(pf);
            return 2;
        }
        print_result(&r);
    }
    if (pf && fclose(pf) != 0) {
        fprintf(stderr, "campaign-run: writing %s failed\n", path_out);
        return 1;
    }
    return 0;
}
