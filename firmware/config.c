/* config.c - firmware configuration defaults, table-driven "key = value" parser, value checks. */
#include "config.h"
#include "traj.h"

#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

void fw_config_defaults(struct fw_config *c)
{
    memset(c, 0, sizeof *c);
    c->rate_hz = TRAJ_DEFAULT_RATE_HZ;
    c->time_dilation = 1.0;
    c->sched_fifo_priority = 0;
    snprintf(c->can_interface, sizeof c->can_interface, "can0");
    c->master_node_id = 127;
    c->sync_cob_id = 0x080;
    c->master_heartbeat_ms = 100;
    c->heartbeat_timeout_ms = 300;
    c->boot_timeout_ms = 3000;
    c->enable_timeout_ms = 500;
    c->stop_timeout_ms = 200;
    c->tpdo_max_missed_cycles = 3;
    c->shutdown_cycles = 25;
    c->overrun_max_consecutive = 5;
    c->vision_udp_port = 5005;
    snprintf(c->vision_bind_address, sizeof c->vision_bind_address, "0.0.0.0");
    c->vision_stale_ms = 50;
    c->vision_timeout_ms = 200;
    c->gc_per_s = 2.0;
    c->feedforward = 1;
    c->jd_cond_max = 100.0;
    c->tracking_pos_max_m = 0.10;
    c->tracking_psi_max_rad = 0.35;
    /* Vision noise (sub-mm) and its latency against the encoders (gripper
     * speed x latency, ~1 mm) stay well below; a stuck or slipped encoder
     * crosses it after ~0.02 rad of joint error. */
    c->encoder_vision_max_m = 0.010;
    c->encoder_vision_max_rad = 0.05;
    c->start_pos_max_m = 0.03;
    c->start_psi_max_rad = 0.10;
    c->torque_saturation_max_cycles = 250;
    c->hold_after_end_s = 2.0;
    c->status_period_cycles = 5;
    snprintf(c->traj_path, sizeof c->traj_path, "/var/lib/ovf-fw/trajectory.bin");
    snprintf(c->log_dir, sizeof c->log_dir, "/var/lib/ovf-fw/runs");
    for (int j = 0; j < FW_NJ; j++) {
        struct fw_joint_config *jc = &c->joint[j];
        jc->node_id = (uint32_t)(j + 1);
        jc->rpdo_cob_id = 0x200u + jc->node_id;
        jc->tpdo_cob_id = 0x180u + jc->node_id;
        jc->encoder_counts_per_rev = 524288.0; /* 19-bit absolute encoder */
        jc->encoder_offset_counts = 0.0;
        jc->direction = 1;
        jc->gear_ratio = 100.0;
        jc->rated_torque_mNm = 100.0;
        jc->velocity_lsb_rpm = 1.0;
        jc->min_rad = -2.9;
        jc->max_rad = 2.9;
        jc->rate_max_rad_s = 1.0;
        jc->rate_cmd_max_rad_s = 0.8;
        jc->torque_max_Nm = 5.0;
        jc->kp_Nm_per_rad = 30.0;
        jc->ki_Nm_per_rad_s = 10.0;
        jc->kd_Nm_s_per_rad = 3.0;
        jc->integral_max_Nm = 2.0;
        jc->track_max_rad = 0.2;
    }
    ffd_params_paper(&c->robot);
}

/* ---- key table ---- */

enum kind { K_U32, K_I32, K_F64, K_STR };

struct key {
    const char *name;
    enum kind kind;
    size_t offset;
    size_t size; /* K_STR: capacity */
};

#define KU(f) {#f, K_U32, offsetof(struct fw_config, f), 0}
#define KI(f) {#f, K_I32, offsetof(struct fw_config, f), 0}
#define KD(f) {#f, K_F64, offsetof(struct fw_config, f), 0}
#define KS(f) {#f, K_STR, offsetof(struct fw_config, f), sizeof(((struct fw_config *)0)->f)}

static const struct key global_keys[] = {
    KU(rate_hz), KD(time_dilation), KI(sched_fifo_priority), KS(can_interface), KU(master_node_id),
    KU(sync_cob_id), KU(master_heartbeat_ms), KU(heartbeat_timeout_ms), KU(boot_timeout_ms),
    KU(enable_timeout_ms), KU(stop_timeout_ms), KU(tpdo_max_missed_cycles), KU(shutdown_cycles),
    KU(overrun_max_consecutive), KU(vision_udp_port), KS(vision_bind_address), KU(vision_stale_ms),
    KU(vision_timeout_ms), KD(gc_per_s), KI(feedforward), KD(jd_cond_max), KD(tracking_pos_max_m),
    KD(tracking_psi_max_rad), KD(encoder_vision_max_m), KD(encoder_vision_max_rad), KD(start_pos_max_m), KD(start_psi_max_rad), KU(torque_saturation_max_cycles),
    KD(hold_after_end_s), KU(status_period_cycles), KS(traj_path), KS(log_dir), KS(serial_device),
#define KR(name, f) {name, K_F64, offsetof(struct fw_config, robot.f), 0}
    KR("robot_chaser_mass_kg", mass), KR("robot_chaser_inertia_kgm2", inertia), KR("robot_mount_x_m", mount[0]),
    KR("robot_mount_y_m", mount[1]),
#define KL(n, i)                                                                                          \
    KR("robot_link" #n "_length_m", link[i].length), KR("robot_link" #n "_mass_kg", link[i].mass),         \
        KR("robot_link" #n "_com_x_m", link[i].com[0]), KR("robot_link" #n "_com_y_m", link[i].com[1]),    \
        KR("robot_link" #n "_inertia_kgm2", link[i].inertia)
    KL(1, 0), KL(2, 1), KL(3, 2),
};

#define JU(f) {#f, K_U32, offsetof(struct fw_joint_config, f), 0}
#define JI(f) {#f, K_I32, offsetof(struct fw_joint_config, f), 0}
#define JD(f) {#f, K_F64, offsetof(struct fw_joint_config, f), 0}

static const struct key joint_keys[] = {
    JU(node_id), JU(rpdo_cob_id), JU(tpdo_cob_id), JD(encoder_counts_per_rev), JD(encoder_offset_counts),
    JI(direction), JD(gear_ratio), JD(rated_torque_mNm), JD(velocity_lsb_rpm), JD(min_rad), JD(max_rad),
    JD(rate_max_rad_s), JD(rate_cmd_max_rad_s), JD(torque_max_Nm), JD(kp_Nm_per_rad), JD(ki_Nm_per_rad_s),
    JD(kd_Nm_s_per_rad), JD(integral_max_Nm), JD(track_max_rad),
};

static void errf(char *err, size_t cap, const char *fmt, ...)
{
    if (!err || cap == 0) return;
    va_list ap;
    va_start(ap, fmt);
    (void)vsnprintf(err, cap, fmt, ap);
    va_end(ap);
}

static int set_value(const struct key *k, void *base, const char *val, char *err, size_t cap, int line)
{
    char *end = NULL;
    errno = 0;
    switch (k->kind) {
    case K_U32: {
        if (val[0] == '-') break;
        unsigned long long v = strtoull(val, &end, 0);
        if (errno || end == val || *end || v > 0xFFFFFFFFull) break;
        *(uint32_t *)((char *)base + k->offset) = (uint32_t)v;
        return 0;
    }
    case K_I32: {
        long long v = strtoll(val, &end, 0);
        if (errno || end == val || *end || v < -2147483647LL || v > 2147483647LL) break;
        *(int32_t *)((char *)base + k->offset) = (int32_t)v;
        return 0;
    }
    case K_F64: {
        double v = strtod(val, &end);
        if (errno || end == val || *end || !isfinite(v)) break;
        *(double *)((char *)base + k->offset) = v;
        return 0;
    }
    case K_STR: {
        size_t n = strlen(val);
        if (n >= k->size) {
            errf(err, cap, "line %d: %s: value longer than %zu characters", line, k->name, k->size - 1);
            return -1;
        }
        memcpy((char *)base + k->offset, val, n + 1);
        return 0;
    }
    }
    errf(err, cap, "line %d: %s: '%s' is not a valid %s", line, k->name, val,
         k->kind == K_U32 ? "unsigned integer" : k->kind == K_I32 ? "integer" : "finite number");
    return -1;
}

static char *trim(char *s)
{
    while (*s == ' ' || *s == '\t') s++;
    size_t n = strlen(s);
    while (n > 0 && (s[n - 1] == ' ' || s[n - 1] == '\t' || s[n - 1] == '\r')) s[--n] = '\0';
    return s;
}

int fw_config_parse(struct fw_config *c, const char *text, char *err, size_t err_cap)
{
    char line[512];
    int lineno = 0;
    const char *p = text;
    while (*p) {
        lineno++;
        const char *nl = strchr(p, '\n');
        size_t n = nl ? (size_t)(nl - p) : strlen(p);
        if (n >= sizeof line) {
            errf(err, err_cap, "line %d: longer than %zu characters", lineno, sizeof line - 1);
            return -1;
        }
        memcpy(line, p, n);
        line[n] = '\0';
        p += n + (nl ? 1 : 0);
        char *hash = strchr(line, '#');
        if (hash) *hash = '\0';
        char *s = trim(line);
        if (!*s) continue;
        char *eq = strchr(s, '=');
        if (!eq) {
            errf(err, err_cap, "line %d: expected 'key = value'", lineno);
            return -1;
        }
        *eq = '\0';
        char *key = trim(s), *val = trim(eq + 1);
        const struct key *k = NULL;
        void *base = c;
        if (strncmp(key, "joint", 5) == 0 && key[5] >= '1' && key[5] <= '0' + FW_NJ && key[6] == '_') {
            base = &c->joint[key[5] - '1'];
            for (size_t i = 0; i < sizeof joint_keys / sizeof joint_keys[0]; i++)
                if (strcmp(key + 7, joint_keys[i].name) == 0) k = &joint_keys[i];
        } else {
            for (size_t i = 0; i < sizeof global_keys / sizeof global_keys[0]; i++)
                if (strcmp(key, global_keys[i].name) == 0) k = &global_keys[i];
        }
        if (!k) {
            errf(err, err_cap, "line %d: unknown key '%s'", lineno, key);
            return -1;
        }
        if (set_value(k, base, val, err, err_cap, lineno) != 0) return -1;
    }
    return fw_config_check(c, err, err_cap);
}

int fw_config_load(struct fw_config *c, const char *path, char *err, size_t err_cap)
{
    char text[65536];
    FILE *f = fopen(path, "r");
    if (!f) {
        errf(err, err_cap, "%s: %s", path, strerror(errno));
        return -1;
    }
    size_t n = fread(text, 1, sizeof text - 1, f);
    int bad = ferror(f);
    int more = !bad && n == sizeof text - 1 && fgetc(f) != EOF;
    if (fclose(f) != 0 || bad) {
        errf(err, err_cap, "%s: read error", path);
        return -1;
    }
    if (more) {
        errf(err, err_cap, "%s: larger than 64 KiB", path);
        return -1;
    }
    text[n] = '\0';
    if (strlen(text) != n) {
        errf(err, err_cap, "%s: contains a NUL byte", path);
        return -1;
    }
    char inner[400];
    if (fw_config_parse(c, text, inner, sizeof inner) != 0) {
        errf(err, err_cap, "%s: %s", path, inner);
        return -1;
    }
    return 0;
}

#define REQ(cond, ...)                                                                                    \
    do {                                                                                                  \
        if (!(cond)) {                                                                                    \
            errf(err, err_cap, __VA_ARGS__);                                                              \
            return -1;                                                                                    \
        }                                                                                                 \
    } while (0)

int fw_config_check(const struct fw_config *c, char *err, size_t err_cap)
{
    const double pi = 3.14159265358979323846;
    REQ(c->rate_hz >= 50 && c->rate_hz <= 600, "rate_hz = %u: must be 50..600 (CAN bus load < 50 %%, docs/can.md)",
        c->rate_hz);
    REQ(c->time_dilation >= 1.0 && c->time_dilation <= 1000.0, "time_dilation must be 1..1000");
    REQ(c->sched_fifo_priority >= 0 && c->sched_fifo_priority <= 99, "sched_fifo_priority must be 0..99");
    REQ(c->can_interface[0] != '\0', "can_interface must not be empty");
    REQ(c->master_node_id >= 1 && c->master_node_id <= 127, "master_node_id must be 1..127");
    REQ(c->sync_cob_id >= 1 && c->sync_cob_id <= 0x7FF, "sync_cob_id must be 0x001..0x7FF");
    REQ(c->master_heartbeat_ms >= 10 && c->master_heartbeat_ms <= 10000, "master_heartbeat_ms must be 10..10000");
    REQ(c->heartbeat_timeout_ms >= 20 && c->heartbeat_timeout_ms <= 10000, "heartbeat_timeout_ms must be 20..10000");
    REQ(c->boot_timeout_ms >= 100 && c->boot_timeout_ms <= 60000, "boot_timeout_ms must be 100..60000");
    REQ(c->enable_timeout_ms >= 10 && c->enable_timeout_ms <= 10000, "enable_timeout_ms must be 10..10000");
    REQ(c->stop_timeout_ms >= 10 && c->stop_timeout_ms <= 10000, "stop_timeout_ms must be 10..10000");
    REQ(c->tpdo_max_missed_cycles >= 1 && c->tpdo_max_missed_cycles <= 100, "tpdo_max_missed_cycles must be 1..100");
    REQ(c->shutdown_cycles >= 1 && c->shutdown_cycles <= 5000, "shutdown_cycles must be 1..5000");
    REQ(c->overrun_max_consecutive >= 1 && c->overrun_max_consecutive <= 1000,
        "overrun_max_consecutive must be 1..1000");
    REQ(c->vision_udp_port >= 1 && c->vision_udp_port <= 65535, "vision_udp_port must be 1..65535");
    REQ(c->vision_stale_ms >= 1 && c->vision_stale_ms < c->vision_timeout_ms,
        "vision_stale_ms must be >= 1 and < vision_timeout_ms");
    REQ(c->vision_timeout_ms <= 2000, "vision_timeout_ms must be <= 2000 (propagation beyond is not trusted)");
    REQ(c->gc_per_s > 0.0 && c->gc_per_s <= 50.0, "gc_per_s must be in (0, 50]");
    REQ(c->feedforward == 0 || c->feedforward == 1, "feedforward must be 0 or 1");
    REQ(c->jd_cond_max >= 2.0 && c->jd_cond_max <= 1e6, "jd_cond_max must be 2..1e6");
    REQ(c->tracking_pos_max_m > 0.0 && c->tracking_pos_max_m <= 1.0, "tracking_pos_max_m must be in (0, 1]");
    REQ(c->tracking_psi_max_rad > 0.0 && c->tracking_psi_max_rad <= pi, "tracking_psi_max_rad must be in (0, pi]");
    REQ(c->encoder_vision_max_m > 0.0 && c->encoder_vision_max_m <= c->tracking_pos_max_m,
        "encoder_vision_max_m must be in (0, tracking_pos_max_m]");
    REQ(c->encoder_vision_max_rad > 0.0 && c->encoder_vision_max_rad <= c->tracking_psi_max_rad,
        "encoder_vision_max_rad must be in (0, tracking_psi_max_rad]");
    REQ(c->start_pos_max_m > 0.0 && c->start_pos_max_m <= c->tracking_pos_max_m,
        "start_pos_max_m must be in (0, tracking_pos_max_m]");
    REQ(c->start_psi_max_rad > 0.0 && c->start_psi_max_rad <= c->tracking_psi_max_rad,
        "start_psi_max_rad must be in (0, tracking_psi_max_rad]");
    REQ(c->torque_saturation_max_cycles >= 1 && c->torque_saturation_max_cycles <= 100000,
        "torque_saturation_max_cycles must be 1..100000");
    REQ(c->hold_after_end_s >= 0.0 && c->hold_after_end_s <= 60.0, "hold_after_end_s must be 0..60");
    REQ(c->status_period_cycles >= 1 && c->status_period_cycles <= 1000, "status_period_cycles must be 1..1000");
    REQ(c->traj_path[0] != '\0', "traj_path must not be empty");
    REQ(c->log_dir[0] != '\0', "log_dir must not be empty");
    uint32_t ids[2 + 3 * FW_NJ];
    int nids = 0;
    ids[nids++] = c->sync_cob_id;
    ids[nids++] = 0x700u + c->master_node_id;
    for (int j = 0; j < FW_NJ; j++) {
        const struct fw_joint_config *jc = &c->joint[j];
        int n = j + 1;
        REQ(jc->node_id >= 1 && jc->node_id <= 127, "joint%d_node_id must be 1..127", n);
        REQ(jc->node_id != c->master_node_id, "joint%d_node_id equals master_node_id", n);
        for (int k = 0; k < j; k++) REQ(c->joint[k].node_id != jc->node_id, "joint%d_node_id is not unique", n);
        REQ(jc->rpdo_cob_id >= 0x181 && jc->rpdo_cob_id <= 0x57F, "joint%d_rpdo_cob_id must be 0x181..0x57F", n);
        REQ(jc->tpdo_cob_id >= 0x181 && jc->tpdo_cob_id <= 0x57F, "joint%d_tpdo_cob_id must be 0x181..0x57F", n);
        ids[nids++] = jc->rpdo_cob_id;
        ids[nids++] = jc->tpdo_cob_id;
        ids[nids++] = 0x080u + jc->node_id; /* EMCY */
        REQ(jc->encoder_counts_per_rev >= 256.0 && jc->encoder_counts_per_rev <= 1073741824.0 &&
                jc->encoder_counts_per_rev == floor(jc->encoder_counts_per_rev),
            "joint%d_encoder_counts_per_rev must be an integer in 256..2^30", n);
        REQ(fabs(jc->encoder_offset_counts) < 2147483647.0, "joint%d_encoder_offset_counts out of INTEGER32 range", n);
        REQ(jc->direction == 1 || jc->direction == -1, "joint%d_direction must be 1 or -1", n);
        REQ(jc->gear_ratio >= 1.0 && jc->gear_ratio <= 10000.0, "joint%d_gear_ratio must be 1..10000", n);
        REQ(jc->rated_torque_mNm > 0.0 && jc->rated_torque_mNm <= 100000.0,
            "joint%d_rated_torque_mNm must be in (0, 100000]", n);
        REQ(jc->velocity_lsb_rpm > 0.0 && jc->velocity_lsb_rpm <= 100.0, "joint%d_velocity_lsb_rpm must be in (0, 100]",
            n);
        REQ(jc->min_rad < jc->max_rad && jc->min_rad >= -pi && jc->max_rad <= pi,
            "joint%d: need -pi <= min_rad < max_rad <= pi", n);
        REQ(jc->rate_max_rad_s > 0.0 && jc->rate_max_rad_s <= 10.0, "joint%d_rate_max_rad_s must be in (0, 10]", n);
        REQ(jc->rate_cmd_max_rad_s > 0.0 && jc->rate_cmd_max_rad_s <= jc->rate_max_rad_s,
            "joint%d_rate_cmd_max_rad_s must be in (0, rate_max_rad_s]", n);
        /* The 16-bit velocity object must represent twice the rate limit (docs/can.md, section 5). */
        double lsb_rad_s = jc->velocity_lsb_rpm * 2.0 * pi / 60.0 / jc->gear_ratio;
        REQ(2.0 * jc->rate_max_rad_s / lsb_rad_s <= 32767.0,
            "joint%d: velocity_lsb_rpm too small: 2 x rate_max_rad_s does not fit the 16-bit velocity", n);
        REQ(lsb_rad_s <= jc->rate_max_rad_s / 50.0,
            "joint%d: velocity_lsb_rpm too coarse: resolution worse than rate_max_rad_s / 50", n);
        REQ(jc->torque_max_Nm > 0.0, "joint%d_torque_max_Nm must be > 0", n);
        double pm = 1000.0 * jc->torque_max_Nm / (jc->gear_ratio * jc->rated_torque_mNm / 1000.0);
        REQ(pm <= 32767.0, "joint%d_torque_max_Nm exceeds the INTEGER16 target torque range (%.0f per mille)", n, pm);
        REQ(jc->kp_Nm_per_rad >= 0.0 && jc->ki_Nm_per_rad_s >= 0.0 && jc->kd_Nm_s_per_rad >= 0.0,
            "joint%d: PID gains must be >= 0", n);
        REQ(jc->kp_Nm_per_rad > 0.0, "joint%d_kp_Nm_per_rad must be > 0", n);
        REQ(jc->integral_max_Nm >= 0.0 && jc->integral_max_Nm <= jc->torque_max_Nm,
            "joint%d_integral_max_Nm must be in [0, torque_max_Nm]", n);
        REQ(jc->track_max_rad > 0.0 && jc->track_max_rad <= 1.0, "joint%d_track_max_rad must be in (0, 1]", n);
    }
    const ffd_params *r = &c->robot;
    REQ(ffd_params_check(r) == FFD_OK, "robot_*: masses, inertias and lengths must be finite and > 0");
    REQ(r->mass <= 1000.0 && r->inertia <= 1000.0, "robot_chaser_mass_kg / _inertia_kgm2 implausible (> 1000)");
    REQ(fabs(r->mount[0]) <= 2.0 && fabs(r->mount[1]) <= 2.0, "robot_mount_*_m must be within 2 m");
    for (int i = 0; i < FW_NJ; i++) {
        const ffd_link *l = &r->link[i];
        REQ(l->length <= 2.0 && l->mass <= 100.0 && l->inertia <= 100.0,
            "robot_link%d: length <= 2 m, mass <= 100 kg, inertia <= 100 kg m^2", i + 1);
        REQ(fabs(l->com[0]) <= l->length && fabs(l->com[1]) <= l->length,
            "robot_link%d_com_*_m must lie within one link length", i + 1);
    }
    for (int a = 0; a < nids; a++)
        for (int b = 0; b < a; b++) REQ(ids[a] != ids[b], "COB-id 0x%03X is used twice", ids[a]);
    for (int a = 0; a < nids; a++)
        for (int j = 0; j < FW_NJ; j++)
            REQ(ids[a] != 0x700u + c->joint[j].node_id, "COB-id 0x%03X collides with a heartbeat", ids[a]);
    return 0;
}
