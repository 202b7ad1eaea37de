/* config.c - firmware configuration defaults, table-driven "key = value" parser, value checks. */
#include "config.h"
#include "keys.h"
#include "traj.h"

#include <arpa/inet.h>
#include <errno.h>
#include <math.h>
#include <net/if.h>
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
    c->nmt_reset_communication = 1;
    c->enable_timeout_ms = 500;
    c->stop_timeout_ms = 200;
    c->tpdo_max_missed_cycles = 3;
    c->shutdown_cycles = 25;
    c->overrun_max_consecutive = 5;
    c->vision_udp_port = 5005;
    snprintf(c->vision_bind_address, sizeof c->vision_bind_address, "0.0.0.0");
    snprintf(c->vision_sender_address, sizeof c->vision_sender_address, "0.0.0.0");
    c->vision_sender_port = 0;
    c->vision_stale_ms = 50;
    c->vision_timeout_ms = 200;
    c->gc_per_s = 2.0;
    c->feedforward = 1;
    c->hold_integral = 0;
    c->drift_observer_s = 2.0;
    c->joint_decoupling = 1;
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
    /* The planner's references satisfy FK to rounding; 2 mm / 0.01 rad leaves
     * room for a CSV printed with 6 decimals while a reference off the arm's
     * kinematics (start_pos_max_m is 30 mm) is refused before it is stored. */
    c->traj_fk_max_m = 0.002;
    c->traj_fk_max_rad = 0.01;
    c->traj_rest_max_rad_s = 0.01;
    c->status_period_cycles = 5;
    snprintf(c->traj_path, sizeof c->traj_path, "/var/lib/ovf-fw/trajectory.bin");
    snprintf(c->log_dir, sizeof c->log_dir, "/var/lib/ovf-fw/runs");
    for (int j = 0; j < FW_NJ; j++) {
        struct fw_joint_config *jc = &c->joint[j];
        jc->node_id = (uint32_t)(j + 1);
        jc->rpdo_cob_id = 0x200u + jc->node_id;
        jc->tpdo_cob_id = 0x180u + jc->node_id;
        jc->tpdo2_cob_id = 0x280u + jc->node_id;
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
        jc->accel_max_rad_s2 = 5.0; /* 2.3 rad/s^2 is the largest of scenarios/; 5 Nm on ~1 kg m^2 of arm */
    }
    ffd_params_paper(&c->robot);
}

/* ---- key table ---- */

#define KU(f) {#f, FW_KEY_U32, offsetof(struct fw_config, f), 0}
#define KI(f) {#f, FW_KEY_I32, offsetof(struct fw_config, f), 0}
#define KD(f) {#f, FW_KEY_F64, offsetof(struct fw_config, f), 0}
#define KS(f) {#f, FW_KEY_STR, offsetof(struct fw_config, f), sizeof(((struct fw_config *)0)->f)}

static const struct fw_key global_keys[] = {
    KU(rate_hz),
    KD(time_dilation),
    KI(sched_fifo_priority),
    KI(lockstep),
    KS(can_interface),
    KU(master_node_id),
    KU(sync_cob_id),
    KU(sync_counter_overflow),
    KU(master_heartbeat_ms),
    KU(heartbeat_timeout_ms),
    KU(boot_timeout_ms),
    KI(nmt_reset_communication),
    KU(enable_timeout_ms),
    KU(stop_timeout_ms),
    KU(tpdo_max_missed_cycles),
    KU(shutdown_cycles),
    KU(overrun_max_consecutive),
    KU(vision_udp_port),
    KS(vision_bind_address),
    KS(vision_sender_address),
    KU(vision_sender_port),
    KU(vision_stale_ms),
    KU(vision_timeout_ms),
    KD(gc_per_s),
    KI(feedforward),
    KI(hold_integral),
    KD(drift_observer_s),
    KI(joint_decoupling),
    KD(jd_cond_max),
    KD(tracking_pos_max_m),
    KD(tracking_psi_max_rad),
    KD(encoder_vision_max_m),
    KD(encoder_vision_max_rad),
    KD(start_pos_max_m),
    KD(start_psi_max_rad),
    KU(torque_saturation_max_cycles),
    KD(hold_after_end_s),
    KD(traj_fk_max_m),
    KD(traj_fk_max_rad),
    KD(traj_rest_max_rad_s),
    KU(status_period_cycles),
    KS(traj_path),
    KS(log_dir),
    KS(serial_device),
#define KR(name, f) {name, FW_KEY_F64, offsetof(struct fw_config, robot.f), 0}
    KR("robot_chaser_mass_kg", mass),
    KR("robot_chaser_inertia_kgm2", inertia),
    KR("robot_mount_x_m", mount[0]),
    KR("robot_mount_y_m", mount[1]),
#define KL(n, i)                                                                                        \
    KR("robot_link" #n "_length_m", link[i].length), KR("robot_link" #n "_mass_kg", link[i].mass),      \
        KR("robot_link" #n "_com_x_m", link[i].com[0]), KR("robot_link" #n "_com_y_m", link[i].com[1]), \
        KR("robot_link" #n "_inertia_kgm2", link[i].inertia)
    KL(1, 0),
    KL(2, 1),
    KL(3, 2),
};

#define JU(f) {#f, FW_KEY_U32, offsetof(struct fw_joint_config, f), 0}
#define JI(f) {#f, FW_KEY_I32, offsetof(struct fw_joint_config, f), 0}
#define JD(f) {#f, FW_KEY_F64, offsetof(struct fw_joint_config, f), 0}
#define JS(f) {#f, FW_KEY_STR, offsetof(struct fw_joint_config, f), sizeof(((struct fw_joint_config *)0)->f)}

static const struct fw_key joint_keys[] = {
    JU(node_id),
    JU(rpdo_cob_id),
    JU(tpdo_cob_id),
    JU(tpdo2_cob_id),
    JS(dcf),
    JU(device_type),
    JU(vendor_id),
    JU(product_code),
    JD(encoder_counts_per_rev),
    JD(encoder_offset_counts),
    JI(direction),
    JD(gear_ratio),
    JD(rated_torque_mNm),
    JD(velocity_lsb_rpm),
    JD(min_rad),
    JD(max_rad),
    JD(rate_max_rad_s),
    JD(rate_cmd_max_rad_s),
    JD(torque_max_Nm),
    JD(kp_Nm_per_rad),
    JD(ki_Nm_per_rad_s),
    JD(kd_Nm_s_per_rad),
    JD(integral_max_Nm),
    JD(track_max_rad),
    JD(accel_max_rad_s2),
};

static void errf(char *err, size_t cap, const char *fmt, ...)
{
    if (!err || cap == 0) return;
    va_list ap;
    va_start(ap, fmt);
    (void)vsnprintf(err, cap, fmt, ap);
    va_end(ap);
}

enum {
    N_GLOBAL = (int)(sizeof global_keys / sizeof global_keys[0]),
    N_JOINT = (int)(sizeof joint_keys / sizeof joint_keys[0]),
    N_KEYS = N_GLOBAL + FW_NJ * N_JOINT
};

/* Index of a full key name ("rate_hz", "joint2_min_rad") in 0..N_KEYS-1, or -1. */
static int key_index(const char *name)
{
    if (strncmp(name, "joint", 5) == 0 && name[5] >= '1' && name[5] <= '0' + FW_NJ && name[6] == '_') {
        for (int i = 0; i < N_JOINT; i++)
            if (strcmp(name + 7, joint_keys[i].name) == 0) return N_GLOBAL + (name[5] - '1') * N_JOINT + i;
        return -1;
    }
    for (int i = 0; i < N_GLOBAL; i++)
        if (strcmp(name, global_keys[i].name) == 0) return i;
    return -1;
}

/* The key at idx and the offset of the struct it belongs to within struct fw_config. */
static const struct fw_key *key_at(int idx, size_t *base)
{
    if (idx < N_GLOBAL) {
        *base = 0;
        return &global_keys[idx];
    }
    int j = (idx - N_GLOBAL) / N_JOINT;
    *base = offsetof(struct fw_config, joint) + (size_t)j * sizeof(struct fw_joint_config);
    return &joint_keys[(idx - N_GLOBAL) % N_JOINT];
}

int fw_config_key(size_t i, char *out, size_t cap)
{
    if (i >= (size_t)N_KEYS || cap == 0) return -1;
    int n = (int)i < N_GLOBAL ? snprintf(out, cap, "%s", global_keys[i].name)
                              : snprintf(out, cap, "joint%d_%s", (int)(i - N_GLOBAL) / N_JOINT + 1,
                                         joint_keys[(i - N_GLOBAL) % N_JOINT].name);
    return n >= 0 && (size_t)n < cap ? 0 : -1;
}

int fw_config_value(const struct fw_config *c, const char *key, char *out, size_t cap)
{
    int idx = key_index(key);
    if (idx < 0 || cap == 0) return -1;
    size_t base;
    const struct fw_key *k = key_at(idx, &base);
    return fw_key_format(k, (const char *)c + base, out, cap);
}

static int set_value(const struct fw_key *k, void *base, const char *val, char *err, size_t cap, int line,
                     const char *full)
{
    int r = fw_key_set(k, base, val);
    if (r == -2)
        errf(err, cap, "line %d: %s: value longer than %zu characters", line, full, k->size - 1);
    else if (r != 0)
        errf(err, cap, "line %d: %s: '%s' is not a valid %s", line, full, val, fw_key_kind_text(k->kind));
    return r == 0 ? 0 : -1;
}

static char *trim(char *s)
{
    while (*s == ' ' || *s == '\t')
        s++;
    size_t n = strlen(s);
    while (n > 0 && (s[n - 1] == ' ' || s[n - 1] == '\t' || s[n - 1] == '\r'))
        s[--n] = '\0';
    return s;
}

/* A '#' starts a comment at the start of a line or after a blank (and at the
 * start of a value, see fw_config_parse); inside a token it is an ordinary
 * character ("runs#1/traj.bin" stays whole). */
static void strip_comment(char *s)
{
    for (size_t i = 0; s[i]; i++)
        if (s[i] == '#' && (i == 0 || s[i - 1] == ' ' || s[i - 1] == '\t')) {
            s[i] = '\0';
            return;
        }
}

/* Name of joint n's key into a caller's buffer. */
#define JK(buf, n, suffix) (snprintf(buf, sizeof buf, "joint%d_%s", n, suffix), buf)

/* Well-formed UTF-8 (RFC 3629: no overlong forms, no surrogates, <= U+10FFFF). */
static int valid_utf8(const unsigned char *s)
{
    while (*s) {
        unsigned c = *s++;
        int n = c < 0x80 ? 0 : (c & 0xE0) == 0xC0 ? 1 : (c & 0xF0) == 0xE0 ? 2 : (c & 0xF8) == 0xF0 ? 3 : -1;
        if (n < 0 || (n == 1 && c < 0xC2) || (n == 3 && c > 0xF4)) return 0;
        unsigned cp = c & (0x3Fu >> n);
        for (int k = 0; k < n; k++, s++) {
            if ((*s & 0xC0) != 0x80) return 0;
            cp = (cp << 6) | (*s & 0x3Fu);
        }
        if ((n == 2 && (cp < 0x800 || (cp >= 0xD800 && cp <= 0xDFFF))) || (n == 3 && (cp < 0x10000 || cp > 0x10FFFF)))
            return 0;
    }
    return 1;
}

static int check(const struct fw_config *c, const int *line, char *err, size_t err_cap);

int fw_config_parse(struct fw_config *c, const char *text, char *err, size_t err_cap)
{
    char line[512];
    int set_on[N_KEYS]; /* line that set each key, 0: default */
    memset(set_on, 0, sizeof set_on);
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
        if (!valid_utf8((const unsigned char *)line)) {
            errf(err, err_cap, "line %d: not UTF-8 text", lineno);
            return -1;
        }
        strip_comment(line);
        char *s = trim(line);
        if (!*s) continue;
        char *eq = strchr(s, '=');
        if (!eq) {
            errf(err, err_cap, "line %d: expected 'key = value'", lineno);
            return -1;
        }
        *eq = '\0';
        char *key = trim(s), *val = trim(eq + 1);
        if (val[0] == '#') val[0] = '\0'; /* "key =# note": a comment at the start of the value */
        int idx = key_index(key);
        if (idx < 0) {
            errf(err, err_cap, "line %d: unknown key '%s'", lineno, key);
            return -1;
        }
        if (set_on[idx]) {
            errf(err, err_cap, "line %d: %s is already set on line %d", lineno, key, set_on[idx]);
            return -1;
        }
        set_on[idx] = lineno;
        size_t base;
        const struct fw_key *k = key_at(idx, &base);
        if (set_value(k, (char *)c + base, val, err, err_cap, lineno, key) != 0) return -1;
    }
    /* CiA 301 predefined connection set: a drive given a node id listens and
     * sends on 0x200 + id and 0x180 + id unless the file says otherwise. */
    for (int j = 0; j < FW_NJ; j++) {
        char k[40];
        struct fw_joint_config *jc = &c->joint[j];
        if (!set_on[key_index(JK(k, j + 1, "node_id"))]) continue;
        if (!set_on[key_index(JK(k, j + 1, "rpdo_cob_id"))]) jc->rpdo_cob_id = 0x200u + jc->node_id;
        if (!set_on[key_index(JK(k, j + 1, "tpdo_cob_id"))]) jc->tpdo_cob_id = 0x180u + jc->node_id;
        if (!set_on[key_index(JK(k, j + 1, "tpdo2_cob_id"))]) jc->tpdo2_cob_id = 0x280u + jc->node_id;
    }
    return check(c, set_on, err, err_cap);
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

/* A failed check names the key and, when the file set it, its line; a check
 * between two keys reports the later of their lines (the one that made the
 * pair inconsistent). */
struct ck {
    const int *line;
    char *err;
    size_t cap;
};

static int fail(const struct ck *ck, const char *k1, const char *k2, const char *fmt, ...)
{
    int l1 = 0, l2 = 0, i;
    if (ck->line && k1 && (i = key_index(k1)) >= 0) l1 = ck->line[i];
    if (ck->line && k2 && (i = key_index(k2)) >= 0) l2 = ck->line[i];
    int l = l1 > l2 ? l1 : l2;
    char msg[300];
    va_list ap;
    va_start(ap, fmt);
    (void)vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    if (l > 0)
        errf(ck->err, ck->cap, "line %d: %s", l, msg);
    else
        errf(ck->err, ck->cap, "%s", msg);
    return -1;
}

/* REQ(condition, key, other key or NULL, message...) */
#define REQ(cond, k1, k2, ...)                             \
    do {                                                   \
        if (!(cond)) return fail(ck, k1, k2, __VA_ARGS__); \
    } while (0)

/* A SocketCAN interface name the kernel accepts (dev_valid_name): 1..IFNAMSIZ-1
 * characters, no '/', ':' or blank, not "." or "..". */
static int valid_ifname(const char *s)
{
    size_t n = strlen(s);
    if (n == 0 || n >= IFNAMSIZ || !strcmp(s, ".") || !strcmp(s, "..")) return 0;
    for (size_t i = 0; i < n; i++)
        if (s[i] == '/' || s[i] == ':' || s[i] == ' ' || s[i] == '\t' || (unsigned char)s[i] < 0x20) return 0;
    return 1;
}

static int valid_ipv4(const char *s)
{
    struct in_addr a;
    return inet_pton(AF_INET, s, &a) == 1;
}

static int check_globals(const struct fw_config *c, const struct ck *ck)
{
    const double pi = 3.14159265358979323846;
    REQ(c->rate_hz >= 50 && c->rate_hz <= 512, "rate_hz", NULL,
        "rate_hz = %u: must be 50..512 (CAN bus load < 50 %%, docs/can.md section 8)", c->rate_hz);
    REQ(c->time_dilation >= 1.0 && c->time_dilation <= 1000.0, "time_dilation", NULL, "time_dilation must be 1..1000");
    REQ(c->lockstep == 0 || c->lockstep == 1, "lockstep", NULL,
        "lockstep must be 0 (the board's clock) or 1 (simulator-released ticks, virtual CAN only)");
    REQ(c->sched_fifo_priority >= 0 && c->sched_fifo_priority <= 99, "sched_fifo_priority", NULL,
        "sched_fifo_priority must be 0..99");
    REQ(c->can_interface[0] != '\0', "can_interface", NULL, "can_interface must not be empty");
    REQ(valid_ifname(c->can_interface), "can_interface", NULL,
        "can_interface '%s' is not an interface name (1..%d characters, no '/', ':' or blank)", c->can_interface,
        IFNAMSIZ - 1);
    REQ(c->master_node_id >= 1 && c->master_node_id <= 127, "master_node_id", NULL, "master_node_id must be 1..127");
    REQ(c->sync_cob_id >= 1 && c->sync_cob_id <= 0x7FF, "sync_cob_id", NULL, "sync_cob_id must be 0x001..0x7FF");
    REQ(c->sync_counter_overflow == 0 || (c->sync_counter_overflow >= 2 && c->sync_counter_overflow <= 240),
        "sync_counter_overflow", NULL, "sync_counter_overflow must be 0 (no counter) or 2..240 (CiA 301)");
    REQ(c->master_heartbeat_ms >= 10 && c->master_heartbeat_ms <= 10000, "master_heartbeat_ms", NULL,
        "master_heartbeat_ms must be 10..10000");
    REQ(c->heartbeat_timeout_ms >= 20 && c->heartbeat_timeout_ms <= 10000, "heartbeat_timeout_ms", NULL,
        "heartbeat_timeout_ms must be 20..10000");
    REQ(c->boot_timeout_ms >= 100 && c->boot_timeout_ms <= 60000, "boot_timeout_ms", NULL,
        "boot_timeout_ms must be 100..60000");
    REQ(c->nmt_reset_communication == 0 || c->nmt_reset_communication == 1, "nmt_reset_communication", NULL,
        "nmt_reset_communication must be 0 or 1");
    REQ(c->enable_timeout_ms >= 10 && c->enable_timeout_ms <= 10000, "enable_timeout_ms", NULL,
        "enable_timeout_ms must be 10..10000");
    REQ(c->stop_timeout_ms >= 10 && c->stop_timeout_ms <= 10000, "stop_timeout_ms", NULL,
        "stop_timeout_ms must be 10..10000");
    REQ(c->tpdo_max_missed_cycles >= 1 && c->tpdo_max_missed_cycles <= 100, "tpdo_max_missed_cycles", NULL,
        "tpdo_max_missed_cycles must be 1..100");
    REQ(c->shutdown_cycles >= 1 && c->shutdown_cycles <= 5000, "shutdown_cycles", NULL,
        "shutdown_cycles must be 1..5000");
    REQ(c->overrun_max_consecutive >= 1 && c->overrun_max_consecutive <= 1000, "overrun_max_consecutive", NULL,
        "overrun_max_consecutive must be 1..1000");
    REQ(c->vision_udp_port >= 1 && c->vision_udp_port <= 65535, "vision_udp_port", NULL,
        "vision_udp_port must be 1..65535");
    REQ(valid_ipv4(c->vision_bind_address), "vision_bind_address", NULL,
        "vision_bind_address '%s' is not an IPv4 address (a.b.c.d)", c->vision_bind_address);
    REQ(valid_ipv4(c->vision_sender_address), "vision_sender_address", NULL,
        "vision_sender_address '%s' is not an IPv4 address (a.b.c.d; 0.0.0.0 = any sender)", c->vision_sender_address);
    REQ(c->vision_sender_port <= 65535, "vision_sender_port", NULL, "vision_sender_port must be 0 (any)..65535");
    REQ(c->vision_stale_ms >= 1 && c->vision_stale_ms < c->vision_timeout_ms, "vision_stale_ms", "vision_timeout_ms",
        "vision_stale_ms must be >= 1 and < vision_timeout_ms");
    REQ(c->vision_timeout_ms <= 2000, "vision_timeout_ms", NULL,
        "vision_timeout_ms must be <= 2000 (propagation beyond is not trusted)");
    REQ(c->gc_per_s > 0.0 && c->gc_per_s <= 50.0, "gc_per_s", NULL, "gc_per_s must be in (0, 50]");
    REQ(c->feedforward == 0 || c->feedforward == 1, "feedforward", NULL, "feedforward must be 0 or 1");
    REQ(c->hold_integral == 0 || c->hold_integral == 1, "hold_integral", NULL, "hold_integral must be 0 or 1");
    REQ(c->joint_decoupling == 0 || c->joint_decoupling == 1, "joint_decoupling", NULL,
        "joint_decoupling must be 0 or 1");
    REQ(c->drift_observer_s == 0.0 || (c->drift_observer_s >= 0.1 && c->drift_observer_s <= 60.0), "drift_observer_s",
        NULL, "drift_observer_s must be 0 (off) or 0.1..60 s");
    REQ(c->jd_cond_max >= 2.0 && c->jd_cond_max <= 1e6, "jd_cond_max", NULL, "jd_cond_max must be 2..1e6");
    REQ(c->tracking_pos_max_m > 0.0 && c->tracking_pos_max_m <= 1.0, "tracking_pos_max_m", NULL,
        "tracking_pos_max_m must be in (0, 1]");
    REQ(c->tracking_psi_max_rad > 0.0 && c->tracking_psi_max_rad <= pi, "tracking_psi_max_rad", NULL,
        "tracking_psi_max_rad must be in (0, pi]");
    REQ(c->encoder_vision_max_m > 0.0 && c->encoder_vision_max_m <= c->tracking_pos_max_m, "encoder_vision_max_m",
        "tracking_pos_max_m", "encoder_vision_max_m must be in (0, tracking_pos_max_m]");
    REQ(c->encoder_vision_max_rad > 0.0 && c->encoder_vision_max_rad <= c->tracking_psi_max_rad,
        "encoder_vision_max_rad", "tracking_psi_max_rad",
        "encoder_vision_max_rad must be in (0, tracking_psi_max_rad]");
    REQ(c->start_pos_max_m > 0.0 && c->start_pos_max_m <= c->tracking_pos_max_m, "start_pos_max_m",
        "tracking_pos_max_m", "start_pos_max_m must be in (0, tracking_pos_max_m]");
    REQ(c->start_psi_max_rad > 0.0 && c->start_psi_max_rad <= c->tracking_psi_max_rad, "start_psi_max_rad",
        "tracking_psi_max_rad", "start_psi_max_rad must be in (0, tracking_psi_max_rad]");
    REQ(c->torque_saturation_max_cycles >= 1 && c->torque_saturation_max_cycles <= 100000,
        "torque_saturation_max_cycles", NULL, "torque_saturation_max_cycles must be 1..100000");
    REQ(c->hold_after_end_s >= 0.0 && c->hold_after_end_s <= 60.0, "hold_after_end_s", NULL,
        "hold_after_end_s must be 0..60");
    REQ(c->traj_fk_max_m > 0.0 && c->traj_fk_max_m <= c->start_pos_max_m, "traj_fk_max_m", "start_pos_max_m",
        "traj_fk_max_m must be in (0, start_pos_max_m]");
    REQ(c->traj_fk_max_rad > 0.0 && c->traj_fk_max_rad <= c->start_psi_max_rad, "traj_fk_max_rad", "start_psi_max_rad",
        "traj_fk_max_rad must be in (0, start_psi_max_rad]");
    REQ(c->traj_rest_max_rad_s > 0.0 && c->traj_rest_max_rad_s <= 1.0, "traj_rest_max_rad_s", NULL,
        "traj_rest_max_rad_s must be in (0, 1]");
    REQ(c->status_period_cycles >= 1 && c->status_period_cycles <= 1000, "status_period_cycles", NULL,
        "status_period_cycles must be 1..1000");
    REQ(c->traj_path[0] != '\0', "traj_path", NULL, "traj_path must not be empty");
    REQ(c->log_dir[0] != '\0', "log_dir", NULL, "log_dir must not be empty");
    return 0;
}

static int check_joint(const struct fw_config *c, int j, const struct ck *ck)
{
    const double pi = 3.14159265358979323846;
    const struct fw_joint_config *jc = &c->joint[j];
    int n = j + 1;
    char a[48], b[48];
    REQ(jc->node_id >= 1 && jc->node_id <= 127, JK(a, n, "node_id"), NULL, "joint%d_node_id must be 1..127", n);
    REQ(jc->node_id != c->master_node_id, JK(a, n, "node_id"), "master_node_id",
        "joint%d_node_id equals master_node_id", n);
    for (int k = 0; k < j; k++)
        REQ(c->joint[k].node_id != jc->node_id, JK(a, n, "node_id"), JK(b, k + 1, "node_id"),
            "joint%d_node_id is not unique", n);
    REQ(jc->rpdo_cob_id >= 0x181 && jc->rpdo_cob_id <= 0x57F, JK(a, n, "rpdo_cob_id"), NULL,
        "joint%d_rpdo_cob_id must be 0x181..0x57F", n);
    REQ(jc->tpdo_cob_id >= 0x181 && jc->tpdo_cob_id <= 0x57F, JK(a, n, "tpdo_cob_id"), NULL,
        "joint%d_tpdo_cob_id must be 0x181..0x57F", n);
    REQ(jc->tpdo2_cob_id >= 0x181 && jc->tpdo2_cob_id <= 0x57F, JK(a, n, "tpdo2_cob_id"), NULL,
        "joint%d_tpdo2_cob_id must be 0x181..0x57F", n);
    REQ(jc->encoder_counts_per_rev >= 256.0 && jc->encoder_counts_per_rev <= 1073741824.0 &&
            jc->encoder_counts_per_rev == floor(jc->encoder_counts_per_rev),
        JK(a, n, "encoder_counts_per_rev"), NULL, "joint%d_encoder_counts_per_rev must be an integer in 256..2^30", n);
    REQ(fabs(jc->encoder_offset_counts) < 2147483647.0, JK(a, n, "encoder_offset_counts"), NULL,
        "joint%d_encoder_offset_counts out of INTEGER32 range", n);
    REQ(jc->direction == 1 || jc->direction == -1, JK(a, n, "direction"), NULL, "joint%d_direction must be 1 or -1", n);
    REQ(jc->gear_ratio >= 1.0 && jc->gear_ratio <= 10000.0, JK(a, n, "gear_ratio"), NULL,
        "joint%d_gear_ratio must be 1..10000", n);
    REQ(jc->rated_torque_mNm > 0.0 && jc->rated_torque_mNm <= 100000.0, JK(a, n, "rated_torque_mNm"), NULL,
        "joint%d_rated_torque_mNm must be in (0, 100000]", n);
    REQ(jc->velocity_lsb_rpm > 0.0 && jc->velocity_lsb_rpm <= 100.0, JK(a, n, "velocity_lsb_rpm"), NULL,
        "joint%d_velocity_lsb_rpm must be in (0, 100]", n);
    REQ(jc->min_rad < jc->max_rad && jc->min_rad >= -pi && jc->max_rad <= pi, JK(a, n, "min_rad"), JK(b, n, "max_rad"),
        "joint%d: need -pi <= min_rad < max_rad <= pi", n);
    REQ(jc->rate_max_rad_s > 0.0 && jc->rate_max_rad_s <= 10.0, JK(a, n, "rate_max_rad_s"), NULL,
        "joint%d_rate_max_rad_s must be in (0, 10]", n);
    REQ(jc->rate_cmd_max_rad_s > 0.0 && jc->rate_cmd_max_rad_s <= jc->rate_max_rad_s, JK(a, n, "rate_cmd_max_rad_s"),
        JK(b, n, "rate_max_rad_s"), "joint%d_rate_cmd_max_rad_s must be in (0, rate_max_rad_s]", n);
    /* The 16-bit velocity object must represent twice the rate limit (docs/can.md, section 5). */
    double lsb_rad_s = jc->velocity_lsb_rpm * 2.0 * pi / 60.0 / jc->gear_ratio;
    REQ(2.0 * jc->rate_max_rad_s / lsb_rad_s <= 2147483647.0, JK(a, n, "velocity_lsb_rpm"), JK(b, n, "rate_max_rad_s"),
        "joint%d: velocity_lsb_rpm too small: 2 x rate_max_rad_s does not fit the 32-bit velocity 0x606C", n);
    REQ(lsb_rad_s <= jc->rate_max_rad_s / 50.0, JK(a, n, "velocity_lsb_rpm"), JK(b, n, "rate_max_rad_s"),
        "joint%d: velocity_lsb_rpm too coarse: resolution worse than rate_max_rad_s / 50", n);
    REQ(jc->torque_max_Nm > 0.0, JK(a, n, "torque_max_Nm"), NULL, "joint%d_torque_max_Nm must be > 0", n);
    double pm = 1000.0 * jc->torque_max_Nm / (jc->gear_ratio * jc->rated_torque_mNm / 1000.0);
    REQ(pm <= 32767.0, JK(a, n, "torque_max_Nm"), JK(b, n, "rated_torque_mNm"),
        "joint%d_torque_max_Nm exceeds the INTEGER16 target torque range (%.0f per mille)", n, pm);
    REQ(jc->kp_Nm_per_rad > 0.0, JK(a, n, "kp_Nm_per_rad"), NULL, "joint%d_kp_Nm_per_rad must be > 0", n);
    REQ(jc->ki_Nm_per_rad_s >= 0.0, JK(a, n, "ki_Nm_per_rad_s"), NULL, "joint%d: PID gains must be >= 0", n);
    REQ(jc->kd_Nm_s_per_rad >= 0.0, JK(a, n, "kd_Nm_s_per_rad"), NULL, "joint%d: PID gains must be >= 0", n);
    REQ(jc->integral_max_Nm >= 0.0 && jc->integral_max_Nm <= jc->torque_max_Nm, JK(a, n, "integral_max_Nm"),
        JK(b, n, "torque_max_Nm"), "joint%d_integral_max_Nm must be in [0, torque_max_Nm]", n);
    REQ(jc->track_max_rad > 0.0 && jc->track_max_rad <= 1.0, JK(a, n, "track_max_rad"), NULL,
        "joint%d_track_max_rad must be in (0, 1]", n);
    REQ(jc->accel_max_rad_s2 > 0.0 && jc->accel_max_rad_s2 <= 1000.0, JK(a, n, "accel_max_rad_s2"), NULL,
        "joint%d_accel_max_rad_s2 must be in (0, 1000]", n);
    return 0;
}

static int check_robot(const struct fw_config *c, const struct ck *ck)
{
    const ffd_params *r = &c->robot;
    char a[48];
    REQ(r->mass > 0.0 && r->mass <= 1000.0, "robot_chaser_mass_kg", NULL,
        "robot_chaser_mass_kg must be in (0, 1000] (> 1000 is implausible)");
    REQ(r->inertia > 0.0 && r->inertia <= 1000.0, "robot_chaser_inertia_kgm2", NULL,
        "robot_chaser_inertia_kgm2 must be in (0, 1000] (> 1000 is implausible)");
    REQ(fabs(r->mount[0]) <= 2.0, "robot_mount_x_m", NULL, "robot_mount_x_m must be within 2 m");
    REQ(fabs(r->mount[1]) <= 2.0, "robot_mount_y_m", NULL, "robot_mount_y_m must be within 2 m");
#define LK(i, s) (snprintf(a, sizeof a, "robot_link%d_%s", i + 1, s), a)
    for (int i = 0; i < FW_NJ; i++) {
        const ffd_link *l = &r->link[i];
        REQ(l->length > 0.0 && l->length <= 2.0, LK(i, "length_m"), NULL, "robot_link%d_length_m must be in (0, 2]",
            i + 1);
        REQ(l->mass > 0.0 && l->mass <= 100.0, LK(i, "mass_kg"), NULL, "robot_link%d_mass_kg must be in (0, 100]",
            i + 1);
        REQ(l->inertia > 0.0 && l->inertia <= 100.0, LK(i, "inertia_kgm2"), NULL,
            "robot_link%d_inertia_kgm2 must be in (0, 100]", i + 1);
        REQ(fabs(l->com[0]) <= l->length, LK(i, "com_x_m"), NULL,
            "robot_link%d_com_x_m must lie within one link length", i + 1);
        REQ(fabs(l->com[1]) <= l->length, LK(i, "com_y_m"), NULL,
            "robot_link%d_com_y_m must lie within one link length", i + 1);
    }
#undef LK
    REQ(ffd_params_check(r) == FFD_OK, NULL, NULL, "robot_*: masses, inertias and lengths must be finite and > 0");
    return 0;
}

/* Every COB-id the firmware sends or receives is distinct, and none is a heartbeat (0x700 + node). */
static int check_cob_ids(const struct fw_config *c, const struct ck *ck)
{
    uint32_t ids[2 + 4 * FW_NJ];
    char names[2 + 4 * FW_NJ][40];
    int nids = 0;
    ids[nids] = c->sync_cob_id;
    snprintf(names[nids++], sizeof names[0], "sync_cob_id");
    ids[nids] = 0x700u + c->master_node_id;
    snprintf(names[nids++], sizeof names[0], "master_node_id");
    for (int j = 0; j < FW_NJ; j++) {
        const struct fw_joint_config *jc = &c->joint[j];
        ids[nids] = jc->rpdo_cob_id;
        snprintf(names[nids++], sizeof names[0], "joint%d_rpdo_cob_id", j + 1);
        ids[nids] = jc->tpdo_cob_id;
        snprintf(names[nids++], sizeof names[0], "joint%d_tpdo_cob_id", j + 1);
        ids[nids] = jc->tpdo2_cob_id;
        snprintf(names[nids++], sizeof names[0], "joint%d_tpdo2_cob_id", j + 1);
        ids[nids] = 0x080u + jc->node_id; /* EMCY */
        snprintf(names[nids++], sizeof names[0], "joint%d_node_id", j + 1);
    }
    char hb[40];
    for (int a = 0; a < nids; a++)
        for (int b = 0; b < a; b++)
            REQ(ids[a] != ids[b], names[a], names[b], "COB-id 0x%03X is used twice", ids[a]);
    for (int a = 0; a < nids; a++)
        for (int j = 0; j < FW_NJ; j++)
            REQ(ids[a] != 0x700u + c->joint[j].node_id, names[a], JK(hb, j + 1, "node_id"),
                "COB-id 0x%03X collides with a heartbeat", ids[a]);
    return 0;
}

static int check(const struct fw_config *c, const int *line, char *err, size_t err_cap)
{
    const struct ck ck = {line, err, err_cap};
    if (check_globals(c, &ck) != 0) return -1;
    for (int j = 0; j < FW_NJ; j++)
        if (check_joint(c, j, &ck) != 0) return -1;
    if (check_robot(c, &ck) != 0) return -1;
    return check_cob_ids(c, &ck);
}

int fw_config_check(const struct fw_config *c, char *err, size_t err_cap)
{
    return check(c, NULL, err, err_cap);
}

void fw_config_traj_limits(const struct fw_config *c, traj_limits *out)
{
    memset(out, 0, sizeof *out);
    for (int j = 0; j < FW_NJ; j++) {
        out->joint_min[j] = c->joint[j].min_rad;
        out->joint_max[j] = c->joint[j].max_rad;
        out->joint_rate_max[j] = c->joint[j].rate_max_rad_s;
        out->joint_accel_max[j] = c->joint[j].accel_max_rad_s2;
    }
    out->fk_max_m = c->traj_fk_max_m;
    out->fk_max_rad = c->traj_fk_max_rad;
    out->rest_max_rad_s = c->traj_rest_max_rad_s;
    out->robot = c->robot;
}
