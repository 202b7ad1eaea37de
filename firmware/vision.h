/* vision.h - external vision system UDP datagram (docs/can.md section 9): CRC-32, encode, parse. */
#ifndef FW_VISION_H
#define FW_VISION_H

#include <stddef.h>
#include <stdint.h>

enum { FW_VISION_LEN = 76, FW_VISION_VERSION = 1, FW_VISION_FLAGS_BOTH = 3 };

struct fw_vision_sample {
    uint32_t seq;
    uint64_t timestamp_us; /* vision system clock */
    double gripper[3];     /* x_g [m], y_g [m], psi_g [rad] in Pi_ine */
    double chaser[3];      /* x_ch [m], y_ch [m], psi_ch [rad] */
};

enum fw_vision_error {
    FW_VISION_OK = 0,
    FW_VISION_E_LEN = 1,
    FW_VISION_E_MAGIC = 2,
    FW_VISION_E_VERSION = 3,
    FW_VISION_E_CRC = 4,
    FW_VISION_E_FLAGS = 5, /* reserved bits or a pose marked invalid */
    FW_VISION_E_NONFINITE = 6
};

/*
 * Ordering and resynchronisation (docs/can.md section 9). A datagram is
 * accepted when it continues the current stream: seq advances by
 * 1..1 + dt/FW_VISION_MIN_PERIOD_US and the timestamp by dt > 0 with dt at
 * most the receive time elapsed since the last accepted one plus
 * FW_VISION_CLOCK_SLACK_US (the two clocks agree to far better than that).
 * Anything else - a replay, a duplicate, a jump far ahead such as
 * timestamp 2^64-1 or seq + 2^31-1 - is rejected, but counted as a
 * candidate new stream: FW_VISION_RESYNC_COUNT consecutive datagrams that
 * continue each other (by the same rule) replace the current stream. That
 * is how a restart of the vision system (seq and clock reset) is detected
 * and followed, and why no single datagram can lock the stream out.
 */
enum {
    FW_VISION_RESYNC_COUNT = 3,
    FW_VISION_MIN_PERIOD_US = 100, /* vision rate at most 10 kHz */
    FW_VISION_CLOCK_SLACK_US = 1000000
};

struct fw_vision_rx {
    int have;     /* a stream is established */
    uint32_t seq; /* its last accepted datagram */
    uint64_t ts_us;
    uint64_t rx_ns;  /* receive time (control tick) of that datagram */
    uint32_t cand_n; /* consecutive datagrams of a candidate new stream */
    uint32_t cand_seq;
    uint64_t cand_ts_us;
    uint64_t cand_rx_ns;
    uint32_t restarts; /* resynchronisations to a new stream */
    uint32_t prev_seq; /* at the last resynchronisation: the stream left ... */
    uint32_t new_seq;  /* ... and the one joined */
};

enum fw_vision_verdict {
    FW_VISION_ACCEPTED = 0, /* continues the stream */
    FW_VISION_RESYNCED = 1, /* completed a new stream: accepted, restarts incremented */
    FW_VISION_REJECTED = 2  /* out of order (kept as a candidate new stream) */
};

/* Decide on one parsed datagram received at now_ns (nominal tick time). */
enum fw_vision_verdict fw_vision_rx_offer(struct fw_vision_rx *rx, const struct fw_vision_sample *s, uint64_t now_ns);

/* CRC-32 (IEEE 802.3, as zlib.crc32). */
uint32_t fw_crc32(const uint8_t *data, size_t len);
/* 76-byte datagram with both poses valid. */
void fw_vision_encode(const struct fw_vision_sample *s, uint8_t out[76]);
/* Checks length, magic, version, CRC, flags/reserved and finiteness; the
 * ordering (seq, timestamp) is the caller's job. */
enum fw_vision_error fw_vision_parse(const uint8_t *buf, size_t len, struct fw_vision_sample *s);

#endif /* FW_VISION_H */
