/* test_fw_traj.c - trajectory image: SHA-256, encode/validate, rejections, file loading, size limit, checks of meaning. */
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "config.h"
#include "ctest.h"
#include "traj.h"

CTEST_STATE;

enum { MN = 1001, MRATE = 500 };
static double rows[MN][TRAJ_COLUMNS];
static uint8_t mimg[TRAJ_HEADER_BYTES + TRAJ_SAMPLE_BYTES * MN];

/* Gripper columns of row i from the forward kinematics of its chaser and joints (eqs. 7-8). */
static void fk_row(const ffd_params *p, int i)
{
    double q[6], g[3];
    ffd_q_from_pose(&rows[i][TRAJ_COL_X_CH], &rows[i][TRAJ_COL_THETA1], q);
    ffd_gripper_pose(p, q, g);
    for (int k = 0; k < 3; k++)
        rows[i][TRAJ_COL_X + k] = g[k];
}

/* A consistent 2 s manoeuvre: joints on a cosine bump from rest, chaser drifting, gripper by FK. */
static void manoeuvre(const ffd_params *p)
{
    const double q0[6] = {0.2, 0.7, 0.0, 1.405, -2.086, -0.890};
    for (int i = 0; i < MN; i++) {
        double t = (double)i / MRATE, s = 0.5 - 0.5 * cos(3.14159265358979 * t / 2.0);
        rows[i][TRAJ_COL_T] = t;
        rows[i][TRAJ_COL_X_CH] = q0[0] + 0.01 * s;
        rows[i][TRAJ_COL_Y_CH] = q0[1];
        rows[i][TRAJ_COL_PSI_CH] = q0[2] - 0.02 * s;
        rows[i][TRAJ_COL_THETA1] = q0[3] + 0.2 * s;
        rows[i][TRAJ_COL_THETA2] = q0[4] - 0.14 * s;
        rows[i][TRAJ_COL_THETA3] = q0[5] + 0.1 * s;
        fk_row(p, i);
    }
}

static traj_status meaning(const traj_limits *lim, traj_refusal *why)
{
    size_t len = 0;
    CHECK(traj_encode(MRATE, MN, &rows[0][0], mimg, sizeof mimg, &len) == TRAJ_OK);
    traj_header h;
    CHECK(traj_validate(mimg, len, MRATE, &h) == TRAJ_OK); /* every case below is well-formed */
    return traj_check_meaning(mimg, lim, why);
}

static void refused(const traj_limits *lim, traj_status st, uint32_t sample, int col, const char *needle)
{
    traj_refusal why;
    char msg[200];
    CHECK(meaning(lim, &why) == st);
    traj_refusal_str(&why, msg, sizeof msg);
    if (why.status != st || why.sample != sample || why.column != col || !strstr(msg, needle))
        fprintf(stderr, "refusal %d sample %u col %d '%s', expected %d %u %d '%s'\n", why.status, why.sample,
                why.column, msg, st, sample, col, needle);
    CHECK(why.status == st && why.sample == sample && why.column == col && strstr(msg, needle) != NULL);
}

/* What the firmware refuses at COMMIT although the image is well-formed. */
static void test_meaning(void)
{
    struct fw_config c;
    fw_config_defaults(&c);
    traj_limits lim;
    fw_config_traj_limits(&c, &lim);
    const ffd_params *p = &c.robot;
    traj_refusal why;
    manoeuvre(p);
    CHECK(meaning(&lim, &why) == TRAJ_OK);
    /* theta = 100 rad by raw values */
    rows[500][TRAJ_COL_THETA2] = 100.0;
    fk_row(p, 500);
    refused(&lim, TRAJ_E_JOINT_RANGE, 500, TRAJ_COL_THETA2, "sample 500: joint outside");
    /* a joint step inside the range: rate above rate_max_rad_s */
    manoeuvre(p);
    for (int i = 300; i < MN; i++) {
        rows[i][TRAJ_COL_THETA1] += 0.05;
        fk_row(p, i);
    }
    refused(&lim, TRAJ_E_JOINT_RATE, 300, TRAJ_COL_THETA1, "theta1 rate 25");
    /* a rate within limits reached in one step: acceleration above accel_max_rad_s2 */
    manoeuvre(p);
    for (int i = 100; i < MN; i++) {
        rows[i][TRAJ_COL_THETA3] += 0.5 * (double)(i - 99) / MRATE;
        fk_row(p, i);
    }
    refused(&lim, TRAJ_E_JOINT_ACCEL, 99, TRAJ_COL_THETA3, "acceleration");
    /* a 1 m jump of the gripper reference */
    manoeuvre(p);
    for (int i = 400; i < MN; i++)
        rows[i][TRAJ_COL_X] += 1.0;
    refused(&lim, TRAJ_E_JUMP, 400, TRAJ_COL_X, "sample 400");
    /* a reference 0.5 m off the joints' kinematics, smooth */
    manoeuvre(p);
    for (int i = 0; i < MN; i++)
        rows[i][TRAJ_COL_Y] += 0.5;
    refused(&lim, TRAJ_E_KINEMATICS, 0, TRAJ_COL_X, "inconsistent with the kinematics");
    /* drifting off the kinematics from sample 700: refused where it passes traj_fk_max_m = 2 mm */
    manoeuvre(p);
    for (int i = 700; i < MN; i++)
        rows[i][TRAJ_COL_X] += 1.5e-5 * (double)(i - 700); /* 2 mm at 833.3 */
    refused(&lim, TRAJ_E_KINEMATICS, 834, TRAJ_COL_X, "sample 834");
    /* the chaser teleports (gripper consistent with it) */
    manoeuvre(p);
    for (int i = 600; i < MN; i++) {
        rows[i][TRAJ_COL_X_CH] += 0.2;
        fk_row(p, i);
    }
    refused(&lim, TRAJ_E_JUMP, 600, TRAJ_COL_X, "pose jumps");
    /* psi wraps through +-pi smoothly: not a jump */
    manoeuvre(p);
    for (int i = 0; i < MN; i++) {
        rows[i][TRAJ_COL_PSI_CH] += 3.14159265358979 - 0.01;
        fk_row(p, i);
        rows[i][TRAJ_COL_PSI_CH] = ffd_wrap_angle(rows[i][TRAJ_COL_PSI_CH]);
    }
    CHECK(meaning(&lim, &why) == TRAJ_OK);
    /* already moving at the first sample */
    manoeuvre(p);
    for (int i = 0; i < MN; i++) {
        rows[i][TRAJ_COL_THETA1] += 0.3 * (double)i / MRATE;
        fk_row(p, i);
    }
    refused(&lim, TRAJ_E_NOT_AT_REST, 0, TRAJ_COL_THETA1, "sample 0: first sample not at rest");
    /* the limits come from the configuration */
    manoeuvre(p);
    CHECK(fw_config_parse(&c, "joint1_max_rad = 1.5\n", NULL, 0) == 0);
    fw_config_traj_limits(&c, &lim);
    refused(&lim, TRAJ_E_JOINT_RANGE, 485, TRAJ_COL_THETA1, "limit 1.5"); /* 1.405 + 0.2 s(t) crosses 1.5 */
    CHECK(traj_check_meaning(NULL, &lim, &why) == TRAJ_E_ARG);
}

static void hex_is(const uint8_t h[32], const char *want)
{
    char s[65];
    traj_hash_hex(h, s);
    CHECK(strcmp(s, want) == 0);
}

static void le32(uint8_t *p, uint32_t v)
{
    for (int i = 0; i < 4; i++)
        p[i] = (uint8_t)(v >> (8 * i));
}

int main(void)
{
    uint8_t h[32];
    traj_sha256((const uint8_t *)"", 0, h);
    hex_is(h, "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855");
    traj_sha256((const uint8_t *)"abc", 3, h);
    hex_is(h, "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
    const char *m = "abcdbcdecdefdefgefghfghighijhijkijkljklmklmnlmnomnopnopq";
    traj_sha256((const uint8_t *)m, strlen(m), h);
    hex_is(h, "248d6a61d20638b8e5c026930c3e6039a33ce45964ff2167f6ecedd419db06c1");
    /* incremental in odd pieces equals one shot */
    traj_sha256_ctx c;
    traj_sha256_init(&c);
    for (size_t i = 0; i < strlen(m); i += 7)
        traj_sha256_update(&c, (const uint8_t *)m + i, strlen(m) - i < 7 ? strlen(m) - i : 7);
    uint8_t h2[32];
    traj_sha256_final(&c, h2);
    CHECK(memcmp(h, h2, 32) == 0);

    /* round trip */
    enum { N = 501 };
    static double smp[N * TRAJ_COLUMNS], back[TRAJ_COLUMNS];
    for (int i = 0; i < N; i++)
        for (int k = 0; k < TRAJ_COLUMNS; k++)
            smp[i * TRAJ_COLUMNS + k] = k == 0 ? i / 500.0 : sin(0.01 * i + k);
    size_t cap = traj_image_size(N), len = 0;
    CHECK(cap == 64 + 80 * N);
    uint8_t *img = malloc(cap + 16);
    CHECK(traj_encode(500, N, smp, img, cap, &len) == TRAJ_OK && len == cap);
    CHECK(memcmp(img, "OVFT", 4) == 0 && img[4] == 1 && img[5] == 0 && img[6] == 64);
    traj_header th;
    CHECK(traj_validate(img, len, 500, &th) == TRAJ_OK);
    CHECK(th.rate_hz == 500 && th.count == N);
    CHECK(traj_validate(img, len, 0, NULL) == TRAJ_OK);
    traj_sample(img, 123, back);
    for (int k = 0; k < TRAJ_COLUMNS; k++)
        CHECK(back[k] == smp[123 * TRAJ_COLUMNS + k]);
    CHECK(traj_value(img, 500, TRAJ_COL_PSI_CH) == smp[500 * TRAJ_COLUMNS + 9]);
    CHECK(traj_id(th.hash) ==
          ((uint64_t)th.hash[0] | ((uint64_t)th.hash[1] << 8) | ((uint64_t)th.hash[7] << 56) |
           ((uint64_t)th.hash[2] << 16) | ((uint64_t)th.hash[3] << 24) | ((uint64_t)th.hash[4] << 32) |
           ((uint64_t)th.hash[5] << 40) | ((uint64_t)th.hash[6] << 48)));
    /* the hash covers header fields and samples: SHA-256(bytes 0..31 || samples) */
    traj_sha256_init(&c);
    traj_sha256_update(&c, img, 32);
    traj_sha256_update(&c, img + 64, len - 64);
    traj_sha256_final(&c, h2);
    CHECK(memcmp(h2, img + 32, 32) == 0);
    CHECK(traj_encode(500, N, smp, img, cap - 1, &len) == TRAJ_E_TOO_BIG && len == 0);
    CHECK(traj_encode(0, N, smp, img, cap, &len) == TRAJ_E_RATE);
    CHECK(traj_encode(500, 1, smp, img, cap, &len) == TRAJ_E_COUNT);
    CHECK(traj_encode(500, N, smp, img, cap, &len) == TRAJ_OK);

    /* every rejection */
    uint8_t *bad = malloc(cap + 16);
#define MUT(stmt, expect)                                       \
    do {                                                        \
        memcpy(bad, img, cap);                                  \
        size_t blen = cap;                                      \
        stmt;                                                   \
        CHECK(traj_validate(bad, blen, 500, NULL) == (expect)); \
    } while (0)
    MUT(blen = 63, TRAJ_E_SHORT);
    MUT(bad[0] = 'X', TRAJ_E_MAGIC);
    MUT(bad[4] = 2, TRAJ_E_VERSION);
    MUT(bad[6] = 65, TRAJ_E_HEADER);
    MUT(bad[16] = 9, TRAJ_E_HEADER);
    MUT(bad[18] = 72, TRAJ_E_HEADER);
    MUT(bad[25] = 1, TRAJ_E_HEADER);
    MUT(le32(bad + 8, 250), TRAJ_E_RATE); /* not the control rate */
    MUT(le32(bad + 8, 0), TRAJ_E_RATE);
    MUT(le32(bad + 8, 2001), TRAJ_E_RATE);
    MUT(le32(bad + 12, 1), TRAJ_E_COUNT);
    MUT(le32(bad + 12, 60001), TRAJ_E_COUNT);
    MUT(le32(bad + 12, N - 1), TRAJ_E_SIZE); /* truncated or extended */
    MUT(blen = cap - 80, TRAJ_E_SIZE);
    MUT(blen = cap + 1, TRAJ_E_SIZE);
    MUT(bad[64 + 80 * 200 + 17] ^= 0x01, TRAJ_E_HASH); /* one flipped bit in the samples */
    MUT(bad[40] ^= 0x80, TRAJ_E_HASH);                 /* in the stored hash */
    CHECK(traj_parse_header(img, 64, 500, &th) == TRAJ_OK && th.count == N);
    CHECK(traj_parse_header(img, 64, 250, &th) == TRAJ_E_RATE);
    /* non-finite value and non-uniform time, with a correct hash */
    smp[10 * TRAJ_COLUMNS + 3] = NAN;
    CHECK(traj_encode(500, N, smp, bad, cap, &len) == TRAJ_OK);
    CHECK(traj_validate(bad, len, 500, NULL) == TRAJ_E_NONFINITE);
    smp[10 * TRAJ_COLUMNS + 3] = INFINITY;
    CHECK(traj_encode(500, N, smp, bad, cap, &len) == TRAJ_OK);
    CHECK(traj_validate(bad, len, 500, NULL) == TRAJ_E_NONFINITE);
    smp[10 * TRAJ_COLUMNS + 3] = 0.5;
    smp[10 * TRAJ_COLUMNS + 0] += 2e-6;
    CHECK(traj_encode(500, N, smp, bad, cap, &len) == TRAJ_OK);
    CHECK(traj_validate(bad, len, 500, NULL) == TRAJ_E_TIME);
    smp[10 * TRAJ_COLUMNS + 0] -= 1.5e-6; /* within 1 us */
    CHECK(traj_encode(500, N, smp, bad, cap, &len) == TRAJ_OK);
    CHECK(traj_validate(bad, len, 500, NULL) == TRAJ_OK);
    for (int s = 0; s <= TRAJ_E_ARG; s++)
        CHECK(strlen(traj_status_str((traj_status)s)) > 0);

    /* files */
    char path[] = "/tmp/test_fw_traj_XXXXXX";
    int fd = mkstemp(path);
    CHECK(fd >= 0);
    CHECK(write(fd, img, cap) == (ssize_t)cap);
    CHECK(close(fd) == 0);
    uint8_t *buf = malloc(TRAJ_MAX_BYTES);
    size_t got = 1;
    CHECK(traj_load_file(path, buf, TRAJ_MAX_BYTES, &got, 500, &th) == TRAJ_OK && got == cap);
    CHECK(memcmp(buf, img, cap) == 0);
    CHECK(traj_load_file(path, buf, cap - 1, &got, 500, &th) == TRAJ_E_TOO_BIG && got == 0);
    CHECK(traj_load_file(path, buf, TRAJ_MAX_BYTES, &got, 250, &th) == TRAJ_E_RATE && got == 0);
    CHECK(unlink(path) == 0);
    errno = 0;
    CHECK(traj_load_file(path, buf, TRAJ_MAX_BYTES, &got, 500, &th) == TRAJ_E_IO && errno == ENOENT);
    /* maximum size: 60000 samples accepted, the buffer bound is exact */
    CHECK(traj_image_size(TRAJ_MAX_SAMPLES) == TRAJ_MAX_BYTES);
    CHECK(traj_image_size(TRAJ_MAX_SAMPLES + 1) == 0);
    free(buf);
    free(bad);
    free(img);
    test_meaning();
    return CTEST_END("test_fw_traj");
}
