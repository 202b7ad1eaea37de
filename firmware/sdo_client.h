/* sdo_client.h - CiA 301 SDO client: expedited and segmented upload/download to one server at a time, abort codes, timeouts. */
#ifndef FW_SDO_CLIENT_H
#define FW_SDO_CLIENT_H

#include <stdint.h>

#include "canopen.h"

/*
 * A state machine over frames, no I/O: start a transfer (the first request
 * frame comes back), hand it every received frame and the time; it answers
 * with the next request, or ends DONE / ABORTED. The default SDO channel of
 * node n: requests on 0x600 + n, responses on 0x580 + n (CiA 301). Not for the
 * real-time cycle: start-up configuration and checks, one transfer per server.
 */
enum { CO_SDO_TX_BASE = 0x600u, CO_SDO_RX_BASE = 0x580u };

enum co_sdo_result { CO_SDO_BUSY = 0, CO_SDO_DONE = 1, CO_SDO_ABORTED = -1 };

/* Abort codes used by the client itself (CiA 301, table "SDO abort codes"). */
enum {
    CO_SDO_ABORT_TOGGLE = 0x05030000u,  /* toggle bit not alternated */
    CO_SDO_ABORT_TIMEOUT = 0x05040000u, /* SDO protocol timed out */
    CO_SDO_ABORT_COMMAND = 0x05040001u, /* client/server command specifier not valid or unknown */
    CO_SDO_ABORT_MEMORY = 0x05040005u,  /* out of memory (the upload does not fit the buffer) */
    CO_SDO_ABORT_LENGTH = 0x06070010u   /* data type does not match, length of service parameter does not match */
};

struct co_sdo_client {
    int state; /* internal: idle, download/upload initiate or segment */
    uint8_t node;
    uint16_t index;
    uint8_t subindex;
    uint8_t toggle;     /* next segment's toggle bit */
    const uint8_t *src; /* download data */
    uint8_t *dst;       /* upload buffer */
    uint32_t cap;       /* upload buffer size */
    uint32_t size;      /* download size; upload size indicated by the server (0: not indicated) */
    uint32_t done;      /* bytes transferred */
    uint64_t timeout_ns, deadline_ns;
    uint32_t abort_code; /* after CO_SDO_ABORTED */
    int abort_by_server; /* 1: the server aborted, 0: this client did (the abort frame was returned) */
};

/* Read node's object index:subindex into dst (cap bytes). *req: the first request. 0, or -1 if a
 * transfer is in progress or the arguments are invalid (node 1..127, dst and cap > 0). */
int co_sdo_upload(struct co_sdo_client *c, uint8_t node, uint16_t index, uint8_t subindex, uint8_t *dst, uint32_t cap,
                  uint64_t timeout_ns, uint64_t now, struct fw_can_frame *req);
/* Write len bytes (>= 1) of src to node's object index:subindex: expedited up to 4 bytes, else segmented. */
int co_sdo_download(struct co_sdo_client *c, uint8_t node, uint16_t index, uint8_t subindex, const uint8_t *src,
                    uint32_t len, uint64_t timeout_ns, uint64_t now, struct fw_can_frame *req);
/* A received frame (others than the server's response are ignored: BUSY, *have_tx = 0). On BUSY
 * with *have_tx the next request is in *tx; on ABORTED by this client *tx is the abort frame. */
enum co_sdo_result co_sdo_rx(struct co_sdo_client *c, const struct fw_can_frame *f, uint64_t now,
                             struct fw_can_frame *tx, int *have_tx);
/* Time passing without a response: after timeout_ns the client aborts (CO_SDO_ABORT_TIMEOUT, *tx). */
enum co_sdo_result co_sdo_tick(struct co_sdo_client *c, uint64_t now, struct fw_can_frame *tx, int *have_tx);
/* Bytes uploaded (after DONE). */
uint32_t co_sdo_uploaded(const struct co_sdo_client *c);
/* CiA 301's text of an abort code ("unknown abort code" for others). */
const char *co_sdo_abort_text(uint32_t code);

#endif /* FW_SDO_CLIENT_H */
