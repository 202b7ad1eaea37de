/* fuzz_frame.c - libFuzzer target: the streaming frame decoder and COBS on arbitrary bytes, with round-trip checks. */
#include <stdlib.h>
#include <string.h>

#include "link.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

/* Mode 2 (first byte >= 0xF0): the rest is type, seq, payload of a frame built with a correct CRC,
 * optionally with one bit flipped (position from the input): the intact frame decodes exactly, the
 * damaged one is never delivered as a different frame. Gets the fuzzer past the CRC. */
static void built_frame(const uint8_t *data, size_t size)
{
    if (size < 5) return;
    size_t plen = size - 5;
    if (plen > LINK_MAX_PAYLOAD) plen = LINK_MAX_PAYLOAD;
    uint8_t wire[LINK_MAX_ENCODED];
    size_t w = link_frame_encode(data[3], (uint16_t)(data[4] | data[2] << 8), data + 5, plen, wire, sizeof wire);
    if (w == 0) abort();
    int flip = data[1] & 1;
    size_t bit = ((size_t)data[1] << 3 | data[2]) % (w * 8);
    if (flip) wire[bit / 8] ^= (uint8_t)(1u << (bit % 8));
    link_decoder d;
    link_frame f;
    link_decoder_init(&d);
    size_t off = 0, used = 0;
    int frames = 0;
    while (off < w) {
        int st = link_decoder_feed(&d, wire + off, w - off, &used, &f);
        off += used;
        if (st != LINK_DEC_FRAME) continue;
        frames++;
        int same = f.type == data[3] && f.seq == (uint16_t)(data[4] | data[2] << 8) && f.len == plen &&
                   memcmp(f.payload, data + 5, plen) == 0;
        if (!same) abort(); /* a damaged frame got through the CRC */
    }
    if (!flip && frames != 1) abort();
    link_msg m;
    if (frames == 1) (void)link_msg_decode(&f, &m);
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    if (size > 0 && data[0] >= 0xF0) {
        built_frame(data, size);
        return 0;
    }
    link_decoder d;
    link_frame f;
    link_decoder_init(&d);
    size_t off = 0;
    /* feed in pieces whose sizes come from the input itself, so that split points are fuzzed too */
    size_t step = size ? (size_t)data[0] % 64 + 1 : 1;
    while (off < size) {
        size_t n = size - off < step ? size - off : step;
        size_t used = 0;
        int st = link_decoder_feed(&d, data + off, n, &used, &f);
        if (used == 0 || used > n) abort(); /* always progresses, never over-consumes */
        off += used;
        if (st == LINK_DEC_FRAME) {
            if (f.len > LINK_MAX_PAYLOAD) abort();
            /* a decoded frame re-encodes to a frame that decodes to the same thing */
            uint8_t wire[LINK_MAX_ENCODED];
            size_t w = link_frame_encode(f.type, f.seq, f.payload, f.len, wire, sizeof wire);
            if (w == 0) abort();
            link_decoder d2;
            link_frame g;
            link_decoder_init(&d2);
            size_t u = 0, o2 = 0;
            int st2 = LINK_DEC_NONE;
            while (o2 < w && st2 != LINK_DEC_FRAME) {
                st2 = link_decoder_feed(&d2, wire + o2, w - o2, &u, &g);
                o2 += u;
            }
            if (st2 != LINK_DEC_FRAME || g.type != f.type || g.seq != f.seq || g.len != f.len ||
                memcmp(g.payload, f.payload, f.len) != 0)
                abort();
            link_msg m;
            (void)link_msg_decode(&f, &m);
        }
    }
    /* COBS alone: decode of arbitrary input never overruns; encode/decode is the identity */
    uint8_t out[2400];
    long k = link_cobs_decode(data, size, out, sizeof out);
    if (k > (long)size) abort();
    if (size <= 2048) {
        size_t e = link_cobs_encode(data, size, out, sizeof out);
        uint8_t back[2100];
        if (e == 0 || memchr(out, 0, e) != NULL) abort();
        if (link_cobs_decode(out, e, back, sizeof back) != (long)size || memcmp(back, data, size) != 0) abort();
    }
    return 0;
}
