/* msg.c - encoding and strict parsing of every link message body (little-endian, fixed layouts). */
#include <string.h>

#include "link.h"

_Static_assert(sizeof(((link_chunk *)0)->data) == LINK_CHUNK_MAX, "chunk literal");
_Static_assert(LINK_MAX_PAYLOAD >= 4 + 2 + LINK_CHUNK_MAX, "payload fits a chunk");
_Static_assert(sizeof(((link_error *)0)->text) == LINK_TEXT_MAX, "text literal");
_Static_assert(sizeof(((link_hello_reply *)0)->fw_version) == LINK_VERSION_MAX, "version literal");
_Static_assert(sizeof(((link_status *)0)->traj_sha) == LINK_SHA_SIZE, "sha literal");
_Static_assert(sizeof(double) == 8, "IEEE double");

typedef struct {
    uint8_t *p;
    size_t cap, n;
    int bad;
} writer;

typedef struct {
    const uint8_t *p;
    size_t len, n;
    int bad;
} reader;

static void put(writer *w, const void *src, size_t k)
{
    if (w->bad || w->n + k > w->cap) {
        w->bad = 1;
        return;
    }
    if (k > 0)
        memcpy(w->p + w->n, src, k);
    w->n += k;
}

static void put_u8(writer *w, uint8_t v) { put(w, &v, 1); }

static void put_u16(writer *w, uint16_t v)
{
    uint8_t b[2] = {(uint8_t)v, (uint8_t)(v >> 8)};
    put(w, b, 2);
}

static void put_u32(writer *w, uint32_t v)
{
    uint8_t b[4] = {(uint8_t)v, (uint8_t)(v >> 8), (uint8_t)(v >> 16), (uint8_t)(v >> 24)};
    put(w, b, 4);
}

static void put_u64(writer *w, uint64_t v)
{
    put_u32(w, (uint32_t)v);
    put_u32(w, (uint32_t)(v >> 32));
}

static void put_f64(writer *w, double v)
{
    uint64_t u;
    uint8_t b[8];
    memcpy(&u, &v, 8);
    for (int i = 0; i < 8; i++)
        b[i] = (uint8_t)(u >> (8 * i));
    put(w, b, 8);
}

static void put_bool(writer *w, uint8_t v)
{
    if (v > 1)
        w->bad = 1;
    put_u8(w, v);
}

/* Length-prefixed text of at most max-1 bytes; the struct field must be NUL-terminated. */
static void put_text(writer *w, const char *s, size_t max)
{
    size_t k = strnlen(s, max);
    if (k >= max) {
        w->bad = 1;
        return;
    }
    put_u8(w, (uint8_t)k);
    put(w, s, k);
}

static const uint8_t *get(reader *r, size_t k)
{
    if (r->bad || r->n + k > r->len) {
        r->bad = 1;
        return NULL;
    }
    const uint8_t *at = r->p + r->n;
    r->n += k;
    return at;
}

static uint8_t get_u8(reader *r)
{
    const uint8_t *b = get(r, 1);
    return b ? b[0] : 0;
}

static uint16_t get_u16(reader *r)
{
    const uint8_t *b = get(r, 2);
    return b ? (uint16_t)(b[0] | b[1] << 8) : 0;
}

static uint32_t get_u32(reader *r)
{
    const uint8_t *b = get(r, 4);
    return b ? (uint32_t)b[0] | (uint32_t)b[1] << 8 | (uint32_t)b[2] << 16 | (uint32_t)b[3] << 24 : 0;
}

static uint64_t get_u64(reader *r)
{
    uint64_t lo = get_u32(r);
    return lo | (uint64_t)get_u32(r) << 32;
}

static double get_f64(reader *r)
{
    const uint8_t *b = get(r, 8);
    uint64_t u = 0;
    double v;
    if (b)
        for (int i = 0; i < 8; i++)
            u |= (uint64_t)b[i] << (8 * i);
    memcpy(&v, &u, 8);
    return v;
}

static uint8_t get_bool(reader *r)
{
    uint8_t v = get_u8(r);
    if (v > 1)
        r->bad = 1;
    return v;
}

static void get_bytes(reader *r, void *dst, size_t k)
{
    const uint8_t *b = get(r, k);
    if (b)
        memcpy(dst, b, k);
}

static void get_text(reader *r, char *dst, size_t max)
{
    uint8_t k = get_u8(r);
    memset(dst, 0, max);
    if (k >= max) {
        r->bad = 1;
        return;
    }
    const uint8_t *b = get(r, k);
    if (!b)
        return;
    if (memchr(b, 0, k) != NULL)
        r->bad = 1;
    memcpy(dst, b, k);
}

long link_msg_encode_payload(const link_msg *m, uint8_t *out, size_t cap)
{
    writer w = {out, cap < LINK_MAX_PAYLOAD ? cap : LINK_MAX_PAYLOAD, 0, 0};
    switch (m->type) {
    case LINK_T_HELLO:
        put_u16(&w, m->u.hello.version);
        put_u32(&w, m->u.hello.nonce);
        break;
    case LINK_T_HELLO_REPLY: {
        const link_hello_reply *h = &m->u.hello_reply;
        put_u16(&w, h->version);
        put_u16(&w, h->chunk_max);
        put_u8(&w, h->window);
        put_u32(&w, h->max_traj_bytes);
        put_u32(&w, h->rate_hz);
        for (int i = 0; i < 3; i++)
            put_f64(&w, h->joint_min[i]);
        for (int i = 0; i < 3; i++)
            put_f64(&w, h->joint_max[i]);
        for (int i = 0; i < 3; i++)
            put_f64(&w, h->joint_vmax[i]);
        put_text(&w, h->fw_version, sizeof h->fw_version);
        break;
    }
    case LINK_T_GET_STATUS:
    case LINK_T_UPLOAD_ABORT:
    case LINK_T_START:
    case LINK_T_STOP:
    case LINK_T_RESET:
    case LINK_T_LOG_INFO:
    case LINK_T_OK:
        break;
    case LINK_T_STATUS: {
        const link_status *s = &m->u.status;
        put_u8(&w, s->state);
        put_u32(&w, s->faults);
        put_u32(&w, s->first_fault);
        put_u32(&w, s->fault_node);
        put_u32(&w, s->fault_code);
        put_u32(&w, s->rate_hz);
        put_u64(&w, s->cycles);
        put_u64(&w, s->overruns);
        put_u32(&w, s->max_late_us);
        put_u32(&w, s->run_id);
        put_u32(&w, s->sample_index);
        put_u32(&w, (uint32_t)s->cmd_result);
        put_bool(&w, s->has_traj);
        put_u64(&w, s->traj_id);
        put_u32(&w, s->traj_samples);
        put_u32(&w, s->traj_rate_hz);
        put(&w, s->traj_sha, LINK_SHA_SIZE);
        for (int i = 0; i < 3; i++)
            put_f64(&w, s->tracking_error[i]);
        put_u32(&w, s->vision_age_ms);
        put_bool(&w, s->upload_active);
        put_u32(&w, s->upload_received);
        break;
    }
    case LINK_T_UPLOAD_BEGIN:
        put_u32(&w, m->u.begin.size);
        put(&w, m->u.begin.sha, LINK_SHA_SIZE);
        break;
    case LINK_T_UPLOAD_CHUNK:
    case LINK_T_DATA:
        if (m->u.chunk.len > LINK_CHUNK_MAX)
            return -1;
        put_u32(&w, m->u.chunk.offset);
        put_u16(&w, m->u.chunk.len);
        put(&w, m->u.chunk.data, m->u.chunk.len);
        break;
    case LINK_T_UPLOAD_COMMIT:
        put(&w, m->u.commit.sha, LINK_SHA_SIZE);
        break;
    case LINK_T_COMMITTED:
        put_u64(&w, m->u.committed.id);
        put_u32(&w, m->u.committed.bytes);
        put(&w, m->u.committed.sha, LINK_SHA_SIZE);
        break;
    case LINK_T_ERROR:
        put_u16(&w, m->u.error.code);
        put_text(&w, m->u.error.text, sizeof m->u.error.text);
        break;
    case LINK_T_LOG_INFO_REPLY:
        put_u32(&w, m->u.log_info.size);
        put_u64(&w, m->u.log_info.id);
        put_bool(&w, m->u.log_info.complete);
        break;
    case LINK_T_LOG_READ:
        if (m->u.log_read.len == 0 || m->u.log_read.len > LINK_CHUNK_MAX)
            return -1;
        put_u32(&w, m->u.log_read.offset);
        put_u16(&w, m->u.log_read.len);
        break;
    case LINK_T_RESYNC:
        put_u16(&w, m->u.resync.expected);
        break;
    default:
        return -1;
    }
    return w.bad ? -1 : (long)w.n;
}

size_t link_msg_encode(const link_msg *m, uint8_t *out, size_t cap)
{
    uint8_t payload[LINK_MAX_PAYLOAD];
    long n = link_msg_encode_payload(m, payload, sizeof payload);
    if (n < 0)
        return 0;
    return link_frame_encode(m->type, m->seq, payload, (size_t)n, out, cap);
}

int link_msg_decode(const link_frame *f, link_msg *m)
{
    reader r = {f->payload, f->len, 0, 0};
    if (f->len > LINK_MAX_PAYLOAD)
        return LINK_E_BAD_MSG;
    memset(m, 0, sizeof *m);
    m->type = f->type;
    m->seq = f->seq;
    switch (f->type) {
    case LINK_T_HELLO:
        m->u.hello.version = get_u16(&r);
        m->u.hello.nonce = get_u32(&r);
        break;
    case LINK_T_HELLO_REPLY: {
        link_hello_reply *h = &m->u.hello_reply;
        h->version = get_u16(&r);
        h->chunk_max = get_u16(&r);
        h->window = get_u8(&r);
        h->max_traj_bytes = get_u32(&r);
        h->rate_hz = get_u32(&r);
        for (int i = 0; i < 3; i++)
            h->joint_min[i] = get_f64(&r);
        for (int i = 0; i < 3; i++)
            h->joint_max[i] = get_f64(&r);
        for (int i = 0; i < 3; i++)
            h->joint_vmax[i] = get_f64(&r);
        get_text(&r, h->fw_version, sizeof h->fw_version);
        break;
    }
    case LINK_T_GET_STATUS:
    case LINK_T_UPLOAD_ABORT:
    case LINK_T_START:
    case LINK_T_STOP:
    case LINK_T_RESET:
    case LINK_T_LOG_INFO:
    case LINK_T_OK:
        break;
    case LINK_T_STATUS: {
        link_status *s = &m->u.status;
        s->state = get_u8(&r);
        s->faults = get_u32(&r);
        s->first_fault = get_u32(&r);
        s->fault_node = get_u32(&r);
        s->fault_code = get_u32(&r);
        s->rate_hz = get_u32(&r);
        s->cycles = get_u64(&r);
        s->overruns = get_u64(&r);
        s->max_late_us = get_u32(&r);
        s->run_id = get_u32(&r);
        s->sample_index = get_u32(&r);
        s->cmd_result = (int32_t)get_u32(&r);
        s->has_traj = get_bool(&r);
        s->traj_id = get_u64(&r);
        s->traj_samples = get_u32(&r);
        s->traj_rate_hz = get_u32(&r);
        get_bytes(&r, s->traj_sha, LINK_SHA_SIZE);
        for (int i = 0; i < 3; i++)
            s->tracking_error[i] = get_f64(&r);
        s->vision_age_ms = get_u32(&r);
        s->upload_active = get_bool(&r);
        s->upload_received = get_u32(&r);
        break;
    }
    case LINK_T_UPLOAD_BEGIN:
        m->u.begin.size = get_u32(&r);
        get_bytes(&r, m->u.begin.sha, LINK_SHA_SIZE);
        break;
    case LINK_T_UPLOAD_CHUNK:
    case LINK_T_DATA:
        m->u.chunk.offset = get_u32(&r);
        m->u.chunk.len = get_u16(&r);
        if (m->u.chunk.len > LINK_CHUNK_MAX)
            return LINK_E_BAD_MSG;
        get_bytes(&r, m->u.chunk.data, m->u.chunk.len);
        break;
    case LINK_T_UPLOAD_COMMIT:
        get_bytes(&r, m->u.commit.sha, LINK_SHA_SIZE);
        break;
    case LINK_T_COMMITTED:
        m->u.committed.id = get_u64(&r);
        m->u.committed.bytes = get_u32(&r);
        get_bytes(&r, m->u.committed.sha, LINK_SHA_SIZE);
        break;
    case LINK_T_ERROR:
        m->u.error.code = get_u16(&r);
        get_text(&r, m->u.error.text, sizeof m->u.error.text);
        break;
    case LINK_T_LOG_INFO_REPLY:
        m->u.log_info.size = get_u32(&r);
        m->u.log_info.id = get_u64(&r);
        m->u.log_info.complete = get_bool(&r);
        break;
    case LINK_T_LOG_READ:
        m->u.log_read.offset = get_u32(&r);
        m->u.log_read.len = get_u16(&r);
        if (m->u.log_read.len == 0 || m->u.log_read.len > LINK_CHUNK_MAX)
            return LINK_E_BAD_MSG;
        break;
    case LINK_T_RESYNC:
        m->u.resync.expected = get_u16(&r);
        break;
    default:
        return LINK_E_BAD_MSG;
    }
    if (r.bad || r.n != r.len)
        return LINK_E_BAD_MSG;
    return 0;
}

const char *link_type_name(int type)
{
    switch (type) {
    case LINK_T_HELLO: return "HELLO";
    case LINK_T_GET_STATUS: return "GET_STATUS";
    case LINK_T_UPLOAD_BEGIN: return "UPLOAD_BEGIN";
    case LINK_T_UPLOAD_CHUNK: return "UPLOAD_CHUNK";
    case LINK_T_UPLOAD_COMMIT: return "UPLOAD_COMMIT";
    case LINK_T_UPLOAD_ABORT: return "UPLOAD_ABORT";
    case LINK_T_START: return "START";
    case LINK_T_STOP: return "STOP";
    case LINK_T_RESET: return "RESET";
    case LINK_T_LOG_INFO: return "LOG_INFO";
    case LINK_T_LOG_READ: return "LOG_READ";
    case LINK_T_HELLO_REPLY: return "HELLO_REPLY";
    case LINK_T_STATUS: return "STATUS";
    case LINK_T_OK: return "OK";
    case LINK_T_COMMITTED: return "COMMITTED";
    case LINK_T_ERROR: return "ERROR";
    case LINK_T_LOG_INFO_REPLY: return "LOG_INFO_REPLY";
    case LINK_T_DATA: return "DATA";
    case LINK_T_RESYNC: return "RESYNC";
    default: return "UNKNOWN";
    }
}

const char *link_error_name(int code)
{
    switch (code) {
    case LINK_E_NONE: return "none";
    case LINK_E_VERSION: return "protocol version not supported";
    case LINK_E_NO_SESSION: return "no session (HELLO first)";
    case LINK_E_BAD_MSG: return "malformed or unknown message";
    case LINK_E_BUSY: return "trajectory executing";
    case LINK_E_TOO_LARGE: return "trajectory too large";
    case LINK_E_NO_UPLOAD: return "no upload in progress";
    case LINK_E_OFFSET: return "chunk out of order";
    case LINK_E_INCOMPLETE: return "upload incomplete";
    case LINK_E_HASH: return "SHA-256 mismatch";
    case LINK_E_INVALID: return "trajectory rejected by firmware validation";
    case LINK_E_IO: return "storage error";
    case LINK_E_STATE: return "not possible in the current state";
    case LINK_E_NO_LOG: return "no telemetry log";
    case LINK_E_RANGE: return "read beyond end of log";
    default: return "unknown error";
    }
}
