/* msg.c - encoding and strict parsing of every link message body (little-endian, fixed layouts). */
#include <stddef.h>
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
    if (k > 0) memcpy(w->p + w->n, src, k);
    w->n += k;
}

/* v as `size` little-endian bytes. */
static void put_le(writer *w, uint64_t v, size_t size)
{
    uint8_t b[8];
    for (size_t i = 0; i < size; i++)
        b[i] = (uint8_t)(v >> (8 * i));
    put(w, b, size);
}

/* Length-prefixed text of at most max-1 bytes; the struct field must be NUL-terminated. */
static void put_text(writer *w, const char *s, size_t max)
{
    size_t k = strnlen(s, max);
    if (k >= max) {
        w->bad = 1;
        return;
    }
    put_le(w, k, 1);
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

static uint64_t get_le(reader *r, size_t size)
{
    const uint8_t *b = get(r, size);
    uint64_t v = 0;
    if (b)
        for (size_t i = 0; i < size; i++)
            v |= (uint64_t)b[i] << (8 * i);
    return v;
}

static void get_bytes(reader *r, void *dst, size_t k)
{
    const uint8_t *b = get(r, k);
    if (b) memcpy(dst, b, k);
}

static void get_text(reader *r, char *dst, size_t max)
{
    size_t k = (size_t)get_le(r, 1);
    memset(dst, 0, max);
    if (k >= max) {
        r->bad = 1;
        return;
    }
    const uint8_t *b = get(r, k);
    if (!b) return;
    if (memchr(b, 0, k) != NULL) r->bad = 1;
    memcpy(dst, b, k);
}

/* The field tables and body descriptors, generated from LINK_BODIES (link.h). */
#define FIELD_S_(x, kind, name)       {#name, LINK_K_##kind, 1, (uint16_t)offsetof(x, name)},
#define FIELD_A_(x, kind, name, n)    {#name, LINK_K_##kind, n, (uint16_t)offsetof(x, name)},
#define FIELDS_(member, type, fields) static const link_field fields_##member[] = {fields(FIELD_S_, FIELD_A_, type)};
LINK_BODIES(FIELDS_)
#define BODY_(member, type, fields) \
    static const link_body body_##member = {#member, fields_##member, sizeof fields_##member / sizeof(link_field)};
LINK_BODIES(BODY_)
static const link_body body_none = {"", NULL, 0};

const link_body *link_body_of(int type)
{
    switch (type) {
#define BODY_CASE_(NAME, code, body) \
    case code:                       \
        return &body_##body;
        LINK_TYPES(BODY_CASE_)
    default:
        return NULL;
    }
}

/* Bytes of one element of a scalar kind (on the wire and in the struct). */
static const uint8_t kind_size[] = {
    [LINK_K_U8] = 1,  [LINK_K_U16] = 2,  [LINK_K_U32] = 4, [LINK_K_U64] = 8,  [LINK_K_I32] = 4,
    [LINK_K_F64] = 8, [LINK_K_BOOL] = 1, [LINK_K_LEN] = 2, [LINK_K_RLEN] = 2,
};

static int in_range(uint8_t kind, uint64_t v)
{
    switch (kind) {
    case LINK_K_BOOL:
        return v <= 1;
    case LINK_K_LEN:
        return v <= LINK_CHUNK_MAX;
    case LINK_K_RLEN:
        return v >= 1 && v <= LINK_CHUNK_MAX;
    default:
        return 1;
    }
}

/* The bit pattern of a struct member of `size` bytes (integers and doubles alike). */
static uint64_t load(const uint8_t *p, size_t size)
{
    uint8_t u8;
    uint16_t u16;
    uint32_t u32;
    uint64_t u64;
    switch (size) {
    case 1:
        memcpy(&u8, p, 1);
        return u8;
    case 2:
        memcpy(&u16, p, 2);
        return u16;
    case 4:
        memcpy(&u32, p, 4);
        return u32;
    default:
        memcpy(&u64, p, 8);
        return u64;
    }
}

static void store(uint8_t *p, size_t size, uint64_t v)
{
    uint8_t u8 = (uint8_t)v;
    uint16_t u16 = (uint16_t)v;
    uint32_t u32 = (uint32_t)v;
    switch (size) {
    case 1:
        memcpy(p, &u8, 1);
        break;
    case 2:
        memcpy(p, &u16, 2);
        break;
    case 4:
        memcpy(p, &u32, 4);
        break;
    default:
        memcpy(p, &v, 8);
        break;
    }
}

long link_msg_encode_payload(const link_msg *m, uint8_t *out, size_t cap)
{
    const link_body *b = link_body_of(m->type);
    if (b == NULL) return -1;
    writer w = {out, cap < LINK_MAX_PAYLOAD ? cap : LINK_MAX_PAYLOAD, 0, 0};
    const uint8_t *base = (const uint8_t *)&m->u;
    size_t len = 0; /* of the last LEN field: the DATA bytes after it */
    for (uint8_t i = 0; i < b->nfields; i++) {
        const link_field *f = &b->fields[i];
        const uint8_t *p = base + f->offset;
        switch (f->kind) {
        case LINK_K_BYTES:
            put(&w, p, f->count);
            break;
        case LINK_K_DATA:
            put(&w, p, len);
            break;
        case LINK_K_TEXT:
            put_text(&w, (const char *)p, f->count);
            break;
        default:
            for (size_t k = 0, sz = kind_size[f->kind]; k < f->count; k++) {
                uint64_t v = load(p + k * sz, sz);
                if (!in_range(f->kind, v)) return -1;
                put_le(&w, v, sz);
                len = (size_t)v;
            }
        }
    }
    return w.bad ? -1 : (long)w.n;
}

size_t link_msg_encode(const link_msg *m, uint8_t *out, size_t cap)
{
    uint8_t payload[LINK_MAX_PAYLOAD];
    long n = link_msg_encode_payload(m, payload, sizeof payload);
    if (n < 0) return 0;
    return link_frame_encode(m->type, m->seq, payload, (size_t)n, out, cap);
}

int link_msg_decode(const link_frame *f, link_msg *m)
{
    reader r = {f->payload, f->len, 0, 0};
    if (f->len > LINK_MAX_PAYLOAD) return LINK_E_BAD_MSG;
    memset(m, 0, sizeof *m);
    m->type = f->type;
    m->seq = f->seq;
    const link_body *b = link_body_of(f->type);
    if (b == NULL) return LINK_E_BAD_MSG;
    uint8_t *base = (uint8_t *)&m->u;
    size_t len = 0;
    for (uint8_t i = 0; i < b->nfields; i++) {
        const link_field *fd = &b->fields[i];
        uint8_t *p = base + fd->offset;
        switch (fd->kind) {
        case LINK_K_BYTES:
            get_bytes(&r, p, fd->count);
            break;
        case LINK_K_DATA:
            get_bytes(&r, p, len);
            break;
        case LINK_K_TEXT:
            get_text(&r, (char *)p, fd->count);
            break;
        default:
            for (size_t k = 0, sz = kind_size[fd->kind]; k < fd->count; k++) {
                uint64_t v = get_le(&r, sz);
                if (!in_range(fd->kind, v)) return LINK_E_BAD_MSG; /* before a LEN beyond the buffer is used */
                store(p + k * sz, sz, v);
                len = (size_t)v;
            }
        }
    }
    if (r.bad || r.n != r.len) return LINK_E_BAD_MSG;
    return 0;
}

const char *link_type_name(int type)
{
    switch (type) {
#define TYPE_NAME_(NAME, code, body) \
    case code:                       \
        return #NAME;
        LINK_TYPES(TYPE_NAME_)
    default:
        return "UNKNOWN";
    }
}

const char *link_stage_name(int stage)
{
    switch (stage) {
#define STAGE_NAME_(NAME, code, text) \
    case code:                        \
        return text;
        LINK_STAGES(STAGE_NAME_)
    default:
        return "working";
    }
}

const char *link_error_name(int code)
{
    switch (code) {
    case LINK_E_NONE:
        return "none";
    case LINK_E_VERSION:
        return "protocol version not supported";
    case LINK_E_NO_SESSION:
        return "no session (HELLO first)";
    case LINK_E_BAD_MSG:
        return "malformed or unknown message";
    case LINK_E_BUSY:
        return "trajectory executing";
    case LINK_E_TOO_LARGE:
        return "trajectory too large";
    case LINK_E_NO_UPLOAD:
        return "no upload in progress";
    case LINK_E_OFFSET:
        return "chunk out of order";
    case LINK_E_INCOMPLETE:
        return "upload incomplete";
    case LINK_E_HASH:
        return "SHA-256 mismatch";
    case LINK_E_INVALID:
        return "trajectory rejected by firmware validation";
    case LINK_E_IO:
        return "storage error";
    case LINK_E_STATE:
        return "not possible in the current state";
    case LINK_E_NO_LOG:
        return "no telemetry log";
    case LINK_E_RANGE:
        return "read beyond end of log";
    default:
        return "unknown error";
    }
}
