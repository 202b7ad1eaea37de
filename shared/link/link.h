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
 * Everything between the cffi markers is parsed by cffi: plain declarations
 * only, enums instead of macros, literal array sizes. No heap, no globals.
 */

/* cffi:begin */
enum {
    LINK_PROTO_VERSION = 1,
    LINK_CHUNK_MAX = 1024,     /* trajectory / log bytes carried by one frame */
    LINK_MAX_PAYLOAD = 1032,   /* largest message body (chunk: offset + len + data) */
    LINK_HDR_SIZE = 3,         /* type, seq */
    LINK_CRC_SIZE = 4,
    LINK_MAX_RAW = 1039,       /* header + payload + crc */
    LINK_MAX_ENCODED = 1046,   /* leading 0 + COBS worst case (raw + raw/254 + 1) + trailing 0 */
    LINK_TEXT_MAX = 64,        /* error texts, including the terminating NUL */
    LINK_VERSION_MAX = 32,     /* firmware version string, including the NUL */
    LINK_SHA_SIZE = 32,        /* SHA-256 digest */
    LINK_WINDOW = 8            /* most requests a host may have outstanding */
};

typedef enum {
    /* requests, host -> firmware */
    LINK_T_HELLO = 0x01,        /* open a session; must be first; protocol version check */
    LINK_T_GET_STATUS = 0x02,
    LINK_T_UPLOAD_BEGIN = 0x03, /* size + SHA-256 of the trajectory file to follow */
    LINK_T_UPLOAD_CHUNK = 0x04, /* in-order bytes of it */
    LINK_T_UPLOAD_COMMIT = 0x05,/* validate + store atomically */
    LINK_T_UPLOAD_ABORT = 0x06,
    LINK_T_START = 0x07,        /* begin executing the stored trajectory */
    LINK_T_STOP = 0x08,         /* abort execution (motors safe) */
    LINK_T_RESET = 0x09,        /* clear latched faults */
    LINK_T_LOG_INFO = 0x0A,     /* size of the last run's telemetry log */
    LINK_T_LOG_READ = 0x0B,     /* one chunk of it */
    /* replies, firmware -> host */
    LINK_T_HELLO_REPLY = 0x81,
    LINK_T_STATUS = 0x82,
    LINK_T_OK = 0x83,
    LINK_T_COMMITTED = 0x84,
    LINK_T_ERROR = 0x85,
    LINK_T_LOG_INFO_REPLY = 0x86,
    LINK_T_DATA = 0x87,
    LINK_T_RESYNC = 0x88        /* request out of order: resend from `expected` */
} link_type;

typedef enum {
    LINK_E_NONE = 0,
    LINK_E_VERSION = 1,      /* protocol version not supported */
    LINK_E_NO_SESSION = 2,   /* request before HELLO (or after the firmware restarted) */
    LINK_E_BAD_MSG = 3,      /* unknown type or malformed body */
    LINK_E_BUSY = 4,         /* a trajectory is executing: cannot replace it */
    LINK_E_TOO_LARGE = 5,    /* larger than the firmware's maximum */
    LINK_E_NO_UPLOAD = 6,    /* chunk/commit without UPLOAD_BEGIN */
    LINK_E_OFFSET = 7,       /* chunk not at the next expected offset */
    LINK_E_INCOMPLETE = 8,   /* commit before all bytes arrived */
    LINK_E_HASH = 9,         /* SHA-256 of received bytes differs */
    LINK_E_INVALID = 10,     /* the firmware's own validation rejected the trajectory */
    LINK_E_IO = 11,          /* storage failed; previous trajectory kept */
    LINK_E_STATE = 12,       /* not possible in the current state (start without trajectory, fault latched...) */
    LINK_E_NO_LOG = 13,      /* no telemetry log available */
    LINK_E_RANGE = 14        /* read beyond the end of the log */
} link_error_code;

typedef enum {
    LINK_DEC_NONE = 0,       /* need more bytes */
    LINK_DEC_FRAME = 1,      /* one good frame in *out */
    LINK_DEC_CRC = 2,        /* a frame with a wrong CRC was dropped */
    LINK_DEC_COBS = 3,       /* a frame with invalid COBS encoding was dropped */
    LINK_DEC_OVERFLOW = 4,   /* a frame longer than LINK_MAX_ENCODED was dropped */
    LINK_DEC_SHORT = 5       /* a frame shorter than header + crc was dropped */
} link_dec_status;

typedef enum {
    LINK_SEQ_NEW = 0,        /* process the request, then link_session_store_reply */
    LINK_SEQ_REPEAT = 1,     /* already processed: resend the cached reply */
    LINK_SEQ_GAP = 2,        /* a request is missing before it: send RESYNC */
    LINK_SEQ_NO_SESSION = 3  /* no HELLO yet: send ERROR(LINK_E_NO_SESSION) */
} link_seq_class;

typedef enum {
    LINK_FW_BOOT = 0,        /* drives not yet all seen */
    LINK_FW_IDLE = 1,        /* trajectories may be replaced */
    LINK_FW_ENABLING = 2,
    LINK_FW_RUNNING = 3,     /* executing: no replacement */
    LINK_FW_HOLDING = 4,     /* trajectory ended, holding the final reference */
    LINK_FW_STOPPING = 5,
    LINK_FW_FAULT = 6,       /* fault latched until RESET */
    LINK_FW_SHUTDOWN = 7
} link_fw_state;

typedef struct {
    uint8_t type;
    uint16_t seq;
    uint16_t len;                       /* payload bytes */
    uint8_t payload[1032];
} link_frame;

typedef struct {
    uint8_t buf[1046];                  /* encoded bytes since the last delimiter */
    uint32_t len;
    uint8_t overflow;
    uint32_t frames, crc_errors, cobs_errors, overflows, shorts;
} link_decoder;

typedef struct { uint16_t version; uint32_t nonce; } link_hello;

typedef struct {
    uint16_t version;
    uint16_t chunk_max;
    uint8_t window;
    uint32_t max_traj_bytes;
    uint32_t rate_hz;                   /* control rate the trajectory must be sampled at */
    double joint_min[3];                /* rad */
    double joint_max[3];                /* rad */
    double joint_vmax[3];               /* rad/s */
    char fw_version[32];
} link_hello_reply;

typedef struct {
    uint8_t state;                      /* link_fw_state */
    uint32_t faults;                    /* latched fault bits (docs/firmware.md) */
    uint32_t first_fault;               /* the bit that latched first (0: none) */
    uint32_t fault_node;                /* CANopen node concerned (0: none) */
    uint32_t fault_code;                /* EMCY code, joint index, ... */
    uint32_t rate_hz;                   /* control rate */
    uint64_t cycles;
    uint64_t overruns;                  /* deadline overruns since start-up */
    uint32_t max_late_us;
    uint32_t run_id;                    /* current or last run (0: none) */
    uint32_t sample_index;              /* sample being tracked */
    int32_t cmd_result;                 /* result of the last command (firmware code) */
    uint8_t has_traj;
    uint64_t traj_id;                   /* traj_id() of the stored image (first 8 hash bytes, LE) */
    uint32_t traj_samples;
    uint32_t traj_rate_hz;
    uint8_t traj_sha[32];               /* the image's embedded SHA-256 (traj.h) */
    double tracking_error[3];           /* m, m, rad */
    uint32_t vision_age_ms;
    uint8_t upload_active;
    uint32_t upload_received;
} link_status;

typedef struct { uint32_t size; uint8_t sha[32]; } link_upload_begin;
typedef struct { uint32_t offset; uint16_t len; uint8_t data[1024]; } link_chunk;
typedef struct { uint8_t sha[32]; } link_commit;
typedef struct { uint64_t id; uint32_t bytes; uint8_t sha[32]; } link_committed;
typedef struct { uint16_t code; char text[64]; } link_error;
typedef struct { uint32_t size; uint64_t id; uint8_t complete; } link_log_info;  /* id: run id; complete: run ended */
typedef struct { uint32_t offset; uint16_t len; } link_log_read;
typedef struct { uint16_t expected; } link_resync;

typedef struct {
    uint8_t type;                       /* link_type */
    uint16_t seq;
    union {
        link_hello hello;
        link_hello_reply hello_reply;
        link_status status;
        link_upload_begin begin;
        link_chunk chunk;               /* UPLOAD_CHUNK and DATA */
        link_commit commit;
        link_committed committed;
        link_error error;
        link_log_info log_info;
        link_log_read log_read;
        link_resync resync;
    } u;
} link_msg;

typedef struct {
    uint8_t active;
    uint32_t nonce;                     /* of the HELLO that opened the session */
    uint16_t hello_seq;
    uint16_t expected;                  /* next new seq */
    uint16_t reply_len;                 /* cached encoded reply to seq expected-1 */
    uint8_t reply[1046];
} link_session;

/* --- checks (crc.c; the SHA-256 is the trajectory format's, firmware/traj.h) --- */
uint32_t link_crc32(const uint8_t *data, size_t len);
uint32_t link_crc32_update(uint32_t crc, const uint8_t *data, size_t len);  /* start with 0 */

/* --- COBS and frames (frame.c) --- */
/* Encoded length, or 0 if it does not fit in cap. */
size_t link_cobs_encode(const uint8_t *in, size_t len, uint8_t *out, size_t cap);
/* Decoded length, or -1 on invalid input or if it does not fit in cap. */
long link_cobs_decode(const uint8_t *in, size_t len, uint8_t *out, size_t cap);
/* One complete wire frame (with both delimiters); 0 if payload too long or cap too small. */
size_t link_frame_encode(uint8_t type, uint16_t seq, const uint8_t *payload, size_t len,
                         uint8_t *out, size_t cap);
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
const char *link_error_name(int code);

/* --- sequencing on the firmware side (session.c) --- */
void link_session_init(link_session *s);
/* Classifies a decoded request; a HELLO with a new nonce (or new seq) opens a
 * new session (the caller aborts whatever the old one left half done). */
int link_session_classify(link_session *s, const link_msg *m);
/* After processing a NEW request: advance and cache the encoded reply. */
void link_session_store_reply(link_session *s, const uint8_t *frame, size_t len);
/* cffi:end */

#endif /* LINK_H */
