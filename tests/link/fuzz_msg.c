/* fuzz_msg.c - libFuzzer target: the message parser and the firmware's sequencing on arbitrary frames. */
#include <stdlib.h>
#include <string.h>

#include "link.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

/* Input: a sequence of records [type, seq_lo, seq_hi, len, payload[len]] fed to one session. */
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    link_session s;
    link_session_init(&s);
    size_t off = 0;
    while (off + 4 <= size) {
        link_frame f;
        memset(&f, 0, sizeof f);
        f.type = data[off];
        f.seq = (uint16_t)(data[off + 1] | data[off + 2] << 8);
        size_t len = data[off + 3];
        if (len & 0x80) /* long payloads: scale up so chunk-sized bodies are reachable */
            len = (len & 0x7F) * 9;
        off += 4;
        if (len > size - off) len = size - off;
        if (len > LINK_MAX_PAYLOAD) len = LINK_MAX_PAYLOAD;
        f.len = (uint16_t)len;
        memcpy(f.payload, data + off, len);
        off += len;
        link_msg m;
        if (link_msg_decode(&f, &m) != 0) continue;
        /* strict parser: what it accepts re-encodes to exactly the same bytes */
        uint8_t p[LINK_MAX_PAYLOAD];
        long n = link_msg_encode_payload(&m, p, sizeof p);
        if (n != (long)f.len || memcmp(p, f.payload, f.len) != 0) abort();
        if (m.type == LINK_T_ERROR && strnlen(m.u.error.text, sizeof m.u.error.text) >= sizeof m.u.error.text) abort();
        uint16_t before = s.expected;
        int c = link_session_classify(&s, &m);
        if (c == LINK_SEQ_NEW) {
            uint8_t wire[LINK_MAX_ENCODED];
            size_t w = link_msg_encode(&m, wire, sizeof wire);
            if (w == 0) abort();
            link_session_store_reply(&s, wire, w);
            if (m.type != LINK_T_HELLO && s.expected != (uint16_t)(before + 1)) abort();
        } else if (c == LINK_SEQ_REPEAT && s.reply_len == 0 && m.type != LINK_T_HELLO) {
            abort(); /* a repeat is only answered from a cached reply */
        }
        if (s.reply_len > sizeof s.reply) abort();
    }
    return 0;
}
