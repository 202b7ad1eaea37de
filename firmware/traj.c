/* traj.c - stored trajectory image: SHA-256, little-endian encoding, validation and file loading (see traj.h). */
#include "traj.h"

#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <string.h>

/* ---- SHA-256, FIPS 180-4 ---- */

static const uint32_t sha256_k[64] = {
    0x428a2f98u, 0x71374491u, 0xb5c0fbcfu, 0xe9b5dba5u, 0x3956c25bu, 0x59f111f1u, 0x923f82a4u, 0xab1c5ed5u,
    0xd807aa98u, 0x12835b01u, 0x243185beu, 0x550c7dc3u, 0x72be5d74u, 0x80deb1feu, 0x9bdc06a7u, 0xc19bf174u,
    0xe49b69c1u, 0xefbe4786u, 0x0fc19dc6u, 0x240ca1ccu, 0x2de92c6fu, 0x4a7484aau, 0x5cb0a9dcu, 0x76f988dau,
    0x983e5152u, 0xa831c66du, 0xb00327c8u, 0xbf597fc7u, 0xc6e00bf3u, 0xd5a79147u, 0x06ca6351u, 0x14292967u,
    0x27b70a85u, 0x2e1b2138u, 0x4d2c6dfcu, 0x53380d13u, 0x650a7354u, 0x766a0abbu, 0x81c2c92eu, 0x92722c85u,
    0xa2bfe8a1u, 0xa81a664bu, 0xc24b8b70u, 0xc76c51a3u, 0xd192e819u, 0xd6990624u, 0xf40e3585u, 0x106aa070u,
    0x19a4c116u, 0x1e376c08u, 0x2748774cu, 0x34b0bcb5u, 0x391c0cb3u, 0x4ed8aa4au, 0x5b9cca4fu, 0x682e6ff3u,
    0x748f82eeu, 0x78a5636fu, 0x84c87814u, 0x8cc70208u, 0x90befffau, 0xa4506cebu, 0xbef9a3f7u, 0xc67178f2u};

static uint32_t rotr32(uint32_t x, unsigned n)
{
    return (x >> n) | (x << (32u - n));
}

static void sha256_block(uint32_t st[8], const uint8_t b[64])
{
    uint32_t w[64];
    for (int i = 0; i < 16; i++)
        w[i] = ((uint32_t)b[4 * i] << 24) | ((uint32_t)b[4 * i + 1] << 16) | ((uint32_t)b[4 * i + 2] << 8) |
               (uint32_t)b[4 * i + 3];
    for (int i = 16; i < 64; i++) {
        uint32_t s0 = rotr32(w[i - 15], 7) ^ rotr32(w[i - 15], 18) ^ (w[i - 15] >> 3);
        uint32_t s1 = rotr32(w[i - 2], 17) ^ rotr32(w[i - 2], 19) ^ (w[i - 2] >> 10);
        w[i] = w[i - 16] + s0 + w[i - 7] + s1;
    }
    uint32_t a = st[0], bb = st[1], c = st[2], d = st[3], e = st[4], f = st[5], g = st[6], h = st[7];
    for (int i = 0; i < 64; i++) {
        uint32_t S1 = rotr32(e, 6) ^ rotr32(e, 11) ^ rotr32(e, 25);
        uint32_t ch = (e & f) ^ (~e & g);
        uint32_t t1 = h + S1 + ch + sha256_k[i] + w[i];
        uint32_t S0 = rotr32(a, 2) ^ rotr32(a, 13) ^ rotr32(a, 22);
        uint32_t mj = (a & bb) ^ (a & c) ^ (bb & c);
        uint32_t t2 = S0 + mj;
        h = g;
        g = f;
        f = e;
        e = d + t1;
        d = c;
        c = bb;
        bb = a;
        a = t1 + t2;
    }
    st[0] += a;
    st[1] += bb;
    st[2] += c;
    st[3] += d;
    st[4] += e;
    st[5] += f;
    st[6] += g;
    st[7] += h;
}

void traj_sha256_init(traj_sha256_ctx *c)
{
    static const uint32_t iv[8] = {0x6a09e667u, 0xbb67ae85u, 0x3c6ef372u, 0xa54ff53au,
                                   0x510e527fu, 0x9b05688cu, 0x1f83d9abu, 0x5be0cd19u};
    memcpy(c->state, iv, sizeof iv);
    c->total_bytes = 0;
    c->block_len = 0;
}

void traj_sha256_update(traj_sha256_ctx *c, const uint8_t *data, size_t len)
{
    c->total_bytes += len;
    while (len > 0) {
        if (c->block_len == 0 && len >= 64) {
            sha256_block(c->state, data);
            data += 64;
            len -= 64;
            continue;
        }
        size_t n = 64u - c->block_len;
        if (n > len) n = len;
        memcpy(c->block + c->block_len, data, n);
        c->block_len += (uint32_t)n;
        data += n;
        len -= n;
        if (c->block_len == 64) {
            sha256_block(c->state, c->block);
            c->block_len = 0;
        }
    }
}

void traj_sha256_final(traj_sha256_ctx *c, uint8_t out[32])
{
    uint64_t bits = c->total_bytes * 8u;
    c->block[c->block_len++] = 0x80;
    if (c->block_len > 56) {
        memset(c->block + c->block_len, 0, 64u - c->block_len);
        sha256_block(c->state, c->block);
        c->block_len = 0;
    }
    memset(c->block + c->block_len, 0, 56u - c->block_len);
    for (int i = 0; i < 8; i++)
        c->block[56 + i] = (uint8_t)(bits >> (56 - 8 * i));
    sha256_block(c->state, c->block);
    for (int i = 0; i < 8; i++) {
        out[4 * i] = (uint8_t)(c->state[i] >> 24);
        out[4 * i + 1] = (uint8_t)(c->state[i] >> 16);
        out[4 * i + 2] = (uint8_t)(c->state[i] >> 8);
        out[4 * i + 3] = (uint8_t)c->state[i];
    }
}

void traj_sha256(const uint8_t *data, size_t len, uint8_t out[32])
{
    traj_sha256_ctx c;
    traj_sha256_init(&c);
    traj_sha256_update(&c, data, len);
    traj_sha256_final(&c, out);
}

/* ---- little-endian helpers ---- */

static uint16_t get_u16(const uint8_t *p)
{
    return (uint16_t)(p[0] | (p[1] << 8));
}
static uint32_t get_u32(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}
static void put_u16(uint8_t *p, uint16_t v)
{
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
}
static void put_u32(uint8_t *p, uint32_t v)
{
    for (int i = 0; i < 4; i++)
        p[i] = (uint8_t)(v >> (8 * i));
}
static double get_f64(const uint8_t *p)
{
    double d;
#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__
    memcpy(&d, p, sizeof d); /* the image is little-endian like the host: one load */
#else
    uint64_t u = 0;
    for (int i = 0; i < 8; i++)
        u |= (uint64_t)p[i] << (8 * i);
    memcpy(&d, &u, sizeof d);
#endif
    return d;
}
static void put_f64(uint8_t *p, double d)
{
    uint64_t u;
    memcpy(&u, &d, sizeof u);
    for (int i = 0; i < 8; i++)
        p[i] = (uint8_t)(u >> (8 * i));
}

/* ---- image ---- */

static const uint8_t traj_magic[4] = {'O', 'V', 'F', 'T'};

size_t traj_image_size(uint32_t count)
{
    if (count < 2 || count > (uint32_t)TRAJ_MAX_SAMPLES) return 0;
    return (size_t)TRAJ_HEADER_BYTES + (size_t)TRAJ_SAMPLE_BYTES * count;
}

/* Hash = SHA-256(header bytes 0..31 || samples). */
static void image_hash(const uint8_t *buf, size_t len, uint8_t out[32])
{
    traj_sha256_ctx c;
    traj_sha256_init(&c);
    traj_sha256_update(&c, buf, 32);
    traj_sha256_update(&c, buf + TRAJ_HEADER_BYTES, len - TRAJ_HEADER_BYTES);
    traj_sha256_final(&c, out);
}

traj_status traj_encode(uint32_t rate_hz, uint32_t count, const double *samples, uint8_t *out, size_t out_cap,
                        size_t *out_len)
{
    if (!samples || !out || !out_len) return TRAJ_E_ARG;
    *out_len = 0;
    if (rate_hz == 0 || rate_hz > (uint32_t)TRAJ_MAX_RATE_HZ) return TRAJ_E_RATE;
    size_t n = traj_image_size(count);
    if (n == 0) return TRAJ_E_COUNT;
    if (n > out_cap) return TRAJ_E_TOO_BIG;
    memset(out, 0, TRAJ_HEADER_BYTES);
    memcpy(out, traj_magic, 4);
    put_u16(out + 4, TRAJ_VERSION);
    put_u16(out + 6, TRAJ_HEADER_BYTES);
    put_u32(out + 8, rate_hz);
    put_u32(out + 12, count);
    put_u16(out + 16, TRAJ_COLUMNS);
    put_u16(out + 18, TRAJ_SAMPLE_BYTES);
    for (size_t i = 0; i < (size_t)count * TRAJ_COLUMNS; i++)
        put_f64(out + TRAJ_HEADER_BYTES + 8 * i, samples[i]);
    image_hash(out, n, out + 32);
    *out_len = n;
    return TRAJ_OK;
}

traj_status traj_parse_header(const uint8_t *buf, size_t len, uint32_t expected_rate_hz, traj_header *h)
{
    if (!buf || !h) return TRAJ_E_ARG;
    if (len < (size_t)TRAJ_HEADER_BYTES) return TRAJ_E_SHORT;
    if (memcmp(buf, traj_magic, 4) != 0) return TRAJ_E_MAGIC;
    if (get_u16(buf + 4) != TRAJ_VERSION) return TRAJ_E_VERSION;
    if (get_u16(buf + 6) != TRAJ_HEADER_BYTES || get_u16(buf + 16) != TRAJ_COLUMNS ||
        get_u16(buf + 18) != TRAJ_SAMPLE_BYTES)
        return TRAJ_E_HEADER;
    for (int i = 20; i < 32; i++)
        if (buf[i] != 0) return TRAJ_E_HEADER;
    uint32_t rate = get_u32(buf + 8), count = get_u32(buf + 12);
    if (rate == 0 || rate > (uint32_t)TRAJ_MAX_RATE_HZ) return TRAJ_E_RATE;
    if (expected_rate_hz != 0 && rate != expected_rate_hz) return TRAJ_E_RATE;
    if (traj_image_size(count) == 0) return TRAJ_E_COUNT;
    h->rate_hz = rate;
    h->count = count;
    memcpy(h->hash, buf + 32, 32);
    return TRAJ_OK;
}

traj_status traj_validate(const uint8_t *buf, size_t len, uint32_t expected_rate_hz, traj_header *h)
{
    traj_header hh;
    traj_status s = traj_parse_header(buf, len, expected_rate_hz, &hh);
    if (s != TRAJ_OK) return s;
    if (len != traj_image_size(hh.count)) return TRAJ_E_SIZE;
    uint8_t hash[32];
    image_hash(buf, len, hash);
    if (memcmp(hash, hh.hash, 32) != 0) return TRAJ_E_HASH;
    const uint8_t *p = buf + TRAJ_HEADER_BYTES;
    for (size_t i = 0; i < (size_t)hh.count * TRAJ_COLUMNS; i++)
        if (!isfinite(get_f64(p + 8 * i))) return TRAJ_E_NONFINITE;
    for (uint32_t i = 0; i < hh.count; i++) {
        double t = get_f64(p + (size_t)TRAJ_SAMPLE_BYTES * i);
        double t_nominal = (double)i / (double)hh.rate_hz;
        if (fabs(t - t_nominal) > (double)TRAJ_TIME_TOL_NS * 1e-9) return TRAJ_E_TIME;
    }
    if (h) *h = hh;
    return TRAJ_OK;
}

void traj_sample(const uint8_t *image, uint32_t i, double out[10])
{
    const uint8_t *p = image + TRAJ_HEADER_BYTES + (size_t)TRAJ_SAMPLE_BYTES * i;
    for (int c = 0; c < TRAJ_COLUMNS; c++)
        out[c] = get_f64(p + 8 * c);
}

double traj_value(const uint8_t *image, uint32_t i, int col)
{
    return get_f64(image + TRAJ_HEADER_BYTES + (size_t)TRAJ_SAMPLE_BYTES * i + 8 * (size_t)col);
}

traj_status traj_load_file(const char *path, uint8_t *buf, size_t cap, size_t *len, uint32_t expected_rate_hz,
                           traj_header *h)
{
    if (!path || !buf || !len) return TRAJ_E_ARG;
    *len = 0;
    FILE *f = fopen(path, "rb");
    if (!f) return TRAJ_E_IO;
    size_t n = fread(buf, 1, cap, f);
    if (ferror(f)) {
        int saved = errno;
        (void)fclose(f);
        errno = saved;
        return TRAJ_E_IO;
    }
    /* One more byte means the file is larger than the buffer. */
    int more = (n == cap) && fgetc(f) != EOF;
    if (fclose(f) != 0) return TRAJ_E_IO;
    if (more) return TRAJ_E_TOO_BIG;
    traj_status s = traj_validate(buf, n, expected_rate_hz, h);
    if (s == TRAJ_OK) *len = n;
    return s;
}

uint64_t traj_id(const uint8_t hash[32])
{
    uint64_t id = 0;
    for (int i = 0; i < 8; i++)
        id |= (uint64_t)hash[i] << (8 * i);
    return id;
}

void traj_hash_hex(const uint8_t hash[32], char out[65])
{
    static const char hex[] = "0123456789abcdef";
    for (int i = 0; i < 32; i++) {
        out[2 * i] = hex[hash[i] >> 4];
        out[2 * i + 1] = hex[hash[i] & 15];
    }
    out[64] = '\0';
}

const char *traj_status_str(traj_status s)
{
    switch (s) {
    case TRAJ_OK:
        return "ok";
    case TRAJ_E_SHORT:
        return "shorter than the 64-byte header";
    case TRAJ_E_MAGIC:
        return "bad magic (not an OVFT trajectory)";
    case TRAJ_E_VERSION:
        return "unsupported trajectory format version";
    case TRAJ_E_HEADER:
        return "bad header layout (header size, columns, sample size or reserved bytes)";
    case TRAJ_E_RATE:
        return "sample rate out of range or not the firmware's control rate";
    case TRAJ_E_COUNT:
        return "sample count out of range (2..60000)";
    case TRAJ_E_SIZE:
        return "length does not match header + count * 80 bytes";
    case TRAJ_E_HASH:
        return "SHA-256 mismatch";
    case TRAJ_E_NONFINITE:
        return "non-finite value in a sample";
    case TRAJ_E_TIME:
        return "time column is not uniform i / rate_hz from 0";
    case TRAJ_E_IO:
        return "file could not be read";
    case TRAJ_E_TOO_BIG:
        return "image larger than the buffer (max 4800064 bytes)";
    case TRAJ_E_ARG:
        return "bad argument";
    case TRAJ_E_JOINT_RANGE:
        return "joint outside its configured range";
    case TRAJ_E_JOINT_RATE:
        return "joint rate above its limit";
    case TRAJ_E_JOINT_ACCEL:
        return "joint acceleration above its limit";
    case TRAJ_E_JUMP:
        return "pose jumps faster than the joint rate limits allow";
    case TRAJ_E_KINEMATICS:
        return "gripper reference inconsistent with the kinematics of the joints";
    case TRAJ_E_NOT_AT_REST:
        return "first sample not at rest";
    }
    return "unknown trajectory status";
}

const char *traj_column_name(int col)
{
#define TRAJ_COL_NAME_(NAME, name) #name,
    static const char *const names[TRAJ_COLUMNS] = {TRAJ_COLUMN_LIST(TRAJ_COL_NAME_)};
    return col >= 0 && col < TRAJ_COLUMNS ? names[col] : "";
}
_Static_assert(TRAJ_SAMPLE_BYTES == 8 * TRAJ_COLUMNS, "one double per declared column");
static traj_status refuse(traj_refusal *why, traj_status st, uint32_t i, int col, double value, double limit)
{
    why->status = st;
    why->sample = i;
    why->column = col;
    why->value = value;
    why->limit = limit;
    return st;
}

/* Joint range, rate and acceleration of sample i (rates over the step into i). */
static traj_status check_joints(const uint8_t *img, uint32_t i, double rate, const traj_limits *lim, traj_refusal *why)
{
    for (int j = 0; j < 3; j++) {
        int col = TRAJ_COL_THETA1 + j;
        double th = traj_value(img, i, col);
        if (!(th >= lim->joint_min[j] && th <= lim->joint_max[j]))
            return refuse(why, TRAJ_E_JOINT_RANGE, i, col, th,
                          th < lim->joint_min[j] ? lim->joint_min[j] : lim->joint_max[j]);
        if (i == 0) continue;
        double v = (th - traj_value(img, i - 1, col)) * rate;
        if (i == 1 && fabs(v) > lim->rest_max_rad_s)
            return refuse(why, TRAJ_E_NOT_AT_REST, 0, col, v, lim->rest_max_rad_s);
        if (!(fabs(v) <= lim->joint_rate_max[j]))
            return refuse(why, TRAJ_E_JOINT_RATE, i, col, v, lim->joint_rate_max[j]);
        if (i < 2) continue;
        double a = (th - 2.0 * traj_value(img, i - 1, col) + traj_value(img, i - 2, col)) * rate * rate;
        if (!(fabs(a) <= lim->joint_accel_max[j]))
            return refuse(why, TRAJ_E_JOINT_ACCEL, i - 1, col, a, lim->joint_accel_max[j]);
    }
    return TRAJ_OK;
}

/* Continuity of the pose columns over the step into sample i. */
static traj_status check_jumps(const uint8_t *img, uint32_t i, double rate, double v_max, double w_max,
                               traj_refusal *why)
{
    static const int lin[4] = {TRAJ_COL_X, TRAJ_COL_Y, TRAJ_COL_X_CH, TRAJ_COL_Y_CH};
    static const int ang[2] = {TRAJ_COL_PSI, TRAJ_COL_PSI_CH};
    for (int k = 0; k < 4; k++) {
        double v = (traj_value(img, i, lin[k]) - traj_value(img, i - 1, lin[k])) * rate;
        if (!(fabs(v) <= v_max)) return refuse(why, TRAJ_E_JUMP, i, lin[k], v, v_max);
    }
    for (int k = 0; k < 2; k++) {
        double w = ffd_wrap_angle(traj_value(img, i, ang[k]) - traj_value(img, i - 1, ang[k])) * rate;
        if (!(fabs(w) <= w_max)) return refuse(why, TRAJ_E_JUMP, i, ang[k], w, w_max);
    }
    return TRAJ_OK;
}

traj_status traj_check_meaning(const uint8_t *image, const traj_limits *lim, traj_refusal *why)
{
    traj_refusal dummy;
    if (!why) why = &dummy;
    memset(why, 0, sizeof *why);
    traj_header h;
    if (!image || !lim) return refuse(why, TRAJ_E_ARG, 0, 0, 0.0, 0.0);
    traj_status st = traj_parse_header(image, TRAJ_HEADER_BYTES, 0, &h);
    if (st != TRAJ_OK) return refuse(why, st, 0, 0, 0.0, 0.0);
    double rate = (double)h.rate_hz;
    /* The fastest the joints can move the gripper: each joint's rate limit
     * times the largest lever it has, the distance from the chaser's centre
     * (which turns with the arm's reaction, eq. 10) to the gripper. */
    double reach = hypot(lim->robot.mount[0], lim->robot.mount[1]), w_max = 0.0, v_max = 0.0;
    for (int j = 0; j < 3; j++)
        reach += lim->robot.link[j].length;
    for (int j = 0; j < 3; j++) {
        w_max += lim->joint_rate_max[j];
        v_max += lim->joint_rate_max[j] * reach;
    }
    w_max *= TRAJ_JUMP_FACTOR;
    v_max *= TRAJ_JUMP_FACTOR;
    for (uint32_t i = 0; i < h.count; i++) {
        if ((st = check_joints(image, i, rate, lim, why)) != TRAJ_OK) return st;
        if (i > 0 && (st = check_jumps(image, i, rate, v_max, w_max, why)) != TRAJ_OK) return st;
        double s[TRAJ_COLUMNS], q[6], g[3];
        traj_sample(image, i, s);
        const double chaser[3] = {s[TRAJ_COL_X_CH], s[TRAJ_COL_Y_CH], s[TRAJ_COL_PSI_CH]};
        ffd_q_from_pose(chaser, s + TRAJ_COL_THETA1, q);
        ffd_gripper_pose(&lim->robot, q, g);
        double dp = hypot(g[0] - s[TRAJ_COL_X], g[1] - s[TRAJ_COL_Y]);
        double da = fabs(ffd_wrap_angle(g[2] - s[TRAJ_COL_PSI]));
        if (!(dp <= lim->fk_max_m)) return refuse(why, TRAJ_E_KINEMATICS, i, TRAJ_COL_X, dp, lim->fk_max_m);
        if (!(da <= lim->fk_max_rad)) return refuse(why, TRAJ_E_KINEMATICS, i, TRAJ_COL_PSI, da, lim->fk_max_rad);
    }
    return TRAJ_OK;
}

void traj_refusal_str(const traj_refusal *why, char *out, size_t cap)
{
    if (!out || cap == 0) return;
    const char *col = traj_column_name(why->column);
    const char *what = why->status == TRAJ_E_JOINT_RATE || why->status == TRAJ_E_JUMP ? " rate"
                       : why->status == TRAJ_E_JOINT_ACCEL                            ? " acceleration"
                       : why->status == TRAJ_E_KINEMATICS                             ? " error"
                       : why->status == TRAJ_E_NOT_AT_REST                            ? " rate"
                                                                                      : "";
    (void)snprintf(out, cap, "sample %u: %s: %s%s %.6g, limit %.6g", (unsigned)why->sample,
                   traj_status_str(why->status), col, what, why->value, why->limit);
}
