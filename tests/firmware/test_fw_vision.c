/* test_fw_vision.c - vision UDP datagram: CRC-32 check value, exact byte layout, every parse rejection. */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "ctest.h"
#include "vision.h"

CTEST_STATE;

int main(void)
{
    CHECK(fw_crc32((const uint8_t *)"123456789", 9) == 0xCBF43926u); /* CRC-32/ISO-HDLC check value */
    CHECK(fw_crc32((const uint8_t *)"", 0) == 0);
    struct fw_vision_sample v = {0x01020304u, 0x1122334455667788ull, {1.0, 0.55, -1.5707963267948966}, {0.2, 0.7, -0.25}},
                            w;
    uint8_t b[FW_VISION_LEN];
    fw_vision_encode(&v, b);
    const uint8_t head[24] = {'O', 'V', 'F', 'V', 1, 0, 3, 0, 0x04, 0x03, 0x02, 0x01, 0, 0, 0, 0,
                              0x88, 0x77, 0x66, 0x55, 0x44, 0x33, 0x22, 0x11};
    CHECK(memcmp(b, head, 24) == 0);
    const uint8_t one[8] = {0, 0, 0, 0, 0, 0, 0xF0, 0x3F}; /* 1.0 little-endian */
    CHECK(memcmp(b + 24, one, 8) == 0);
    uint32_t crc = (uint32_t)b[72] | ((uint32_t)b[73] << 8) | ((uint32_t)b[74] << 16) | ((uint32_t)b[75] << 24);
    CHECK(crc == fw_crc32(b, 72));
    CHECK(fw_vision_parse(b, FW_VISION_LEN, &w) == FW_VISION_OK);
    CHECK(w.seq == v.seq && w.timestamp_us == v.timestamp_us);
    for (int i = 0; i < 3; i++) CHECK(w.gripper[i] == v.gripper[i] && w.chaser[i] == v.chaser[i]);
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
#define RECRC(buf)                                                           \
    do {                                                                     \
        uint32_t c_ = fw_crc32(buf, 72);                                     \
        for (int k_ = 0; k_ < 4; k_++) (buf)[72 + k_] = (uint8_t)(c_ >> (8 * k_)); \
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
    return CTEST_END("test_fw_vision");
}
