/* test_fw_vision.c - vision UDP datagram: CRC-32, byte layout, parse rejections, stream resynchronisation, sender filter. */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include "ctest.h"
#include "seam.h"
#include "vision.h"

CTEST_STATE;

/* One datagram of a 100 Hz stream received at its own time (10 ms per step). */
static enum fw_vision_verdict offer(struct fw_vision_rx *rx, uint32_t seq, uint64_t ts_us, uint64_t now_ns)
{
    struct fw_vision_sample v = {seq, ts_us, {1, 0.5, 0}, {0.2, 0.7, 0}};
    return fw_vision_rx_offer(rx, &v, now_ns);
}

static void test_stream_order_and_restart(void)
{
    struct fw_vision_rx rx;
    memset(&rx, 0, sizeof rx);
    uint64_t now = 1000000000ull;
    uint32_t seq = 500;
    uint64_t ts = 77000000ull;
    for (int i = 0; i < 10; i++, seq++, ts += 10000, now += 10000000ull)
        CHECK(offer(&rx, seq, ts, now) == FW_VISION_ACCEPTED);
    /* lost datagrams: seq jumps by 5 over 50 ms, still the stream */
    seq += 4, ts += 40000, now += 40000000ull;
    CHECK(offer(&rx, seq, ts, now) == FW_VISION_ACCEPTED);
    /* replay, duplicate, frozen clock: rejected, the stream goes on undisturbed */
    CHECK(offer(&rx, seq - 3, ts - 30000, now) == FW_VISION_REJECTED);
    CHECK(offer(&rx, seq, ts, now) == FW_VISION_REJECTED);
    CHECK(offer(&rx, seq + 1, ts, now) == FW_VISION_REJECTED);
    /* one datagram far ahead (timestamp 2^64-1, or seq + 2^31-1) must not lock the stream out */
    CHECK(offer(&rx, seq + 1, UINT64_MAX, now) == FW_VISION_REJECTED);
    CHECK(offer(&rx, seq + 0x7FFFFFFFu, ts + 10000, now) == FW_VISION_REJECTED);
    seq++, ts += 10000, now += 10000000ull;
    CHECK(offer(&rx, seq, ts, now) == FW_VISION_ACCEPTED && rx.seq == seq && rx.restarts == 0);
    /* the vision system restarts: seq and clock from zero. Detected after
     * FW_VISION_RESYNC_COUNT consistent datagrams, then followed. */
    uint32_t old = seq;
    seq = 0, ts = 0;
    for (int i = 0; i < FW_VISION_RESYNC_COUNT - 1; i++, seq++, ts += 10000, now += 10000000ull)
        CHECK(offer(&rx, seq, ts, now) == FW_VISION_REJECTED);
    CHECK(offer(&rx, seq, ts, now) == FW_VISION_RESYNCED);
    CHECK(rx.restarts == 1 && rx.prev_seq == old && rx.new_seq == seq && rx.seq == seq);
    for (int i = 0; i < 5; i++) {
        seq++, ts += 10000, now += 10000000ull;
        CHECK(offer(&rx, seq, ts, now) == FW_VISION_ACCEPTED);
    }
    /* a poisoned first datagram (timestamp 2^64-1 before any other) costs a resync, not the stream */
    memset(&rx, 0, sizeof rx);
    CHECK(offer(&rx, 0x7FFFFFFFu, UINT64_MAX, now) == FW_VISION_ACCEPTED);
    int accepted_after = -1;
    for (int i = 0; i < 10; i++, seq++, ts += 10000, now += 10000000ull)
        if (offer(&rx, seq, ts, now) != FW_VISION_REJECTED && accepted_after < 0) accepted_after = i;
    CHECK(accepted_after == FW_VISION_RESYNC_COUNT - 1 && rx.seq == seq - 1 && rx.ts_us == ts - 10000);
    /* uncorrelated garbage (valid CRC, random seq/time) never forms a stream */
    memset(&rx, 0, sizeof rx);
    CHECK(offer(&rx, 10, 1000000, now) == FW_VISION_ACCEPTED);
    uint32_t x = 12345;
    int resynced = 0;
    for (int i = 0; i < 10000; i++) {
        x = x * 1103515245u + 12345u;
        resynced += offer(&rx, x, (uint64_t)x * 977u, now) == FW_VISION_RESYNCED;
    }
    CHECK(resynced == 0 && rx.seq == 10);
}

/* The bounds of a continuation: a sequence jump of at most 1 + dt / FW_VISION_MIN_PERIOD_US, a
 * timestamp ahead by at most the receive time elapsed plus FW_VISION_CLOCK_SLACK_US, also after
 * more than 2^32 ns (4.3 s) without a datagram. */
static void test_stream_bounds(void)
{
    const uint64_t dts = 250; /* us: a jump of 1 + 250 / 100 = 3 at most */
    for (uint32_t jump = 1; jump <= 4; jump++) {
        struct fw_vision_rx rx;
        memset(&rx, 0, sizeof rx);
        CHECK(offer(&rx, 10, 5000, 1000000000ull) == FW_VISION_ACCEPTED);
        CHECK((offer(&rx, 10 + jump, 5000 + dts, 1000000000ull + 250000ull) == FW_VISION_ACCEPTED) == (jump <= 3));
    }
    const uint64_t gaps_ns[] = {10000000ull, 6000000000ull}; /* 10 ms, 6 s */
    for (int g = 0; g < 2; g++) {
        const uint64_t most = gaps_ns[g] / 1000u + FW_VISION_CLOCK_SLACK_US;
        for (int over = 0; over <= 1; over++) {
            struct fw_vision_rx rx;
            memset(&rx, 0, sizeof rx);
            CHECK(offer(&rx, 1, 1000, 1000000000ull) == FW_VISION_ACCEPTED);
            enum fw_vision_verdict v = offer(&rx, 2, 1000 + most + (uint64_t)over, 1000000000ull + gaps_ns[g]);
            CHECK((v == FW_VISION_ACCEPTED) == !over);
        }
    }
}

static int udp_to(int fd, const char *to, uint16_t port, const uint8_t *data, size_t len)
{
    struct sockaddr_in a;
    memset(&a, 0, sizeof a);
    a.sin_family = AF_INET;
    a.sin_port = htons(port);
    (void)inet_pton(AF_INET, to, &a.sin_addr);
    return (int)sendto(fd, data, len, 0, (struct sockaddr *)&a, sizeof a);
}

static int udp_from(const char *addr)
{
    int fd = socket(AF_INET, SOCK_DGRAM, 0);
    struct sockaddr_in a;
    memset(&a, 0, sizeof a);
    a.sin_family = AF_INET;
    (void)inet_pton(AF_INET, addr, &a.sin_addr);
    if (fd < 0 || bind(fd, (struct sockaddr *)&a, sizeof a) != 0) return -1;
    return fd;
}

/* The seam takes datagrams only from the configured sender and, under a
 * flood, hands the newest ones to the core within a bounded number of reads. */
static void test_seam_sender_and_flood(void)
{
    struct fw_seam seam;
    memset(&seam, 0, sizeof seam);
    seam.can_fd = -1;
    CHECK(fw_seam_udp_open(&seam, "127.0.0.1", 0, "127.0.0.2", 0) == 0);
    struct sockaddr_in me;
    socklen_t ml = sizeof me;
    CHECK(getsockname(seam.udp_fd, (struct sockaddr *)&me, &ml) == 0);
    uint16_t port = ntohs(me.sin_port);
    int good = udp_from("127.0.0.2"), bad = udp_from("127.0.0.1");
    CHECK(good >= 0 && bad >= 0);
    uint8_t b[FW_VISION_LEN];
    struct fw_dgram out[FW_IN_MAX_DGRAMS];
    for (uint32_t i = 0; i < 50; i++) {
        struct fw_vision_sample v = {1000 + i, 1000000ull + i, {1, 0.5, 0}, {0.2, 0.7, 0}};
        fw_vision_encode(&v, b);
        CHECK(udp_to(bad, "127.0.0.1", port, b, sizeof b) == (int)sizeof b);
    }
    struct fw_vision_sample v = {7, 70, {1, 0.5, 0}, {0.2, 0.7, 0}}, w;
    fw_vision_encode(&v, b);
    CHECK(udp_to(good, "127.0.0.1", port, b, sizeof b) == (int)sizeof b);
    /* loopback sendto queues the datagram on the receiving socket before it returns: no wait needed */
    int n = fw_seam_udp_recv(&seam, out, FW_IN_MAX_DGRAMS);
    CHECK(n == 1 && fw_vision_parse(out[0].data, out[0].len, &w) == FW_VISION_OK && w.seq == 7);
    /* a burst from the sender itself: the newest FW_IN_MAX_DGRAMS, oldest first */
    for (uint32_t i = 0; i < 40; i++) {
        struct fw_vision_sample u = {100 + i, 1000 + i, {1, 0.5, 0}, {0.2, 0.7, 0}};
        fw_vision_encode(&u, b);
        CHECK(udp_to(good, "127.0.0.1", port, b, sizeof b) == (int)sizeof b);
    }
    n = fw_seam_udp_recv(&seam, out, FW_IN_MAX_DGRAMS);
    CHECK(n == FW_IN_MAX_DGRAMS);
    for (int i = 0; i < n; i++)
        CHECK(fw_vision_parse(out[i].data, out[i].len, &w) == FW_VISION_OK &&
              w.seq == 140u - FW_IN_MAX_DGRAMS + (uint32_t)i);
    CHECK(fw_seam_udp_recv(&seam, out, FW_IN_MAX_DGRAMS) == 0);
    close(good);
    close(bad);
    close(seam.udp_fd);
}

int main(void)
{
    CHECK(fw_crc32((const uint8_t *)"123456789", 9) == 0xCBF43926u); /* CRC-32/ISO-HDLC check value */
    CHECK(fw_crc32((const uint8_t *)"", 0) == 0);
    struct fw_vision_sample v = {0x01020304u,
                                 0x1122334455667788ull,
                                 {1.0, 0.55, -1.5707963267948966},
                                 {0.2, 0.7, -0.25}},
                            w;
    uint8_t b[FW_VISION_LEN];
    fw_vision_encode(&v, b);
    const uint8_t head[24] = {'O', 'V', 'F', 'V', 1,    0,    3,    0,    0x04, 0x03, 0x02, 0x01,
                              0,   0,   0,   0,   0x88, 0x77, 0x66, 0x55, 0x44, 0x33, 0x22, 0x11};
    CHECK(memcmp(b, head, 24) == 0);
    const uint8_t one[8] = {0, 0, 0, 0, 0, 0, 0xF0, 0x3F}; /* 1.0 little-endian */
    CHECK(memcmp(b + 24, one, 8) == 0);
    uint32_t crc = (uint32_t)b[72] | ((uint32_t)b[73] << 8) | ((uint32_t)b[74] << 16) | ((uint32_t)b[75] << 24);
    CHECK(crc == fw_crc32(b, 72));
    CHECK(fw_vision_parse(b, FW_VISION_LEN, &w) == FW_VISION_OK);
    CHECK(w.seq == v.seq && w.timestamp_us == v.timestamp_us);
    for (int i = 0; i < 3; i++)
        CHECK(w.gripper[i] == v.gripper[i] && w.chaser[i] == v.chaser[i]);
    uint8_t m[FW_VISION_LEN + 4];
    /* each single-bit flip anywhere is caught */
    int caught = 0;
    for (int i = 0; i < FW_VISION_LEN * 8; i++) {
        memcpy(m, b, FW_VISION_LEN);
        m[i / 8] ^= (uint8_t)(1u << (i % 8));
        caught += fw_vision_parse(m, FW_VISION_LEN, &w) != FW_VISION_OK;
    }
    CHECK(caught == FW_VISION_LEN * 8);
    CHECK(fw_vision_parse(b, 75, &w) == FW_VISION_E_LEN);
    memcpy(m, b, FW_VISION_LEN);
    CHECK(fw_vision_parse(m, 77, &w) == FW_VISION_E_LEN);
#define RECRC(buf)                                      \
    do {                                                \
        uint32_t c_ = fw_crc32(buf, 72);                \
        for (int k_ = 0; k_ < 4; k_++)                  \
            (buf)[72 + k_] = (uint8_t)(c_ >> (8 * k_)); \
    } while (0)
    memcpy(m, b, FW_VISION_LEN);
    m[3] = 'X';
    RECRC(m);
    CHECK(fw_vision_parse(m, FW_VISION_LEN, &w) == FW_VISION_E_MAGIC);
    memcpy(m, b, FW_VISION_LEN);
    m[4] = 2;
    RECRC(m);
    CHECK(fw_vision_parse(m, FW_VISION_LEN, &w) == FW_VISION_E_VERSION);
    memcpy(m, b, FW_VISION_LEN);
    m[6] = 1; /* chaser pose invalid */
    RECRC(m);
    CHECK(fw_vision_parse(m, FW_VISION_LEN, &w) == FW_VISION_E_FLAGS);
    memcpy(m, b, FW_VISION_LEN);
    m[13] = 1; /* reserved */
    RECRC(m);
    CHECK(fw_vision_parse(m, FW_VISION_LEN, &w) == FW_VISION_E_FLAGS);
    memcpy(m, b, FW_VISION_LEN);
    m[30] = 0xF0;
    m[31] = 0x7F; /* gripper x = +inf */
    memset(m + 24, 0, 6);
    RECRC(m);
    CHECK(fw_vision_parse(m, FW_VISION_LEN, &w) == FW_VISION_E_NONFINITE);
    memcpy(m, b, FW_VISION_LEN);
    m[71] = 0x7F;
    m[70] = 0xF8; /* chaser psi = NaN */
    RECRC(m);
    CHECK(fw_vision_parse(m, FW_VISION_LEN, &w) == FW_VISION_E_NONFINITE);
    test_stream_order_and_restart();
    test_stream_bounds();
    test_seam_sender_and_flood();
    return CTEST_END("test_fw_vision");
}
