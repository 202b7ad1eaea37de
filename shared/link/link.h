/* link.h - the host<->firmware serial link: COBS framing, CRC-32, sequence numbers and the one message set. */
#ifndef LINK_H
#define LINK_H

#include <stddef.h>
#include <stdint.h>

/*
 * This header is the single definition of the upload/command protocol. The
 * firmware compiles it (firmware/link_server.c) and the host binds it through
 * cffi (host/_ffi_build.py -> host._shared), so the two ends share one
 * encoder and one decoder and cannot drift apart. See docs/link.md.
 *
 * Wire format of one frame:
 *     0x00 | COBS( type:u8 | seq:u16le | payload[0..LINK_MAX_PAYLOAD] | crc32:u32le ) | 0x00
 * The CRC-32 (IEEE 802.3, reflected, init/xorout 0xFFFFFFFF) covers type, seq
 * and payload. Requests go host -> firmware, replies (type >= 0x80) go back
 * with the seq of the request they answer; a reply for seq k acknowledges
 * every request up to k (the firmware processes strictly in order).
 *
 * Everything between the cffi markers is run through the C preprocessor and
 * then parsed by cffi: no #include, enums for constants, literal array
 * sizes, macros only to generate declarations. No heap, no globals.
 */

/* cffi:begin */
enum {
    LINK_PROTO_VERSION = 3,  /* 3: IN_PROGRESS while a commit is stored; 2: provenance, robot model */
    LINK_CHUNK_MAX = 1024,   /* trajectory / log bytes carried by one frame */
    LINK_MAX_PAYLOAD = 1032, /* largest message body (chunk: offset + len + data) */
    LINK_HDR_SIZE = 3,       /* type, seq */
    LINK_CRC_SIZE = 4,
    LINK_MAX_RAW = 1039,     /* header + payload + crc */
    LINK_MAX_ENCODED = 1046, /* leading 0 + COBS worst case (raw + raw/254 + 1) + trailing 0 */
    LINK_TEXT_MAX = 64,      /* error texts, including the terminating NUL */
    LINK_VERSION_MAX = 32,   /* firmware version string, including the NUL */
    LINK_SHA_SIZE = 32,      /* SHA-256 digest */
    LINK_ROBOT_VALUES = 19,  /* doubles of ffd_params (shared/ffd.h) in its member order: the robot model */
    LINK_WINDOW = 8          /* most requests a host may have outstanding */
};

/*
 * The message set, declared once. LINK_TYPES lists every frame type with its
 * code and the body it carries (none: empty); LINK_BODIES lists every body
 * with its fields in wire order. From these two tables come the type enum,
 * the body structs, the union of link_msg, the type names, the encoder and
 * decoder (msg.c walks the field list) and the field list the host iterates
 * (link_body_of, bound by cffi: host/link/framing.py).
 *
 * Field kinds (all little-endian): U8..U64 unsigned, I32 two's complement,
 * F64 IEEE double, BOOL one byte 0 or 1, BYTES[n] n raw bytes, TEXT[n] a
 * length byte and at most n-1 bytes without NUL, LEN a u16 in
 * 0..LINK_CHUNK_MAX counting the DATA bytes after it, RLEN a u16 in
 * 1..LINK_CHUNK_MAX (a requested length), DATA[n] the LEN bytes.
 */
#define LINK_CT_U8    uint8_t
#define LINK_CT_U16   uint16_t
#define LINK_CT_U32   uint32_t
#define LINK_CT_U64   uint64_t
#define LINK_CT_I32   int32_t
#define LINK_CT_F64   double
#define LINK_CT_BOOL  uint8_t
#define LINK_CT_BYTES uint8_t
#define LINK_CT_TEXT  char
#define LINK_CT_LEN   uint16_t
#define LINK_CT_RLEN  uint16_t
#define LINK_CT_DATA  uint8_t

/* clang-format off */
/* T(NAME, code, body): requests go host -> firmware, replies (>= 0x80) back. */
#define LINK_TYPES(T)                                                                              \
    T(HELLO, 0x01, hello)             /* open a session; must be first; protocol version check */  \
    T(GET_STATUS, 0x02, none)                                                                       \
    T(UPLOAD_BEGIN, 0x03, begin)      /* size + SHA-256 of the trajectory file to follow */        \
    T(UPLOAD_CHUNK, 0x04, chunk)      /* in-order bytes of it */                                   \
    T(UPLOAD_COMMIT, 0x05, commit)    /* validate + store atomically */                            \
    T(UPLOAD_ABORT, 0x06, none)                                                                     \
    T(START, 0x07, none)              /* begin executing the stored trajectory */                  \
    T(STOP, 0x08, none)               /* abort execution (motors safe) */                          \
    T(RESET, 0x09, none)              /* clear latched faults */                                   \
    T(LOG_INFO, 0x0A, none)           /* size of the last run's telemetry log */                   \
    T(LOG_READ, 0x0B, log_read)       /* one chunk of it */                                        \
    T(HELLO_REPLY, 0x81, hello_reply)                                                               \
    T(STATUS, 0x82, status)                                                                         \
    T(OK, 0x83, none)                                                                               \
    T(COMMITTED, 0x84, committed)                                                                   \
    T(ERROR, 0x85, error)                                                                           \
    T(LOG_INFO_REPLY, 0x86, log_info)                                                               \
    T(DATA, 0x87, chunk)                                                                            \
    T(RESYNC, 0x88, resync)           /* request out of order: resend from `expected` */           \
    T(IN_PROGRESS, 0x89, in_progress) /* still working on request `working_seq`: ask again later */

/* B(member, struct type, fields); fields(S, A, x): S(x, kind, name) a scalar, A(x, kind, name, n) an array. */
#define LINK_BODIES(B)                                                                             \
    B(hello, link_hello, LINK_F_HELLO)                                                             \
    B(hello_reply, link_hello_reply, LINK_F_HELLO_REPLY)                                           \
    B(status, link_status, LINK_F_STATUS_REPLY)                                                    \
    B(begin, link_upload_begin, LINK_F_BEGIN)                                                      \
    B(chunk, link_chunk, LINK_F_CHUNK)            /* UPLOAD_CHUNK and DATA */                      \
    B(commit, link_commit, LINK_F_COMMIT)                                                          \
    B(committed, link_committed, LINK_F_COMMITTED)                                                 \
    B(error, link_error, LINK_F_ERROR)                                                             \
    B(log_info, link_log_info, LINK_F_LOG_INFO)                                                    \
    B(log_read, link_log_read, LINK_F_LOG_READ)                                                    \
    B(resync, link_resync, LINK_F_RESYNC)                                                          \
    B(in_progress, link_in_progress, LINK_F_IN_PROGRESS)

#define LINK_F_HELLO(S, A, x) S(x, U16, version) S(x, U32, nonce)
#define LINK_F_HELLO_REPLY(S, A, x)                                                                \
    S(x, U16, version) S(x, U16, chunk_max) S(x, U8, window) S(x, U32, max_traj_bytes)             \
    S(x, U32, rate_hz)                  /* control rate the trajectory must be sampled at */       \
    A(x, F64, joint_min, 3)             /* rad (firmware configuration) */                         \
    A(x, F64, joint_max, 3)             /* rad */                                                  \
    A(x, F64, joint_vmax, 3)            /* rad/s */                                                \
    A(x, TEXT, fw_version, 32)                                                                     \
    A(x, F64, robot, 19)                /* the configured ffd_params, member order (robot_* keys) */
#define LINK_F_STATUS(S, A, x)                                                                     \
    S(x, U8, state)                     /* enum fw_state (firmware/faults.h) */                    \
    S(x, U32, faults)                   /* latched fault bits (docs/firmware.md) */                \
    S(x, U32, first_fault)              /* the bit that latched first (0: none) */                 \
    S(x, U32, fault_node)               /* CANopen node concerned (0: none) */                     \
    S(x, U32, fault_code)               /* EMCY code, joint index, ... */                          \
    S(x, U32, fault_object)             /* boot-up/SDO fault: index << 8 | sub (0: none) */        \
    S(x, U32, fault_expected)           /* ... the value the firmware expected */                  \
    S(x, U32, fault_abort)              /* ... the SDO abort code (0: a value differed) */         \
    S(x, U32, rate_hz)                  /* control rate */                                         \
    S(x, U64, cycles)                                                                              \
    S(x, U64, overruns)                 /* deadline overruns since start-up */                     \
    S(x, U32, max_late_us)                                                                         \
    S(x, U32, run_id)                   /* current or last run (0: none) */                        \
    S(x, U32, sample_index)             /* sample being tracked */                                 \
    S(x, I32, cmd_result)               /* result of the last command (firmware code) */           \
    S(x, BOOL, has_traj)                                                                           \
    S(x, U64, traj_id)                  /* traj_id() of the stored image (first 8 hash bytes, LE) */ \
    S(x, U32, traj_samples)                                                                        \
    S(x, U32, traj_rate_hz)                                                                        \
    A(x, BYTES, traj_sha, 32)           /* the image's embedded SHA-256 (traj.h) */                \
    A(x, F64, tracking_error, 3)        /* m, m, rad */                                            \
    S(x, U32, vision_age_ms)                                                                       \
    S(x, BOOL, upload_active)                                                                      \
    S(x, U32, upload_received)
/* The loop's snapshot (struct fw_status, firmware/mailbox.h) and, from the link server, the
 * provenance of the stored trajectory (empty when it was uploaded without). */
#define LINK_F_STATUS_REPLY(S, A, x) LINK_F_STATUS(S, A, x) LINK_F_META(S, A, x)
/* Provenance of a trajectory, sent with its upload and stored beside it (firmware/trajmeta.h):
 * printable text (no control characters), empty and all-zero when unknown. */
#define LINK_F_META(S, A, x)                                                                       \
    A(x, TEXT, scenario, 64)            /* the scenario's name */                                  \
    A(x, BYTES, scenario_sha, 32)       /* SHA-256 of the scenario file's bytes */                 \
    A(x, TEXT, planner, 32)             /* version of the planner that wrote the CSV */
#define LINK_F_BEGIN(S, A, x) S(x, U32, size) A(x, BYTES, sha, 32) LINK_F_META(S, A, x)
#define LINK_F_CHUNK(S, A, x) S(x, U32, offset) S(x, LEN, len) A(x, DATA, data, 1024)
#define LINK_F_COMMIT(S, A, x) A(x, BYTES, sha, 32)
#define LINK_F_COMMITTED(S, A, x) S(x, U64, id) S(x, U32, bytes) A(x, BYTES, sha, 32)
#define LINK_F_ERROR(S, A, x) S(x, U16, code) A(x, TEXT, text, 64)
/* id: run id; complete: the run ended */
#define LINK_F_LOG_INFO(S, A, x) S(x, U32, size) S(x, U64, id) S(x, BOOL, complete)
#define LINK_F_LOG_READ(S, A, x) S(x, U32, offset) S(x, RLEN, len)
#define LINK_F_RESYNC(S, A, x) S(x, U16, expected)
/* The answer to every request, new or repeated, that arrives while the firmware is still working on
 * an earlier one (UPLOAD_COMMIT; START, STOP, RESET until the control loop took them): that request
 * is not processed; the earlier one's reply follows by itself (and to a retransmission) once done. */
#define LINK_F_IN_PROGRESS(S, A, x)                                                                \
    S(x, U16, working_seq)              /* seq of the request being worked on */                   \
    S(x, U8, working_type)              /* its type (link_type) */                                 \
    S(x, U8, stage)                     /* link_stage: what it is doing now */                     \
    S(x, U32, elapsed_ms)               /* since that request arrived */

/* X(NAME, code, text): the stages of a commit, and a command's wait, reported by IN_PROGRESS
 * (link_stage_name). */
#define LINK_STAGES(X)                                                                             \
    X(QUEUED, 0, "queued")                                                                         \
    X(VALIDATE, 1, "validating the trajectory")                                                    \
    X(META, 2, "storing its provenance")                                                           \
    X(WRITE, 3, "writing the trajectory")                                                          \
    X(SYNC, 4, "flushing it to storage (fsync)")                                                   \
    X(VERIFY, 5, "reading it back")                                                                \
    X(PUBLISH, 6, "replacing the stored trajectory")                                               \
    X(TAKEOVER, 7, "handing it to the control loop")                                               \
    X(COMMAND, 8, "waiting for the control loop to take the command") /* START, STOP, RESET */

/* clang-format on */
#define LINK_TYPE_ENUM_(NAME, code, body) LINK_T_##NAME = code,
typedef enum { LINK_TYPES(LINK_TYPE_ENUM_) } link_type;
#define LINK_STAGE_ENUM_(NAME, code, text) LINK_STAGE_##NAME = code,
typedef enum { LINK_STAGES(LINK_STAGE_ENUM_) } link_stage;

typedef enum {
    LINK_E_NONE = 0,
    LINK_E_VERSION = 1,    /* protocol version not supported */
    LINK_E_NO_SESSION = 2, /* request before HELLO (or after the firmware restarted) */
    LINK_E_BAD_MSG = 3,    /* unknown type or malformed body */
    LINK_E_BUSY = 4,       /* a trajectory is executing: cannot replace it */
    LINK_E_TOO_LARGE = 5,  /* larger than the firmware's maximum */
    LINK_E_NO_UPLOAD = 6,  /* chunk/commit without UPLOAD_BEGIN */
    LINK_E_OFFSET = 7,     /* chunk not at the next expected offset */
    LINK_E_INCOMPLETE = 8, /* commit before all bytes arrived */
    LINK_E_HASH = 9,       /* SHA-256 of received bytes differs */
    LINK_E_INVALID = 10,   /* the firmware's own validation rejected the trajectory */
    LINK_E_IO = 11,        /* storage failed; previous trajectory kept */
    LINK_E_STATE = 12,     /* not possible in the current state (start without trajectory, fault latched...) */
    LINK_E_NO_LOG = 13,    /* no telemetry log available */
    LINK_E_RANGE = 14      /* read beyond the end of the log */
} link_error_code;

typedef enum {
    LINK_DEC_NONE = 0,     /* need more bytes */
    LINK_DEC_FRAME = 1,    /* one good frame in *out */
    LINK_DEC_CRC = 2,      /* a frame with a wrong CRC was dropped */
    LINK_DEC_COBS = 3,     /* a frame with invalid COBS encoding was dropped */
    LINK_DEC_OVERFLOW = 4, /* a frame longer than LINK_MAX_ENCODED was dropped */
    LINK_DEC_SHORT = 5     /* a frame shorter than header + crc was dropped */
} link_dec_status;

typedef enum {
    LINK_SEQ_NEW = 0,        /* process the request, then link_session_store_reply */
    LINK_SEQ_REPEAT = 1,     /* already processed: resend the cached reply */
    LINK_SEQ_GAP = 2,        /* a request is missing before it: send RESYNC */
    LINK_SEQ_NO_SESSION = 3, /* no HELLO yet: send ERROR(LINK_E_NO_SESSION) */
    LINK_SEQ_REFUSED = 4     /* HELLO of another protocol version: send ERROR(LINK_E_VERSION); no session */
} link_seq_class;

typedef struct {
    uint8_t type;
    uint16_t seq;
    uint16_t len; /* payload bytes */
    uint8_t payload[1032];
} link_frame;

typedef struct {
    uint8_t buf[1046]; /* encoded bytes since the last delimiter */
    uint32_t len;
    uint8_t overflow;
    uint32_t frames, crc_errors, cobs_errors, overflows, shorts;
} link_decoder;

#define LINK_MEMBER_(x, kind, name)   LINK_CT_##kind name;
#define LINK_ARRAY_(x, kind, name, n) LINK_CT_##kind name[n];
#define LINK_STRUCT_(member, type, fields)   \
    typedef struct {                         \
        fields(LINK_MEMBER_, LINK_ARRAY_, ~) \
    } type;
LINK_BODIES(LINK_STRUCT_)

#define LINK_UNION_(member, type, fields) type member;
typedef struct {
    uint8_t type; /* link_type */
    uint16_t seq;
    union {
        LINK_BODIES(LINK_UNION_)
    } u;
} link_msg;

typedef enum {
    LINK_K_U8,
    LINK_K_U16,
    LINK_K_U32,
    LINK_K_U64,
    LINK_K_I32,
    LINK_K_F64,
    LINK_K_BOOL,
    LINK_K_BYTES,
    LINK_K_TEXT,
    LINK_K_LEN,
    LINK_K_RLEN,
    LINK_K_DATA
} link_kind;

/* One field of a body: the host iterates these (name = the struct member). */
typedef struct {
    const char *name;
    uint8_t kind;    /* link_kind */
    uint16_t count;  /* array length; 1 for a scalar */
    uint16_t offset; /* offsetof in the body struct */
} link_field;

typedef struct {
    const char *member; /* of link_msg.u; "" for an empty body */
    const link_field *fields;
    uint8_t nfields;
} link_body;

typedef struct {
    uint8_t active;
    uint32_t nonce; /* of the HELLO that opened the session */
    uint16_t hello_seq;
    uint16_t expected;  /* next new seq */
    uint16_t reply_len; /* cached encoded reply to seq expected-1 */
    uint8_t reply[1046];
} link_session;

/* --- checks (crc.c; the SHA-256 is the trajectory format's, firmware/traj.h) --- */
uint32_t link_crc32(const uint8_t *data, size_t len);
uint32_t link_crc32_update(uint32_t crc, const uint8_t *data, size_t len); /* start with 0 */

/* --- COBS and frames (frame.c) --- */
/* Encoded length, or 0 if it does not fit in cap. */
size_t link_cobs_encode(const uint8_t *in, size_t len, uint8_t *out, size_t cap);
/* Decoded length, or -1 on invalid input or if it does not fit in cap. */
long link_cobs_decode(const uint8_t *in, size_t len, uint8_t *out, size_t cap);
/* One complete wire frame (with both delimiters); 0 if payload too long or cap too small. */
size_t link_frame_encode(uint8_t type, uint16_t seq, const uint8_t *payload, size_t len, uint8_t *out, size_t cap);
void link_decoder_init(link_decoder *d);
/* Consumes bytes from data until one frame completes (or is dropped); *used
 * gets the bytes consumed. Returns a link_dec_status; LINK_DEC_NONE means all
 * of data was consumed without finishing a frame. */
int link_decoder_feed(link_decoder *d, const uint8_t *data, size_t len, size_t *used, link_frame *out);

/* --- messages (msg.c) --- */
/* Payload of m in out; its length, or -1 if m is not encodable (unknown type, bad len). */
long link_msg_encode_payload(const link_msg *m, uint8_t *out, size_t cap);
/* The whole wire frame of m; 0 on error. */
size_t link_msg_encode(const link_msg *m, uint8_t *out, size_t cap);
/* Parses a frame into m. 0 on success, LINK_E_BAD_MSG if the body is malformed. */
int link_msg_decode(const link_frame *f, link_msg *m);
/* Short constant name of a type / error code (never NULL). */
const char *link_type_name(int type);
/* The body of a frame type, NULL for an unknown type. */
const link_body *link_body_of(int type);
const char *link_error_name(int code);
/* What a commit stage (link_stage, IN_PROGRESS's `stage`) is doing, in words (never NULL). */
const char *link_stage_name(int stage);

/* --- sequencing on the firmware side (session.c) --- */
void link_session_init(link_session *s);
/* Classifies a decoded request; a HELLO with a new nonce (or new seq) opens a
 * new session (the caller aborts whatever the old one left half done). A
 * HELLO of another protocol version closes any session and opens none. */
int link_session_classify(link_session *s, const link_msg *m);
/* After processing a NEW request: advance and cache the encoded reply. A request whose work goes on
 * after it was classified (answered IN_PROGRESS meanwhile) calls this once the work is done. */
void link_session_store_reply(link_session *s, const uint8_t *frame, size_t len);
/* cffi:end */

#endif /* LINK_H */
