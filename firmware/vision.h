/* vision.h - external vision system UDP datagram (docs/can.md section 9): CRC-32, encode, parse. */
#ifndef FW_VISION_H
#define FW_VISION_H

#include <stddef.h>
#include <stdint.h>

enum { FW_VISION_LEN = 76, FW_VISION_VERSION = 1, FW_VISION_FLAGS_BOTH = 3 };

struct fw_vision_sample {
    uint32_t seq;
    uint64_t timestamp_us;  /* vision system clock */
    double gripper[3];      /* x_g [m], y_g [m], psi_g [rad] in Pi_ine */
    double chaser[3];       /* x_ch [m], y_ch [m], psi_ch [rad] */
};

enum fw_vision_error {
    FW_VISION_OK = 0,
    FW_VISION_E_LEN = 1,
    FW_VISION_E_MAGIC = 2,
    FW_VISION_E_VERSION = 3,
    FW_VISION_E_CRC = 4,
    FW_VISION_E_FLAGS = 5,   /* reserved bits or a pose marked invalid */
    FW_VISION_E_NONFINITE = 6
};

/* CRC-32 (IEEE 802.3, as zlib.crc32). */
uint32_t fw_crc32(const uint8_t *data, size_t len);
/* 76-byte datagram with both poses valid. */
void fw_vision_encode(const struct fw_vision_sample *s, uint8_t out[76]);
/* Checks length, magic, version, CRC, flags/reserved and finiteness; the
 * ordering (seq, timestamp) is the caller's job. */
enum fw_vision_error fw_vision_parse(const uint8_t *buf, size_t len, struct fw_vision_sample *s);

#endif /* FW_VISION_H */
