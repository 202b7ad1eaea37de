/* sdo.c - the simulated drive's SDO server (CiA 301 7.2.4): expedited and segmented upload/download, abort codes. */
#include <string.h>

#include "od.h"

#define SDO_SERVER_TIMEOUT_S 1.0 /* a segmented transfer the client stops feeding is aborted */

static void put32(uint8_t *p, uint32_t v)
{
    for (int i = 0; i < 4; i++)
        p[i] = (uint8_t)(v >> (8 * i));
}

static uint32_t get32(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}

static void response(hilp_drive_emu *d, hilp_frame *r, uint8_t cmd)
{
    memset(r, 0, sizeof *r);
    r->id = (uint32_t)d->od[hilp_od_slot(0x1200, 2)] & 0x7FF;
    r->dlc = 8;
    r->data[0] = cmd;
}

static int abort_frame(hilp_drive_emu *d, hilp_frame *r, uint16_t index, uint8_t sub, uint32_t code)
{
    response(d, r, 0x80);
    r->data[1] = (uint8_t)index;
    r->data[2] = (uint8_t)(index >> 8);
    r->data[3] = sub;
    put32(r->data + 4, code);
    d->sdo_mode = 0;
    d->sdo_aborts++;
    return 1;
}

static void slot_id(int k, uint16_t *index, uint8_t *sub)
{
    od_desc e;
    *index = 0;
    *sub = 0;
    if (od_desc_of(k, &e)) {
        *index = e.index;
        *sub = e.sub;
    }
}

/* Little-endian bytes of n (<= 4) into a value of e's type (sign-extended for the INTEGERs). */
static int64_t decode(const od_desc *e, const uint8_t *p, int n)
{
    uint32_t u = 0;
    for (int i = 0; i < n; i++)
        u |= (uint32_t)p[i] << (8 * i);
    switch (e->type) {
    case OD_INTEGER8:
        return (int8_t)u;
    case OD_INTEGER16:
        return (int16_t)u;
    case OD_INTEGER32:
        return (int32_t)u;
    default:
        return u;
    }
}

/* Size check of a download of n bytes into e, then the write. */
static uint32_t download(drive_ctx *x, int joint, int k, const od_desc *e, const uint8_t *p, int n, double now)
{
    if (e->access != OD_RW) return SDO_READ_ONLY;
    int size = od_size(e);
    if (n > size) return SDO_TOO_LONG;
    if (n < size) return SDO_TOO_SHORT;
    return drive_write(x, joint, k, decode(e, p, n), now);
}

/* Looks index:sub up: slot, or an abort code in *abort. */
static int lookup(uint16_t index, uint8_t sub, od_desc *e, uint32_t *abort)
{
    int k = hilp_od_slot(index, sub);
    if (k < 0) {
        *abort = od_index_exists(index) ? SDO_NO_SUB : SDO_NO_OBJECT;
        return -1;
    }
    od_desc_of(k, e);
    *abort = 0;
    return k;
}

int sdo_server(drive_ctx *x, int joint, const hilp_frame *f, double now, hilp_frame *r)
{
    hilp_drive_emu *d = drive_of(x, joint);
    const uint8_t *b = f->data;
    int ccs = b[0] >> 5;
    uint16_t index = (uint16_t)(b[1] | (b[2] << 8));
    uint8_t sub = b[3];
    od_desc e;
    uint32_t abort;
    if (f->dlc != 8) return 0; /* not an SDO */
    d->sdo_last = now;
    switch (ccs) {
    case 4: /* abort from the client */
        d->sdo_mode = 0;
        return 0;
    case 1: { /* initiate download */
        d->sdo_mode = 0;
        int k = lookup(index, sub, &e, &abort);
        if (k < 0) return abort_frame(d, r, index, sub, abort);
        int expedited = (b[0] & 0x02) != 0, sized = (b[0] & 0x01) != 0;
        if (expedited) {
            int n = sized ? 4 - ((b[0] >> 2) & 3) : od_size(&e);
            abort = download(x, joint, k, &e, b + 4, n > 4 ? 4 : n, now);
            if (abort) return abort_frame(d, r, index, sub, abort);
        } else {
            if (e.access != OD_RW) return abort_frame(d, r, index, sub, SDO_READ_ONLY);
            uint32_t size = sized ? get32(b + 4) : (uint32_t)od_size(&e);
            if (size > (uint32_t)od_size(&e)) return abort_frame(d, r, index, sub, SDO_TOO_LONG);
            if (size < (uint32_t)od_size(&e)) return abort_frame(d, r, index, sub, SDO_TOO_SHORT);
            d->sdo_mode = 1;
            d->sdo_slot = k;
            d->sdo_toggle = 0;
            d->sdo_size = (int)size;
            d->sdo_done = 0;
        }
        response(d, r, 0x60);
        memcpy(r->data + 1, b + 1, 3);
        return 1;
    }
    case 0: { /* download segment */
        int k = d->sdo_slot;
        slot_id(k, &index, &sub);
        if (d->sdo_mode != 1) return abort_frame(d, r, index, sub, SDO_BAD_COMMAND);
        int t = (b[0] >> 4) & 1, n = 7 - ((b[0] >> 1) & 7), last = b[0] & 1;
        if (t != d->sdo_toggle) return abort_frame(d, r, index, sub, SDO_TOGGLE);
        if (d->sdo_done + n > d->sdo_size) return abort_frame(d, r, index, sub, SDO_TOO_LONG);
        memcpy(d->sdo_buf + d->sdo_done, b + 1, (size_t)n);
        d->sdo_done += n;
        if (last) {
            od_desc_of(k, &e);
            if (d->sdo_done < d->sdo_size) return abort_frame(d, r, index, sub, SDO_TOO_SHORT);
            abort = download(x, joint, k, &e, d->sdo_buf, d->sdo_done, now);
            if (abort) return abort_frame(d, r, index, sub, abort);
            d->sdo_mode = 0;
        }
        response(d, r, (uint8_t)(0x20 | (t << 4)));
        d->sdo_toggle ^= 1;
        return 1;
    }
    case 2: { /* initiate upload */
        d->sdo_mode = 0;
        int k = lookup(index, sub, &e, &abort);
        if (k < 0) return abort_frame(d, r, index, sub, abort);
        int size = od_size(&e);
        if (e.type != OD_VISIBLE_STRING && size <= 4) {
            uint32_t v = (uint32_t)drive_read(x, joint, k);
            response(d, r, (uint8_t)(0x43 | ((4 - size) << 2)));
            memcpy(r->data + 1, b + 1, 3);
            put32(r->data + 4, v);
            for (int i = 4 + size; i < 8; i++)
                r->data[i] = 0;
            return 1;
        }
        if (size > HILP_SDO_BUF) return abort_frame(d, r, index, sub, SDO_TYPE_LEN);
        memcpy(d->sdo_buf, e.text, (size_t)size);
        d->sdo_mode = 2;
        d->sdo_slot = k;
        d->sdo_toggle = 0;
        d->sdo_size = size;
        d->sdo_done = 0;
        response(d, r, 0x41);
        memcpy(r->data + 1, b + 1, 3);
        put32(r->data + 4, (uint32_t)size);
        return 1;
    }
    case 3: { /* upload segment */
        slot_id(d->sdo_slot, &index, &sub);
        if (d->sdo_mode != 2) return abort_frame(d, r, index, sub, SDO_BAD_COMMAND);
        int t = (b[0] >> 4) & 1;
        if (t != d->sdo_toggle) return abort_frame(d, r, index, sub, SDO_TOGGLE);
        int n = d->sdo_size - d->sdo_done;
        if (n > 7) n = 7;
        int last = d->sdo_done + n == d->sdo_size;
        response(d, r, (uint8_t)((t << 4) | ((7 - n) << 1) | last));
        memcpy(r->data + 1, d->sdo_buf + d->sdo_done, (size_t)n);
        d->sdo_done += n;
        d->sdo_toggle ^= 1;
        if (last) d->sdo_mode = 0;
        return 1;
    }
    default: /* block transfers (5, 6) and reserved specifiers */
        return abort_frame(d, r, index, sub, SDO_BAD_COMMAND);
    }
}

int sdo_expired(hilp_drive_emu *d, double now, hilp_frame *r)
{
    if (d->sdo_mode == 0 || now - d->sdo_last <= SDO_SERVER_TIMEOUT_S) return 0;
    uint16_t index;
    uint8_t sub;
    slot_id(d->sdo_slot, &index, &sub);
    return abort_frame(d, r, index, sub, SDO_TIMEOUT);
}
