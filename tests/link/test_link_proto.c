/* test_link_proto.c - unit tests of shared/link: CRC-32, SHA-256, COBS, frames, decoder resync, messages, sequencing. */
#include <string.h>

#include "../../shared/link/link.h"
#include "../../firmware/traj.h"
#include "ctest.h"

CTEST_STATE;

static void test_checks(void)
{
    CHECK(link_crc32((const uint8_t *)"123456789", 9) == 0xCBF43926u); /* the CRC-32 check value */
    CHECK(link_crc32(NULL, 0) == 0);
    uint32_t part = link_crc32_update(0, (const uint8_t *)"1234", 4);
    CHECK(link_crc32_update(part, (const uint8_t *)"56789", 5) == 0xCBF43926u);
    static const uint8_t abc[32] = {0xba, 0x78, 0x16, 0xbf, 0x8f, 0x01, 0xcf, 0xea, 0x41, 0x41, 0x40,
                                    0xde, 0x5d, 0xae, 0x22, 0x23, 0xb0, 0x03, 0x61, 0xa3, 0x96, 0x17,
                                    0x7a, 0x9c, 0xb4, 0x10, 0xff, 0x61, 0xf2, 0x00, 0x15, 0xad};
    static const uint8_t empty[32] = {0xe3, 0xb0, 0xc4, 0x42, 0x98, 0xfc, 0x1c, 0x14, 0x9a, 0xfb, 0xf4,
                                      0xc8, 0x99, 0x6f, 0xb9, 0x24, 0x27, 0xae, 0x41, 0xe4, 0x64, 0x9b,
                                      0x93, 0x4c, 0xa4, 0x95, 0x99, 0x1b, 0x78, 0x52, 0xb8, 0x55};
    uint8_t d[32];
    traj_sha256_ctx s;
    traj_sha256_init(&s);
    traj_sha256_update(&s, (const uint8_t *)"abc", 3);
    traj_sha256_final(&s, d);
    CHECK(memcmp(d, abc, 32) == 0);
    traj_sha256_init(&s);
    traj_sha256_final(&s, d);
    CHECK(memcmp(d, empty, 32) == 0);
    /* 1,000,000 x 'a' fed in odd pieces: FIPS 180-2 appendix B.3 */
    static const uint8_t million[32] = {0xcd, 0xc7, 0x6e, 0x5c, 0x99, 0x14, 0xfb, 0x92, 0x81, 0xa1, 0xc7,
                                        0xe2, 0x84, 0xd7, 0x3e, 0x67, 0xf1, 0x80, 0x9a, 0x48, 0xa4, 0x97,
                                        0x20, 0x0e, 0x04, 0x6d, 0x39, 0xcc, 0xc7, 0x11, 0x2c, 0xd0};
    uint8_t a[997];
    memset(a, 'a', sizeof a);
    traj_sha256_init(&s);
    size_t left = 1000000;
    while (left) {
        size_t k = left < sizeof a ? left : sizeof a;
        traj_sha256_update(&s, a, k);
        left -= k;
    }
    traj_sha256_final(&s, d);
    CHECK(memcmp(d, million, 32) == 0);
}

static void cobs_roundtrip(const uint8_t *in, size_t n)
{
    uint8_t enc[1200], dec[1200];
    size_t e = link_cobs_encode(in, n, enc, sizeof enc);
    CHECK(e > 0 && e <= n + n / 254 + 1);
    CHECK(memchr(enc, 0, e) == NULL);
    long d = link_cobs_decode(enc, e, dec, sizeof dec);
    CHECK(d == (long)n);
    CHECK(n == 0 || memcmp(in, dec, n) == 0);
}

static void test_cobs(void)
{
    uint8_t buf[1100];
    memset(buf, 0, sizeof buf);
    cobs_roundtrip(buf, 0);
    cobs_roundtrip(buf, 1);
    cobs_roundtrip(buf, 1000);
    for (size_t i = 0; i < sizeof buf; i++)
        buf[i] = (uint8_t)(1 + i % 255);
    for (size_t n = 250; n < 260; n++)
        cobs_roundtrip(buf, n); /* around the 254-byte block boundary */
    cobs_roundtrip(buf, 508);
    cobs_roundtrip(buf, 1039);
    /* too small an output buffer is refused, never overrun */
    uint8_t small[10];
    CHECK(link_cobs_encode(buf, 20, small, sizeof small) == 0);
    /* invalid encodings are rejected */
    const uint8_t bad1[] = {0x05, 0x01, 0x02}; /* block runs past the end */
    const uint8_t bad2[] = {0x02, 0x00, 0x01}; /* zero inside */
    uint8_t out[16];
    CHECK(link_cobs_decode(bad1, sizeof bad1, out, sizeof out) < 0);
    CHECK(link_cobs_decode(bad2, sizeof bad2, out, sizeof out) < 0);
}

static int feed_all(link_decoder *d, const uint8_t *p, size_t n, link_frame *f, int *errors)
{
    int frames = 0;
    size_t off = 0;
    while (off < n) {
        size_t used = 0;
        int st = link_decoder_feed(d, p + off, n - off, &used, f);
        off += used;
        if (st == LINK_DEC_FRAME)
            frames++;
        else if (st != LINK_DEC_NONE)
            (*errors)++;
    }
    return frames;
}

static void test_frames(void)
{
    uint8_t payload[LINK_MAX_PAYLOAD], wire[3 * LINK_MAX_ENCODED];
    for (size_t i = 0; i < sizeof payload; i++)
        payload[i] = (uint8_t)(i * 7);
    size_t n = link_frame_encode(0x04, 0xBEEF, payload, sizeof payload, wire, LINK_MAX_ENCODED);
    CHECK(n > 0 && n <= LINK_MAX_ENCODED);
    CHECK(link_frame_encode(0x04, 1, payload, sizeof payload + 1, wire, sizeof wire) == 0);
    link_decoder d;
    link_frame f;
    link_decoder_init(&d);
    int errors = 0;
    CHECK(feed_all(&d, wire, n, &f, &errors) == 1 && errors == 0);
    CHECK(f.type == 0x04 && f.seq == 0xBEEF && f.len == LINK_MAX_PAYLOAD);
    CHECK(memcmp(f.payload, payload, f.len) == 0);
    /* every single-bit flip is caught (CRC or COBS), nothing is delivered */
    int undetected = 0;
    for (size_t bit = 8; bit < (n - 1) * 8; bit += 13) {
        uint8_t copy[LINK_MAX_ENCODED];
        memcpy(copy, wire, n);
        copy[bit / 8] ^= (uint8_t)(1u << (bit % 8));
        link_decoder_init(&d);
        errors = 0;
        if (feed_all(&d, copy, n, &f, &errors) > 0) undetected++; /* any frame out of a damaged one is a miss */
    }
    CHECK(undetected == 0);
    /* garbage, a truncated frame and an oversized run before a good frame: the good one still comes out */
    size_t m = 0;
    const uint8_t junk[] = {0x13, 0x37, 0x00, 0xFF, 0xFF};
    memcpy(wire, junk, sizeof junk);
    m += sizeof junk;
    size_t k = link_frame_encode(0x02, 7, NULL, 0, wire + m, LINK_MAX_ENCODED);
    m += k - 3; /* truncated: loses its CRC tail and delimiter */
    memset(wire + m, 0x55, LINK_MAX_ENCODED + 10);
    m += LINK_MAX_ENCODED + 10;
    m += link_frame_encode(0x02, 8, NULL, 0, wire + m, LINK_MAX_ENCODED);
    link_decoder_init(&d);
    errors = 0;
    CHECK(feed_all(&d, wire, m, &f, &errors) == 1);
    CHECK(f.seq == 8 && errors >= 2 && d.overflows == 1);
}

static void roundtrip(link_msg *m)
{
    uint8_t wire[LINK_MAX_ENCODED];
    size_t n = link_msg_encode(m, wire, sizeof wire);
    CHECK(n > 0);
    link_decoder d;
    link_frame f;
    link_msg back;
    link_decoder_init(&d);
    int errors = 0;
    CHECK(feed_all(&d, wire, n, &f, &errors) == 1);
    CHECK(link_msg_decode(&f, &back) == 0);
    uint8_t p1[LINK_MAX_PAYLOAD], p2[LINK_MAX_PAYLOAD];
    long a = link_msg_encode_payload(m, p1, sizeof p1), b = link_msg_encode_payload(&back, p2, sizeof p2);
    CHECK(a >= 0 && a == b && memcmp(p1, p2, (size_t)a) == 0);
    CHECK(back.type == m->type && back.seq == m->seq);
    /* one byte more or less is malformed */
    if (f.len > 0) {
        f.len--;
        CHECK(link_msg_decode(&f, &back) == LINK_E_BAD_MSG);
    }
    f.len = (uint16_t)(a + 1);
    if (f.len <= LINK_MAX_PAYLOAD) CHECK(link_msg_decode(&f, &back) == LINK_E_BAD_MSG);
}

static void test_messages(void)
{
    link_msg m;
    memset(&m, 0, sizeof m);
    m.type = LINK_T_HELLO;
    m.seq = 65535;
    m.u.hello.version = LINK_PROTO_VERSION;
    m.u.hello.nonce = 0xDEADBEEF;
    roundtrip(&m);
    memset(&m, 0, sizeof m);
    m.type = LINK_T_HELLO_REPLY;
    m.u.hello_reply.version = 1;
    m.u.hello_reply.rate_hz = 500;
    m.u.hello_reply.joint_min[2] = -2.9;
    strcpy(m.u.hello_reply.fw_version, "ovf-fw 0.1.0");
    roundtrip(&m);
    memset(&m, 0, sizeof m);
    m.type = LINK_T_STATUS;
    m.u.status.traj_id = 0x0123456789ABCDEFull;
    m.u.status.has_traj = 1;
    m.u.status.tracking_error[1] = 1e-3;
    roundtrip(&m);
    m.u.status.has_traj = 2; /* booleans are 0/1 only */
    uint8_t wire[LINK_MAX_ENCODED];
    CHECK(link_msg_encode(&m, wire, sizeof wire) == 0);
    memset(&m, 0, sizeof m);
    m.type = LINK_T_UPLOAD_CHUNK;
    m.u.chunk.offset = 4096;
    m.u.chunk.len = LINK_CHUNK_MAX;
    memset(m.u.chunk.data, 0, LINK_CHUNK_MAX);
    roundtrip(&m);
    m.u.chunk.len = LINK_CHUNK_MAX + 1;
    CHECK(link_msg_encode(&m, wire, sizeof wire) == 0);
    memset(&m, 0, sizeof m);
    m.type = LINK_T_ERROR;
    m.u.error.code = LINK_E_BUSY;
    strcpy(m.u.error.text, "trajectory executing");
    roundtrip(&m);
    const int empties[] = {LINK_T_GET_STATUS, LINK_T_UPLOAD_ABORT, LINK_T_START, LINK_T_STOP,
                           LINK_T_RESET,      LINK_T_LOG_INFO,     LINK_T_OK};
    for (size_t i = 0; i < sizeof empties / sizeof empties[0]; i++) {
        memset(&m, 0, sizeof m);
        m.type = (uint8_t)empties[i];
        roundtrip(&m);
    }
    memset(&m, 0, sizeof m);
    m.type = LINK_T_LOG_INFO_REPLY;
    m.u.log_info.size = 123456;
    m.u.log_info.id = 7;
    m.u.log_info.complete = 1;
    roundtrip(&m);
    memset(&m, 0, sizeof m);
    m.type = LINK_T_LOG_READ;
    m.u.log_read.len = 0; /* zero-length reads are not a message */
    CHECK(link_msg_encode(&m, wire, sizeof wire) == 0);
    m.type = 0x7F;
    CHECK(link_msg_encode(&m, wire, sizeof wire) == 0);
    CHECK(strcmp(link_type_name(LINK_T_COMMITTED), "COMMITTED") == 0);
    CHECK(strcmp(link_type_name(0x7F), "UNKNOWN") == 0);
}

static void test_session(void)
{
    link_session s;
    link_session_init(&s);
    link_msg m;
    memset(&m, 0, sizeof m);
    m.type = LINK_T_GET_STATUS;
    m.seq = 10;
    CHECK(link_session_classify(&s, &m) == LINK_SEQ_NO_SESSION);
    m.type = LINK_T_HELLO;
    m.seq = 65535; /* wraps right after */
    m.u.hello.nonce = 42;
    m.u.hello.version = LINK_PROTO_VERSION + 1; /* another protocol version opens no session */
    CHECK(link_session_classify(&s, &m) == LINK_SEQ_REFUSED);
    m.type = LINK_T_START;
    m.seq = 0;
    CHECK(link_session_classify(&s, &m) == LINK_SEQ_NO_SESSION);
    m.type = LINK_T_HELLO;
    m.seq = 65535;
    m.u.hello.version = LINK_PROTO_VERSION;
    CHECK(link_session_classify(&s, &m) == LINK_SEQ_NEW);
    const uint8_t reply[] = {0, 1, 2, 0};
    link_session_store_reply(&s, reply, sizeof reply);
    CHECK(link_session_classify(&s, &m) == LINK_SEQ_REPEAT); /* retransmitted HELLO */
    m.type = LINK_T_START;
    m.seq = 0;
    CHECK(link_session_classify(&s, &m) == LINK_SEQ_NEW);
    link_session_store_reply(&s, reply, sizeof reply);
    CHECK(link_session_classify(&s, &m) == LINK_SEQ_REPEAT); /* a duplicate START is not started twice */
    m.seq = 2;
    CHECK(link_session_classify(&s, &m) == LINK_SEQ_GAP);
    CHECK(s.expected == 1);
    m.seq = 1;
    CHECK(link_session_classify(&s, &m) == LINK_SEQ_NEW);
    /* a new HELLO (new nonce) opens a new session at its own seq */
    m.type = LINK_T_HELLO;
    m.seq = 500;
    m.u.hello.nonce = 43;
    CHECK(link_session_classify(&s, &m) == LINK_SEQ_NEW && s.expected == 500);
    /* a refused HELLO closes the open session: nothing happens before a good HELLO */
    m.u.hello.version = 0;
    m.seq = 501;
    CHECK(link_session_classify(&s, &m) == LINK_SEQ_REFUSED);
    m.type = LINK_T_START;
    m.seq = 500;
    CHECK(link_session_classify(&s, &m) == LINK_SEQ_NO_SESSION);
}

int main(void)
{
    test_checks();
    test_cobs();
    test_frames();
    test_messages();
    test_session();
    return CTEST_END("test_link_proto");
}
