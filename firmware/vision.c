/* vision.c - vision UDP datagram CRC-32, encoder and parser (docs/can.md section 9). */
#include "vision.h"

#include <math.h>
#include <string.h>

uint32_t fw_crc32(const uint8_t *data, size_t len)
{
    uint32_t c = 0xFFFFFFFFu;
    for (size_t i = 0; i < len; i++) {
        c ^= data[i];
        for (int k = 0; k < 8; k++) c = (c >> 1) ^ (0xEDB88320u & (0u - (c & 1u)));
    }
    return c ^ 0xFFFFFFFFu;
}

static void put_le(uint8_t *p, uint64_t v, int n)
{
    for (int i = 0; i < n; i++) p[i] = (uint8_t)(v >> (8 * i));
}
static uint64_t get_le(const uint8_t *p, int n)
{
    uint64_t v = 0;
    for (int i = 0; i < n; i++) v |= (uint64_t)p[i] << (8 * i);
    return v;
}

void fw_vision_encode(const struct fw_vision_sample *s, uint8_t out[76])
{
    memset(out, 0, FW_VISION_LEN);
    memcpy(out, "OVFV", 4);
    put_le(out + 4, FW_VISION_VERSION, 2);
    put_le(out + 6, FW_VISION_FLAGS_BOTH, 2);
    put_le(out + 8, s->seq, 4);
    put_le(out + 16, s->timestamp_us, 8);
    for (int i = 0; i < 3; i++) {
        uint64_t u;
        memcpy(&u, &s->gripper[i], 8);
        put_le(out + 24 + 8 * i, u, 8);
        memcpy(&u, &s->chaser[i], 8);
        put_le(out + 48 + 8 * i, u, 8);
    }
    put_le(out + 72, fw_crc32(out, 72), 4);
}

enum fw_vision_error fw_vision_parse(const uint8_t *buf, size_t len, struct fw_vision_sample *s)
{
    if (len != FW_VISION_LEN) return FW_VISION_E_LEN;
    if (memcmp(buf, "OVFV", 4) != 0) return FW_VISION_E_MAGIC;
    if (get_le(buf + 4, 2) != FW_VISION_VERSION) return FW_VISION_E_VERSION;
    if ((uint32_t)get_le(buf + 72, 4) != fw_crc32(buf, 72)) return FW_VISION_E_CRC;
    if (get_le(buf + 6, 2) != FW_VISION_FLAGS_BOTH || get_le(buf + 12, 4) != 0) return FW_VISION_E_FLAGS;
    s->seq = (uint32_t)get_le(buf + 8, 4);
    s->timestamp_us = get_le(buf + 16, 8);
    for (int i = 0; i < 3; i++) {
        uint64_t g = get_le(buf + 24 + 8 * i, 8), c = get_le(buf + 48 + 8 * i, 8);
        memcpy(&s->gripper[i], &g, 8);
        memcpy(&s->chaser[i], &c, 8);
        if (!isfinite(s->gripper[i]) || !isfinite(s->chaser[i])) return FW_VISION_E_NONFINITE;
    }
    return FW_VISION_OK;
}
