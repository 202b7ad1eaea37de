/* frame.c - COBS byte stuffing, CRC-checked frame encoding and the streaming frame decoder of the link. */
#include <string.h>

#include "link.h"

_Static_assert(LINK_MAX_RAW == LINK_HDR_SIZE + LINK_MAX_PAYLOAD + LINK_CRC_SIZE, "raw frame size");
_Static_assert(LINK_MAX_ENCODED >= 2 + LINK_MAX_RAW + LINK_MAX_RAW / 254 + 1, "encoded frame size");
_Static_assert(sizeof(((link_frame *)0)->payload) == LINK_MAX_PAYLOAD, "payload literal");
_Static_assert(sizeof(((link_decoder *)0)->buf) == LINK_MAX_ENCODED, "decoder literal");
_Static_assert(sizeof(((link_session *)0)->reply) == LINK_MAX_ENCODED, "session literal");

size_t link_cobs_encode(const uint8_t *in, size_t len, uint8_t *out, size_t cap)
{
    /* Each block: a code byte (1 + number of non-zero bytes, 0xFF for a full
     * block without an implied zero) followed by those bytes. */
    if (cap == 0) return 0;
    size_t code_at = 0, o = 1;
    uint8_t code = 1;
    for (size_t i = 0; i < len; i++) {
        if (in[i] != 0) {
            if (o >= cap) return 0;
            out[o++] = in[i];
            code++;
        }
        if (in[i] == 0 || code == 0xFF) {
            out[code_at] = code;
            code = 1;
            if (o >= cap) return 0;
            code_at = o++;
        }
    }
    out[code_at] = code;
    return o;
}

long link_cobs_decode(const uint8_t *in, size_t len, uint8_t *out, size_t cap)
{
    size_t i = 0, o = 0;
    while (i < len) {
        uint8_t code = in[i++];
        if (code == 0) return -1;
        for (uint8_t k = 1; k < code; k++) {
            if (i >= len || in[i] == 0 || o >= cap) return -1;
            out[o++] = in[i++];
        }
        if (code != 0xFF && i < len) {
            if (o >= cap) return -1;
            out[o++] = 0;
        }
    }
    return (long)o;
}

size_t link_frame_encode(uint8_t type, uint16_t seq, const uint8_t *payload, size_t len, uint8_t *out, size_t cap)
{
    uint8_t raw[LINK_MAX_RAW];
    if (len > LINK_MAX_PAYLOAD || cap < 2) return 0;
    raw[0] = type;
    raw[1] = (uint8_t)seq;
    raw[2] = (uint8_t)(seq >> 8);
    if (len > 0) memcpy(raw + LINK_HDR_SIZE, payload, len);
    size_t n = LINK_HDR_SIZE + len;
    uint32_t crc = link_crc32(raw, n);
    for (int i = 0; i < 4; i++)
        raw[n++] = (uint8_t)(crc >> (8 * i));
    out[0] = 0;
    size_t enc = link_cobs_encode(raw, n, out + 1, cap - 2);
    if (enc == 0) return 0;
    out[1 + enc] = 0;
    return enc + 2;
}

void link_decoder_init(link_decoder *d)
{
    memset(d, 0, sizeof *d);
}

static int finish(link_decoder *d, link_frame *out)
{
    uint8_t raw[LINK_MAX_RAW];
    int st;
    if (d->overflow) {
        d->overflows++;
        st = LINK_DEC_OVERFLOW;
    } else {
        long n = link_cobs_decode(d->buf, d->len, raw, sizeof raw);
        if (n < 0) {
            d->cobs_errors++;
            st = LINK_DEC_COBS;
        } else if (n < LINK_HDR_SIZE + LINK_CRC_SIZE) {
            d->shorts++;
            st = LINK_DEC_SHORT;
        } else {
            size_t body = (size_t)n - LINK_CRC_SIZE;
            uint32_t crc = (uint32_t)raw[body] | (uint32_t)raw[body + 1] << 8 | (uint32_t)raw[body + 2] << 16 |
                           (uint32_t)raw[body + 3] << 24;
            if (crc != link_crc32(raw, body)) {
                d->crc_errors++;
                st = LINK_DEC_CRC;
            } else {
                out->type = raw[0];
                out->seq = (uint16_t)(raw[1] | raw[2] << 8);
                out->len = (uint16_t)(body - LINK_HDR_SIZE);
                memcpy(out->payload, raw + LINK_HDR_SIZE, out->len);
                d->frames++;
                st = LINK_DEC_FRAME;
            }
        }
    }
    d->len = 0;
    d->overflow = 0;
    return st;
}

int link_decoder_feed(link_decoder *d, const uint8_t *data, size_t len, size_t *used, link_frame *out)
{
    for (size_t i = 0; i < len; i++) {
        uint8_t b = data[i];
        if (b == 0) {
            if (d->len == 0 && !d->overflow) continue; /* empty frame: delimiter run between frames */
            *used = i + 1;
            return finish(d, out);
        }
        if (d->len < sizeof d->buf)
            d->buf[d->len++] = b;
        else
            d->overflow = 1;
    }
    *used = len;
    return LINK_DEC_NONE;
}
