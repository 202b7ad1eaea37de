/* traj.h - binary form of a stored reference trajectory (host plan CSV at the control rate): encode, validate, load. */
#ifndef FW_TRAJ_H
#define FW_TRAJ_H

#include <stddef.h>
#include <stdint.h>

#include "ffd.h"

/*
 * File layout (all integers little-endian, all reals IEEE-754 binary64
 * little-endian):
 *
 *   offset size  field
 *   0      4     magic        "OVFT" (bytes 0x4F 0x56 0x46 0x54)
 *   4      2     version      TRAJ_VERSION (1)
 *   6      2     header_bytes TRAJ_HEADER_BYTES (64)
 *   8      4     rate_hz      sample rate = firmware control rate, 1..TRAJ_MAX_RATE_HZ
 *   12     4     count        number of samples, 2..TRAJ_MAX_SAMPLES
 *   16     2     columns      TRAJ_COLUMNS (10)
 *   18     2     sample_bytes TRAJ_SAMPLE_BYTES (80)
 *   20     12    reserved     zero
 *   32     32    sha256       SHA-256 of bytes 0..31 followed by the samples
 *   64     80*count samples, row-major, per sample the CSV columns of
 *                `host plan`, in this order:
 *                t [s], x [m], y [m], psi [rad]          (gripper reference, eq. 23)
 *                theta1, theta2, theta3 [rad]            (joint reference)
 *                x_ch [m], y_ch [m], psi_ch [rad]        (chaser reference)
 *
 * A valid file has exactly TRAJ_HEADER_BYTES + 80*count bytes, a matching
 * hash, only finite values, and uniform time t_i = i / rate_hz (within
 * TRAJ_TIME_TOL_NS) starting at 0.  The trajectory id reported by the
 * firmware is the first 8 bytes of the hash read as a little-endian uint64
 * (traj_id); the full hash is printed as 64 lowercase hex digits.
 *
 * Maximum size: TRAJ_MAX_SAMPLES = 60000 samples (120 s at 500 Hz),
 * TRAJ_MAX_BYTES = 4,800,064 bytes.  Larger images are rejected
 * (TRAJ_E_COUNT / TRAJ_E_TOO_BIG), never truncated.
 *
 * Everything between cffi:begin and cffi:end is plain declarations, bound by
 * the host (host/_ffi_build.py), so host and firmware share one encoder,
 * one validator and one hash.
 */

/* cffi:begin */
enum {
    TRAJ_VERSION = 1,
    TRAJ_HEADER_BYTES = 64,
    TRAJ_SAMPLE_BYTES = 80,
    TRAJ_MAX_SAMPLES = 60000,
    TRAJ_MAX_BYTES = 4800064, /* TRAJ_HEADER_BYTES + TRAJ_SAMPLE_BYTES * TRAJ_MAX_SAMPLES */
    TRAJ_MAX_RATE_HZ = 2000,
    TRAJ_TIME_TOL_NS = 1000, /* |t_i - i/rate| tolerance, 1 us */
    /* The firmware's default control rate (config rate_hz; docs/can.md for
     * the bus load): the one definition the host's planner and upload read. */
    TRAJ_DEFAULT_RATE_HZ = 500
};

/* The columns of one sample, in order: the one declaration of the image's
 * sample layout and of the trajectory CSV header (host/plan/csvout.py,
 * host/link/trajcsv.py and hil/ read it through traj_column_name).
 * C(NAME, csv name): t [s]; gripper reference x, y [m], psi [rad]; joint
 * angles theta1..3 [rad]; chaser base pose x_ch, y_ch [m], psi_ch [rad]. */
/* clang-format off */
#define TRAJ_COLUMN_LIST(C)                                                                        \
    C(T, t) C(X, x) C(Y, y) C(PSI, psi) C(THETA1, theta1) C(THETA2, theta2) C(THETA3, theta3)      \
    C(X_CH, x_ch) C(Y_CH, y_ch) C(PSI_CH, psi_ch)
/* clang-format on */
#define TRAJ_COL_ENUM_(NAME, name) TRAJ_COL_##NAME,
enum { TRAJ_COLUMN_LIST(TRAJ_COL_ENUM_) TRAJ_COLUMNS };

typedef enum {
    TRAJ_OK = 0,
    TRAJ_E_SHORT = 1,     /* fewer bytes than a header */
    TRAJ_E_MAGIC = 2,     /* not "OVFT" */
    TRAJ_E_VERSION = 3,   /* unsupported format version */
    TRAJ_E_HEADER = 4,    /* header_bytes/columns/sample_bytes/reserved wrong */
    TRAJ_E_RATE = 5,      /* rate 0, above TRAJ_MAX_RATE_HZ, or not the expected rate */
    TRAJ_E_COUNT = 6,     /* count < 2 or > TRAJ_MAX_SAMPLES */
    TRAJ_E_SIZE = 7,      /* total length differs from header + count * 80 */
    TRAJ_E_HASH = 8,      /* SHA-256 mismatch */
    TRAJ_E_NONFINITE = 9, /* NaN or infinity in a sample */
    TRAJ_E_TIME = 10,     /* time column not i / rate_hz */
    TRAJ_E_IO = 11,       /* file could not be opened or read (errno set) */
    TRAJ_E_TOO_BIG = 12,  /* image larger than the caller's buffer */
    TRAJ_E_ARG = 13,      /* NULL pointer or bad argument */
    /* meaning (traj_check_meaning) */
    TRAJ_E_JOINT_RANGE = 14, /* a joint outside its configured range */
    TRAJ_E_JOINT_RATE = 15,  /* a joint rate above its limit */
    TRAJ_E_JOINT_ACCEL = 16, /* a joint acceleration above its limit */
    TRAJ_E_JUMP = 17,        /* a pose column jumps faster than the joint rate limits can move it */
    TRAJ_E_KINEMATICS = 18,  /* gripper reference differs from FK(chaser reference, joints) */
    TRAJ_E_NOT_AT_REST = 19  /* the first sample is not at rest */
} traj_status;

typedef struct {
    uint32_t rate_hz;
    uint32_t count;
    uint8_t hash[32];
} traj_header;

/* Incremental SHA-256 (FIPS 180-4). */
typedef struct {
    uint32_t state[8];
    uint64_t total_bytes;
    uint8_t block[64];
    uint32_t block_len;
} traj_sha256_ctx;

void traj_sha256_init(traj_sha256_ctx *c);
void traj_sha256_update(traj_sha256_ctx *c, const uint8_t *data, size_t len);
void traj_sha256_final(traj_sha256_ctx *c, uint8_t out[32]);
void traj_sha256(const uint8_t *data, size_t len, uint8_t out[32]);

/* Bytes of an image with count samples (0 if count is out of range). */
size_t traj_image_size(uint32_t count);

/* Encode count samples (row-major, TRAJ_COLUMNS doubles each) into out;
 * computes the hash. *out_len receives the image size. Does not check
 * the samples (call traj_validate on the result for that). */
traj_status traj_encode(uint32_t rate_hz, uint32_t count, const double *samples, uint8_t *out, size_t out_cap,
                        size_t *out_len);

/* Check the 64-byte header alone (magic, version, layout, rate, count) and
 * fill h; lets a receiver know the total size before the samples arrive.
 * expected_rate_hz = 0 accepts any rate in 1..TRAJ_MAX_RATE_HZ. */
traj_status traj_parse_header(const uint8_t *buf, size_t len, uint32_t expected_rate_hz, traj_header *h);

/* Full validation: header, exact size, hash, finite values, uniform time. */
traj_status traj_validate(const uint8_t *buf, size_t len, uint32_t expected_rate_hz, traj_header *h);

/* One sample of a validated image: out[TRAJ_COLUMNS]. i must be < count. */
void traj_sample(const uint8_t *image, uint32_t i, double out[10]);

/* One value (column col) of sample i of a validated image. */
double traj_value(const uint8_t *image, uint32_t i, int col);

/* Read the file at path into buf (capacity cap) and validate it. On any
 * error buf's content is unspecified and *len is 0. */
traj_status traj_load_file(const char *path, uint8_t *buf, size_t cap, size_t *len, uint32_t expected_rate_hz,
                           traj_header *h);

/* First 8 hash bytes, little-endian: the "stored trajectory id". */
uint64_t traj_id(const uint8_t hash[32]);

/* 64 lowercase hex digits and a NUL into out[65]. */
void traj_hash_hex(const uint8_t hash[32], char out[65]);

/* Static English description of a status code. */
const char *traj_status_str(traj_status s);

/* CSV name of column col ("t", "x", ... "psi_ch"); "" outside 0..TRAJ_COLUMNS-1. */
const char *traj_column_name(int col);
/* What a stored trajectory must mean for the robot (firmware/config.c
 * fw_config_traj_limits fills it from the configuration). */
typedef struct {
    double joint_min[3], joint_max[3]; /* rad */
    double joint_rate_max[3];          /* rad/s, finite differences of successive samples */
    double joint_accel_max[3];         /* rad/s^2, second differences */
    double fk_max_m, fk_max_rad;       /* |gripper reference - FK(chaser reference, joints)|, eqs. (7)-(8) */
    double rest_max_rad_s;             /* first step's joint rates: the run starts at rest */
    ffd_params robot;
} traj_limits;

/* The first refused sample of traj_check_meaning: status, sample index,
 * column (TRAJ_COL_*), the value found and the limit it broke. */
typedef struct {
    traj_status status;
    uint32_t sample;
    int column;
    double value;
    double limit;
} traj_refusal;

/*
 * The checks of meaning on a validated image (after traj_validate), in
 * sample order: joints inside [min, max]; joint rate (theta_i+1 - theta_i) *
 * rate <= rate max; joint acceleration (second difference * rate^2) <=
 * accel max; continuity - per step, x, y (gripper and chaser) move at most
 * TRAJ_JUMP_FACTOR x the speed the joint rate limits can give the gripper
 * (sum of rate max x the reach from the chaser's centre), psi and psi_ch at
 * most TRAJ_JUMP_FACTOR x the sum of the joint rate limits; the gripper
 * reference within fk_max_m / fk_max_rad of the forward kinematics of the
 * chaser reference and the joints (eqs. 7-8); the first step's joint rates
 * at most rest_max_rad_s. TRAJ_OK, or the first failure described in *why.
 */
enum { TRAJ_JUMP_FACTOR = 2 };
traj_status traj_check_meaning(const uint8_t *image, const traj_limits *lim, traj_refusal *why);

/* "sample N (t = T s): what, value and limit" into out (always terminated). */
void traj_refusal_str(const traj_refusal *why, char *out, size_t cap);
/* cffi:end */

#endif /* FW_TRAJ_H */
