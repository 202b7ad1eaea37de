/* test_fw_sdo.c - the SDO client: CiA 301 frame sequences (expedited, segmented, abort, timeout, toggle), then the drive model's SDO server. */
#include <stdio.h>
#include <string.h>

#include "ctest.h"
#include "plant.h"
#include "sdo_client.h"

CTEST_STATE;

static struct co_sdo_client c;
static struct fw_can_frame tx;
static int have_tx;

/* The server's answer on 0x580 + node. */
static enum co_sdo_result answer(uint8_t node, const uint8_t d[8], uint64_t now)
{
    struct fw_can_frame f = {CO_SDO_RX_BASE + (uint32_t)node, 8, 0, {0}};
    memcpy(f.data, d, 8);
    return co_sdo_rx(&c, &f, now, &tx, &have_tx);
}

static int sent(uint8_t node, const uint8_t d[8])
{
    return tx.id == CO_SDO_TX_BASE + (uint32_t)node && tx.len == 8 && !memcmp(tx.data, d, 8);
}

static void test_expedited(void)
{
    uint8_t buf[8] = {0};
    /* upload 0x1000 device type from node 5: 40 00 10 00 ..., answered 43 00 10 00 <4 bytes> */
    CHECK(co_sdo_upload(&c, 5, 0x1000, 0, buf, sizeof buf, 1000, 0, &tx) == 0);
    CHECK(sent(5, (const uint8_t[8]){0x40, 0x00, 0x10, 0x00, 0, 0, 0, 0}));
    CHECK(co_sdo_upload(&c, 5, 0x1000, 0, buf, sizeof buf, 1000, 0, &tx) == -1); /* one at a time */
    struct fw_can_frame other = {CO_SDO_RX_BASE + 6u, 8, 0, {0x43, 0, 0x10, 0, 1, 2, 3, 4}};
    CHECK(co_sdo_rx(&c, &other, 1, &tx, &have_tx) == CO_SDO_BUSY && !have_tx); /* another node's */
    CHECK(answer(5, (const uint8_t[8]){0x43, 0x00, 0x10, 0x00, 0x92, 0x01, 0x02, 0x00}, 2) == CO_SDO_DONE);
    CHECK(!have_tx && co_sdo_uploaded(&c) == 4 && buf[0] == 0x92 && buf[1] == 0x01 && buf[2] == 0x02 && buf[3] == 0);
    /* 1-byte upload (0x6061 modes display = 10): 4F: n = 3 unused bytes */
    CHECK(co_sdo_upload(&c, 5, 0x6061, 0, buf, sizeof buf, 1000, 0, &tx) == 0);
    CHECK(answer(5, (const uint8_t[8]){0x4F, 0x61, 0x60, 0x00, 0x0A, 0, 0, 0}, 1) == CO_SDO_DONE);
    CHECK(co_sdo_uploaded(&c) == 1 && buf[0] == 10);
    /* expedited download 0x6060 = 10 (1 byte): 2F 60 60 00 0A; answered 60 60 60 00 */
    const uint8_t mode = 10;
    CHECK(co_sdo_download(&c, 5, 0x6060, 0, &mode, 1, 1000, 0, &tx) == 0);
    CHECK(sent(5, (const uint8_t[8]){0x2F, 0x60, 0x60, 0x00, 0x0A, 0, 0, 0}));
    CHECK(answer(5, (const uint8_t[8]){0x60, 0x60, 0x60, 0x00, 0, 0, 0, 0}, 1) == CO_SDO_DONE);
    /* 4 bytes: 23 */
    const uint8_t hb[4] = {0x64, 0x00, 0x00, 0x00};
    CHECK(co_sdo_download(&c, 5, 0x1017, 0, hb, 2, 1000, 0, &tx) == 0);
    CHECK(sent(5, (const uint8_t[8]){0x2B, 0x17, 0x10, 0x00, 0x64, 0x00, 0, 0}));
    CHECK(answer(5, (const uint8_t[8]){0x60, 0x17, 0x10, 0x00, 0, 0, 0, 0}, 1) == CO_SDO_DONE);
    CHECK(co_sdo_download(&c, 5, 0x1016, 1, hb, 4, 1000, 0, &tx) == 0);
    CHECK(tx.data[0] == 0x23 && tx.data[3] == 1);
    CHECK(answer(5, (const uint8_t[8]){0x60, 0x16, 0x10, 0x01, 0, 0, 0, 0}, 1) == CO_SDO_DONE);
}

static void test_segmented_upload(void)
{
    uint8_t buf[16] = {0};
    /* 0x1008 device name, 10 bytes "EPOS4 Comp": 41 08 10 00 0A 00 00 00; segments 60 / 70 */
    CHECK(co_sdo_upload(&c, 2, 0x1008, 0, buf, sizeof buf, 1000, 0, &tx) == 0);
    CHECK(answer(2, (const uint8_t[8]){0x41, 0x08, 0x10, 0x00, 0x0A, 0, 0, 0}, 1) == CO_SDO_BUSY);
    CHECK(have_tx && sent(2, (const uint8_t[8]){0x60, 0, 0, 0, 0, 0, 0, 0}));
    CHECK(answer(2, (const uint8_t[8]){0x00, 'E', 'P', 'O', 'S', '4', ' ', 'C'}, 2) == CO_SDO_BUSY);
    CHECK(have_tx && sent(2, (const uint8_t[8]){0x70, 0, 0, 0, 0, 0, 0, 0}));
    /* t = 1, n = 4 unused, c = 1: 0x19 */
    CHECK(answer(2, (const uint8_t[8]){0x19, 'o', 'm', 'p', 0, 0, 0, 0}, 3) == CO_SDO_DONE);
    CHECK(co_sdo_uploaded(&c) == 10 && memcmp(buf, "EPOS4 Comp", 10) == 0);
    /* a server repeating the toggle bit: the client aborts 0x05030000 */
    CHECK(co_sdo_upload(&c, 2, 0x1008, 0, buf, sizeof buf, 1000, 0, &tx) == 0);
    CHECK(answer(2, (const uint8_t[8]){0x41, 0x08, 0x10, 0x00, 0x0A, 0, 0, 0}, 1) == CO_SDO_BUSY);
    CHECK(answer(2, (const uint8_t[8]){0x00, 1, 2, 3, 4, 5, 6, 7}, 2) == CO_SDO_BUSY);
    CHECK(answer(2, (const uint8_t[8]){0x09, 1, 2, 3, 0, 0, 0, 0}, 3) == CO_SDO_ABORTED);
    CHECK(have_tx && sent(2, (const uint8_t[8]){0x80, 0x08, 0x10, 0x00, 0x00, 0x00, 0x03, 0x05}));
    CHECK(c.abort_code == CO_SDO_ABORT_TOGGLE && !c.abort_by_server);
    /* more than the buffer holds: 0x05040005 */
    CHECK(co_sdo_upload(&c, 2, 0x1008, 0, buf, 4, 1000, 0, &tx) == 0);
    CHECK(answer(2, (const uint8_t[8]){0x41, 0x08, 0x10, 0x00, 0x0A, 0, 0, 0}, 1) == CO_SDO_ABORTED);
    CHECK(c.abort_code == CO_SDO_ABORT_MEMORY && have_tx);
    /* fewer bytes than indicated: 0x06070010 */
    CHECK(co_sdo_upload(&c, 2, 0x1008, 0, buf, sizeof buf, 1000, 0, &tx) == 0);
    CHECK(answer(2, (const uint8_t[8]){0x41, 0x08, 0x10, 0x00, 0x0A, 0, 0, 0}, 1) == CO_SDO_BUSY);
    CHECK(answer(2, (const uint8_t[8]){0x0B, 'a', 'b', 0, 0, 0, 0, 0}, 2) == CO_SDO_ABORTED);
    CHECK(c.abort_code == CO_SDO_ABORT_LENGTH);
}

static void test_segmented_download(void)
{
    /* 9 bytes: 21 idx sub 09 00 00 00; segment 1: t0, 7 bytes (00); segment 2: t1, n = 5, c = 1 (1B) */
    const uint8_t data[9] = {1, 2, 3, 4, 5, 6, 7, 8, 9};
    CHECK(co_sdo_download(&c, 3, 0x2000, 2, data, 9, 1000, 0, &tx) == 0);
    CHECK(sent(3, (const uint8_t[8]){0x21, 0x00, 0x20, 0x02, 0x09, 0, 0, 0}));
    CHECK(answer(3, (const uint8_t[8]){0x60, 0x00, 0x20, 0x02, 0, 0, 0, 0}, 1) == CO_SDO_BUSY);
    CHECK(have_tx && sent(3, (const uint8_t[8]){0x00, 1, 2, 3, 4, 5, 6, 7}));
    CHECK(answer(3, (const uint8_t[8]){0x20, 0, 0, 0, 0, 0, 0, 0}, 2) == CO_SDO_BUSY);
    CHECK(have_tx && sent(3, (const uint8_t[8]){0x1B, 8, 9, 0, 0, 0, 0, 0}));
    CHECK(answer(3, (const uint8_t[8]){0x30, 0, 0, 0, 0, 0, 0, 0}, 3) == CO_SDO_DONE && !have_tx);
    /* an initiate response for another object is a protocol error */
    CHECK(co_sdo_download(&c, 3, 0x2000, 2, data, 9, 1000, 0, &tx) == 0);
    CHECK(answer(3, (const uint8_t[8]){0x60, 0x00, 0x20, 0x03, 0, 0, 0, 0}, 1) == CO_SDO_ABORTED);
    CHECK(c.abort_code == CO_SDO_ABORT_COMMAND);
}

static void test_abort_and_timeout(void)
{
    uint8_t buf[8];
    /* the server aborts: 0x06020000 object does not exist */
    CHECK(co_sdo_upload(&c, 1, 0x1018, 1, buf, sizeof buf, 1000, 0, &tx) == 0);
    CHECK(answer(1, (const uint8_t[8]){0x80, 0x18, 0x10, 0x01, 0x00, 0x00, 0x02, 0x06}, 1) == CO_SDO_ABORTED);
    CHECK(!have_tx && c.abort_by_server && c.abort_code == 0x06020000u);
    CHECK(strcmp(co_sdo_abort_text(c.abort_code), "object does not exist in the object dictionary") == 0);
    CHECK(strcmp(co_sdo_abort_text(0x12345678u), "unknown abort code") == 0);
    /* no answer: the client aborts after the timeout (and not before), 0x05040000 */
    CHECK(co_sdo_upload(&c, 1, 0x6076, 0, buf, sizeof buf, 1000, 100, &tx) == 0);
    CHECK(co_sdo_tick(&c, 1099, &tx, &have_tx) == CO_SDO_BUSY && !have_tx);
    CHECK(co_sdo_tick(&c, 1100, &tx, &have_tx) == CO_SDO_ABORTED && have_tx);
    CHECK(sent(1, (const uint8_t[8]){0x80, 0x76, 0x60, 0x00, 0x00, 0x00, 0x04, 0x05}));
    CHECK(strcmp(co_sdo_abort_text(CO_SDO_ABORT_TIMEOUT), "SDO protocol timed out") == 0);
    /* every answer restarts the timeout */
    uint8_t big[16];
    CHECK(co_sdo_upload(&c, 1, 0x1008, 0, big, sizeof big, 1000, 0, &tx) == 0);
    CHECK(answer(1, (const uint8_t[8]){0x41, 0x08, 0x10, 0x00, 0x0A, 0, 0, 0}, 900) == CO_SDO_BUSY);
    CHECK(co_sdo_tick(&c, 1500, &tx, &have_tx) == CO_SDO_BUSY);
    CHECK(co_sdo_tick(&c, 1900, &tx, &have_tx) == CO_SDO_ABORTED);
    /* bad arguments */
    CHECK(co_sdo_upload(&c, 0, 0x1000, 0, buf, sizeof buf, 1000, 0, &tx) == -1);
    CHECK(co_sdo_upload(&c, 128, 0x1000, 0, buf, sizeof buf, 1000, 0, &tx) == -1);
    CHECK(co_sdo_download(&c, 1, 0x1000, 0, buf, 0, 1000, 0, &tx) == -1);
    /* a response of the wrong length aborts */
    CHECK(co_sdo_upload(&c, 1, 0x1000, 0, buf, sizeof buf, 1000, 0, &tx) == 0);
    struct fw_can_frame shortf = {CO_SDO_RX_BASE + 1u, 4, 0, {0x43, 0x00, 0x10, 0x00}};
    CHECK(co_sdo_rx(&c, &shortf, 1, &tx, &have_tx) == CO_SDO_ABORTED && have_tx);
}

/* One transfer through the C drive model's SDO server (hil/plant/sdo.c, written against CiA 301
 * independently of this client): returns its result. */
static hilp_bus bus;
static hilp_state plant;
static hilp_config plant_cfg;
static enum co_sdo_result over_bus(double *now)
{
    enum co_sdo_result r = CO_SDO_BUSY;
    for (int k = 0; k < 50 && r == CO_SDO_BUSY; k++) {
        hilp_frame in = {0}, out[16];
        in.id = tx.id;
        in.dlc = tx.len;
        memcpy(in.data, tx.data, 8);
        ffd_status st;
        *now += 0.002;
        int n = hilp_bus_rx(&bus, &plant, &plant_cfg, &in, 1, *now, 0.002, out, 16, &st);
        int answered = 0;
        for (int i = 0; i < n && r == CO_SDO_BUSY; i++) {
            struct fw_can_frame f = {out[i].id, out[i].dlc, 0, {0}};
            memcpy(f.data, out[i].data, 8);
            r = co_sdo_rx(&c, &f, (uint64_t)(*now * 1e9), &tx, &have_tx);
            answered |= have_tx;
        }
        if (r == CO_SDO_BUSY && !answered) break; /* the server said nothing */
    }
    return r;
}

static void test_drive_model_server(void)
{
    hilp_config_default(&plant_cfg);
    const double q0[6] = {0.2, 0.7, 0.0, 1.4, -2.0, -0.9};
    CHECK(hilp_init(&plant, &plant_cfg, q0) == FFD_OK);
    hilp_bus_default(&bus);
    hilp_frame boot[16];
    (void)hilp_bus_power_on(&bus, 0.0, boot, 16);
    double now = 0.0;
    uint8_t buf[32];
    /* identity: device type (CiA 402 drive) and vendor id, expedited */
    CHECK(co_sdo_upload(&c, 1, 0x1000, 0, buf, sizeof buf, 100000000, 0, &tx) == 0);
    CHECK(over_bus(&now) == CO_SDO_DONE && co_sdo_uploaded(&c) == 4);
    CHECK((buf[0] | buf[1] << 8) == 402); /* 0x1000 bits 0-15: device profile number */
    CHECK(co_sdo_upload(&c, 2, 0x1018, 1, buf, sizeof buf, 100000000, 0, &tx) == 0);
    CHECK(over_bus(&now) == CO_SDO_DONE && co_sdo_uploaded(&c) == 4);
    /* the device name is a visible string: segmented upload */
    memset(buf, 0, sizeof buf);
    CHECK(co_sdo_upload(&c, 3, 0x1008, 0, buf, sizeof buf, 100000000, 0, &tx) == 0);
    CHECK(over_bus(&now) == CO_SDO_DONE && co_sdo_uploaded(&c) > 4);
    printf("drive model node 3: 0x1008 \"%s\" (%u bytes, segmented)\n", (const char *)buf, co_sdo_uploaded(&c));
    /* write and read back the heartbeat producer time 0x1017 (UNSIGNED16) */
    const uint8_t hb[2] = {150, 0};
    CHECK(co_sdo_download(&c, 1, 0x1017, 0, hb, 2, 100000000, 0, &tx) == 0);
    CHECK(over_bus(&now) == CO_SDO_DONE);
    CHECK(co_sdo_upload(&c, 1, 0x1017, 0, buf, sizeof buf, 100000000, 0, &tx) == 0);
    CHECK(over_bus(&now) == CO_SDO_DONE && co_sdo_uploaded(&c) == 2 && buf[0] == 150 && buf[1] == 0);
    /* the server's aborts are decoded: a missing object, a read-only one */
    CHECK(co_sdo_upload(&c, 1, 0x2FFF, 0, buf, sizeof buf, 100000000, 0, &tx) == 0);
    CHECK(over_bus(&now) == CO_SDO_ABORTED && c.abort_by_server && c.abort_code == 0x06020000u);
    CHECK(co_sdo_download(&c, 1, 0x1000, 0, hb, 2, 100000000, 0, &tx) == 0);
    CHECK(over_bus(&now) == CO_SDO_ABORTED && c.abort_by_server);
    printf("drive model: write to 0x1000 aborted 0x%08X (%s)\n", c.abort_code, co_sdo_abort_text(c.abort_code));
}

int main(void)
{
    memset(&c, 0, sizeof c);
    test_expedited();
    test_segmented_upload();
    test_segmented_download();
    test_abort_and_timeout();
    test_drive_model_server();
    return CTEST_END("test_fw_sdo");
}
