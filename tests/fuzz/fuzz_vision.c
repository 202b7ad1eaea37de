/* fuzz_vision.c - libFuzzer target: the vision datagram parser and the stream tracker on arbitrary bytes. */
#include <stdlib.h>
#include <string.h>

#include "vision.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

/* Input: records [len, gap_ms, bytes[len]]: datagrams received gap_ms apart.
 * A parsed datagram re-encodes to the same bytes; the tracker's stream
 * only moves to a datagram it accepted; a resynchronisation needs
 * FW_VISION_RESYNC_COUNT datagrams. */
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    struct fw_vision_rx rx;
    memset(&rx, 0, sizeof rx);
    uint64_t now = 0;
    uint32_t rejected_run = 0;
    size_t off = 0;
    while (off + 2 <= size) {
        size_t len = data[off];
        now += (uint64_t)data[off + 1] * 1000000u;
        off += 2;
        if (len > size - off) len = size - off;
        struct fw_vision_sample s;
        enum fw_vision_error e = fw_vision_parse(data + off, len, &s);
        if (e == FW_VISION_OK) {
            uint8_t again[FW_VISION_LEN];
            fw_vision_encode(&s, again);
            if (memcmp(again, data + off, FW_VISION_LEN) != 0) abort();
            struct fw_vision_rx before = rx;
            enum fw_vision_verdict v = fw_vision_rx_offer(&rx, &s, now);
            if (v == FW_VISION_REJECTED) {
                if (rx.seq != before.seq || rx.ts_us != before.ts_us) abort();
                rejected_run++;
            } else {
                if (rx.seq != s.seq || rx.ts_us != s.timestamp_us || rx.rx_ns != now) abort();
                if (v == FW_VISION_RESYNCED &&
                    (rejected_run + 1 < FW_VISION_RESYNC_COUNT || rx.restarts != before.restarts + 1))
                    abort();
                rejected_run = 0;
            }
        }
        off += len;
    }
    return 0;
}
