/* sdo_client.c - CiA 301 SDO client protocol (expedited and segmented transfer, abort) as a frame-in, frame-out state machine. */
#include "sdo_client.h"

#include <string.h>

enum { IDLE, DOWN_INIT, DOWN_SEG, UP_INIT, UP_SEG };

/* Command specifiers (byte 0, bits 7-5) and flags, CiA 301 SDO protocols. */
enum {
    CCS_DOWN_SEG = 0x00,
    CCS_DOWN_INIT = 0x20,
    CCS_UP_INIT = 0x40,
    CCS_UP_SEG = 0x60,
    CS_ABORT = 0x80,
    SCS_UP_SEG = 0x00,
    SCS_DOWN_SEG = 0x20,
    SCS_UP_INIT = 0x40,
    SCS_DOWN_INIT = 0x60,
    F_SIZE = 0x01,
    F_EXPEDITED = 0x02,
    F_LAST = 0x01,
    F_TOGGLE = 0x10
};

static void frame(const struct co_sdo_client *c, uint8_t cmd, struct fw_can_frame *f)
{
    memset(f, 0, sizeof *f);
    f->id = CO_SDO_TX_BASE + (uint32_t)c->node;
    f->len = 8;
    f->data[0] = cmd;
}

static void mux(const struct co_sdo_client *c, struct fw_can_frame *f)
{
    f->data[1] = (uint8_t)c->index;
    f->data[2] = (uint8_t)(c->index >> 8);
    f->data[3] = c->subindex;
}

static void put32(uint8_t *p, uint32_t v)
{
    for (int i = 0; i < 4; i++)
        p[i] = (uint8_t)(v >> (8 * i));
}

static uint32_t get32(const uint8_t *p)
{
    return (uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 | (uint32_t)p[3] << 24;
}

static int begin(struct co_sdo_client *c, uint8_t node, uint16_t index, uint8_t subindex, uint64_t timeout_ns,
                 uint64_t now)
{
    if (c->state != IDLE || node < 1 || node > 127) return -1;
    c->node = node;
    c->index = index;
    c->subindex = subindex;
    c->toggle = 0;
    c->done = c->size = 0;
    c->abort_code = 0;
    c->abort_by_server = 0;
    c->timeout_ns = timeout_ns;
    c->deadline_ns = now + timeout_ns;
    return 0;
}

int co_sdo_upload(struct co_sdo_client *c, uint8_t node, uint16_t index, uint8_t subindex, uint8_t *dst, uint32_t cap,
                  uint64_t timeout_ns, uint64_t now, struct fw_can_frame *req)
{
    if (!dst || cap == 0 || begin(c, node, index, subindex, timeout_ns, now) != 0) return -1;
    c->dst = dst;
    c->cap = cap;
    c->state = UP_INIT;
    frame(c, CCS_UP_INIT, req);
    mux(c, req);
    return 0;
}

int co_sdo_download(struct co_sdo_client *c, uint8_t node, uint16_t index, uint8_t subindex, const uint8_t *src,
                    uint32_t len, uint64_t timeout_ns, uint64_t now, struct fw_can_frame *req)
{
    if (!src || len == 0 || begin(c, node, index, subindex, timeout_ns, now) != 0) return -1;
    c->src = src;
    c->size = len;
    c->state = DOWN_INIT;
    if (len <= 4) { /* expedited, size indicated: n = 4 - len unused bytes */
        frame(c, (uint8_t)(CCS_DOWN_INIT | (4 - len) << 2 | F_EXPEDITED | F_SIZE), req);
        memcpy(req->data + 4, src, len);
        c->done = len;
    } else {
        frame(c, CCS_DOWN_INIT | F_SIZE, req);
        put32(req->data + 4, len);
    }
    mux(c, req);
    return 0;
}

/* End the transfer with an abort of this client's: *tx carries it. */
static enum co_sdo_result client_abort(struct co_sdo_client *c, uint32_t code, struct fw_can_frame *tx, int *have_tx)
{
    frame(c, CS_ABORT, tx);
    mux(c, tx);
    put32(tx->data + 4, code);
    *have_tx = 1;
    c->abort_code = code;
    c->abort_by_server = 0;
    c->state = IDLE;
    return CO_SDO_ABORTED;
}

static enum co_sdo_result finish(struct co_sdo_client *c)
{
    c->state = IDLE;
    return CO_SDO_DONE;
}

/* The next download segment (up to 7 bytes; c = 1 on the last). */
static void download_segment(struct co_sdo_client *c, struct fw_can_frame *tx)
{
    uint32_t n = c->size - c->done < 7 ? c->size - c->done : 7;
    int last = c->done + n == c->size;
    frame(c, (uint8_t)(CCS_DOWN_SEG | c->toggle | (7 - n) << 1 | (last ? F_LAST : 0)), tx);
    memcpy(tx->data + 1, c->src + c->done, n);
    c->done += n;
}

static enum co_sdo_result on_download(struct co_sdo_client *c, const uint8_t *d, struct fw_can_frame *tx, int *have_tx)
{
    uint8_t scs = d[0] & 0xE0;
    if (c->state == DOWN_INIT) {
        if (scs != SCS_DOWN_INIT) return client_abort(c, CO_SDO_ABORT_COMMAND, tx, have_tx);
        if (c->size <= 4) return finish(c);
        c->state = DOWN_SEG;
    } else {
        if (scs != SCS_DOWN_SEG) return client_abort(c, CO_SDO_ABORT_COMMAND, tx, have_tx);
        if ((d[0] & F_TOGGLE) != c->toggle) return client_abort(c, CO_SDO_ABORT_TOGGLE, tx, have_tx);
        c->toggle ^= F_TOGGLE;
        if (c->done == c->size) return finish(c);
    }
    download_segment(c, tx);
    *have_tx = 1;
    return CO_SDO_BUSY;
}

static enum co_sdo_result on_upload(struct co_sdo_client *c, const uint8_t *d, struct fw_can_frame *tx, int *have_tx)
{
    uint8_t scs = d[0] & 0xE0;
    if (c->state == UP_INIT) {
        if (scs != SCS_UP_INIT) return client_abort(c, CO_SDO_ABORT_COMMAND, tx, have_tx);
        if (d[0] & F_EXPEDITED) {
            uint32_t n = (d[0] & F_SIZE) ? 4u - ((d[0] >> 2) & 3u) : 4u;
            if (n > c->cap) return client_abort(c, CO_SDO_ABORT_MEMORY, tx, have_tx);
            memcpy(c->dst, d + 4, n);
            c->done = n;
            return finish(c);
        }
        c->size = (d[0] & F_SIZE) ? get32(d + 4) : 0;
        if (c->size > c->cap) return client_abort(c, CO_SDO_ABORT_MEMORY, tx, have_tx);
        c->state = UP_SEG;
    } else {
        if (scs != SCS_UP_SEG) return client_abort(c, CO_SDO_ABORT_COMMAND, tx, have_tx);
        if ((d[0] & F_TOGGLE) != c->toggle) return client_abort(c, CO_SDO_ABORT_TOGGLE, tx, have_tx);
        uint32_t n = 7u - ((d[0] >> 1) & 7u);
        if (c->done + n > c->cap) return client_abort(c, CO_SDO_ABORT_MEMORY, tx, have_tx);
        memcpy(c->dst + c->done, d + 1, n);
        c->done += n;
        c->toggle ^= F_TOGGLE;
        if (d[0] & F_LAST) {
            if (c->size && c->done != c->size) return client_abort(c, CO_SDO_ABORT_LENGTH, tx, have_tx);
            return finish(c);
        }
    }
    frame(c, (uint8_t)(CCS_UP_SEG | c->toggle), tx);
    *have_tx = 1;
    return CO_SDO_BUSY;
}

enum co_sdo_result co_sdo_rx(struct co_sdo_client *c, const struct fw_can_frame *f, uint64_t now,
                             struct fw_can_frame *tx, int *have_tx)
{
    *have_tx = 0;
    if (c->state == IDLE || f->id != CO_SDO_RX_BASE + (uint32_t)c->node || (f->flags & FW_CAN_ERROR))
        return CO_SDO_BUSY;
    if (f->len != 8) return client_abort(c, CO_SDO_ABORT_COMMAND, tx, have_tx); /* SDOs are 8 bytes */
    const uint8_t *d = f->data;
    if ((d[0] & 0xE0) == CS_ABORT) {
        c->abort_code = get32(d + 4);
        c->abort_by_server = 1;
        c->state = IDLE;
        return CO_SDO_ABORTED;
    }
    /* Initiate responses name the object: a response for another one is a protocol error. */
    int initiate = c->state == DOWN_INIT || c->state == UP_INIT;
    if (initiate && (d[1] != (uint8_t)c->index || d[2] != (uint8_t)(c->index >> 8) || d[3] != c->subindex))
        return client_abort(c, CO_SDO_ABORT_COMMAND, tx, have_tx);
    c->deadline_ns = now + c->timeout_ns;
    if (c->state == DOWN_INIT || c->state == DOWN_SEG) return on_download(c, d, tx, have_tx);
    return on_upload(c, d, tx, have_tx);
}

enum co_sdo_result co_sdo_tick(struct co_sdo_client *c, uint64_t now, struct fw_can_frame *tx, int *have_tx)
{
    *have_tx = 0;
    if (c->state == IDLE || now < c->deadline_ns) return CO_SDO_BUSY;
    return client_abort(c, CO_SDO_ABORT_TIMEOUT, tx, have_tx);
}

uint32_t co_sdo_uploaded(const struct co_sdo_client *c)
{
    return c->done;
}

const char *co_sdo_abort_text(uint32_t code)
{
    static const struct {
        uint32_t code;
        const char *text;
    } t[] = {
        {0x05030000u, "toggle bit not alternated"},
        {0x05040000u, "SDO protocol timed out"},
        {0x05040001u, "client/server command specifier not valid or unknown"},
        {0x05040002u, "invalid block size"},
        {0x05040003u, "invalid sequence number"},
        {0x05040004u, "CRC error"},
        {0x05040005u, "out of memory"},
        {0x06010000u, "unsupported access to an object"},
        {0x06010001u, "attempt to read a write only object"},
        {0x06010002u, "attempt to write a read only object"},
        {0x06020000u, "object does not exist in the object dictionary"},
        {0x06040041u, "object cannot be mapped to the PDO"},
        {0x06040042u, "the number and length of the objects to be mapped would exceed the PDO length"},
        {0x06040043u, "general parameter incompatibility"},
        {0x06040047u, "general internal incompatibility in the device"},
        {0x06060000u, "access failed due to a hardware error"},
        {0x06070010u, "data type does not match, length of service parameter does not match"},
        {0x06070012u, "data type does not match, length of service parameter too high"},
        {0x06070013u, "data type does not match, length of service parameter too low"},
        {0x06090011u, "sub-index does not exist"},
        {0x06090030u, "invalid value for parameter"},
        {0x06090031u, "value of parameter written too high"},
        {0x06090032u, "value of parameter written too low"},
        {0x06090036u, "maximum value is less than minimum value"},
        {0x060A0023u, "resource not available: SDO connection"},
        {0x08000000u, "general error"},
        {0x08000020u, "data cannot be transferred or stored to the application"},
        {0x08000021u, "data cannot be transferred or stored to the application because of local control"},
        {0x08000022u, "data cannot be transferred or stored to the application because of the present device state"},
        {0x08000023u, "object dictionary dynamic generation fails or no object dictionary is present"},
        {0x08000024u, "no data available"},
    };
    for (unsigned i = 0; i < sizeof t / sizeof t[0]; i++)
        if (t[i].code == code) return t[i].text;
    return "unknown abort code";
}
