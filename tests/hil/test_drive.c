/* test_drive.c - unit tests of the simulated CiA 301/402 drives (hil/plant/drive.c) against docs/can.md, driven like the firmware does. */
#include <math.h>
#include <stdio.h>
#include <string.h>
#include <sys/socket.h>
#include <unistd.h>

#include "ctest.h"
#include "paper.h"
#include "plant.h"

CTEST_STATE;

#define PERIOD 0.002

static hilp_config cfg;
static hilp_state plant;
static hilp_bus bus;
static hilp_frame out[64];
static int nout;
static double now;

static hilp_frame frame(uint32_t id, uint8_t dlc, const uint8_t *data)
{
    hilp_frame f;
    memset(&f, 0, sizeof f);
    f.id = id;
    f.dlc = dlc;
    if (dlc) memcpy(f.data, data, dlc);
    return f;
}

static void rx(const hilp_frame *in, int n)
{
    ffd_status st;
    nout = hilp_bus_rx(&bus, &plant, &cfg, in, n, now, PERIOD, out, 64, &st);
    CHECK(st == FFD_OK);
}

static void nmt(uint8_t cmd, uint8_t node)
{
    uint8_t d[2] = {cmd, node};
    hilp_frame f = frame(0x000, 2, d);
    rx(&f, 1);
}

/* One firmware cycle: the three RPDO1s (controlword, per-joint torque: the default mapping), then SYNC;
 * time advances. */
static void cycle(uint16_t cw, const int16_t tq[3])
{
    hilp_frame in[4];
    for (int j = 0; j < 3; j++) {
        uint8_t d[4] = {(uint8_t)(cw & 0xFF), (uint8_t)(cw >> 8), (uint8_t)((uint16_t)tq[j] & 0xFF),
                        (uint8_t)((uint16_t)tq[j] >> 8)};
        in[j] = frame(0x201u + (uint32_t)j, 4, d);
    }
    in[3] = frame(0x080, 0, NULL);
    rx(in, 4);
    now += PERIOD;
}

static const hilp_frame *find(uint32_t id)
{
    for (int i = 0; i < nout; i++)
        if (out[i].id == id) return &out[i];
    return NULL;
}

static uint16_t tpdo_sw(int node)
{
    const hilp_frame *f = find(0x180u + (uint32_t)node);
    return f ? (uint16_t)(f->data[0] | (f->data[1] << 8)) : 0xFFFF;
}

static int32_t tpdo_pos(int node)
{
    const hilp_frame *f = find(0x180u + (uint32_t)node);
    if (!f) return 0;
    return (int32_t)((uint32_t)f->data[2] | ((uint32_t)f->data[3] << 8) | ((uint32_t)f->data[4] << 16) |
                     ((uint32_t)f->data[5] << 24));
}

static uint16_t emcy_code(int node)
{
    const hilp_frame *f = find(0x080u + (uint32_t)node);
    return f ? (uint16_t)(f->data[0] | (f->data[1] << 8)) : 0xFFFF;
}

static void setup(void)
{
    hilp_config_default(&cfg);
    double q0[6];
    paper_initial_q(q0);
    CHECK(hilp_init(&plant, &cfg, q0) == FFD_OK);
    hilp_bus_default(&bus);
    for (int j = 0; j < 3; j++) /* cyclic synchronous torque, as the firmware's boot-up writes it */
        CHECK(hilp_drive_configure(&bus.drive[j], 0x6060, 0, 10) == 0);
    now = 0.0;
    nout = hilp_bus_power_on(&bus, now, out, 64);
}

static const int16_t ZERO[3] = {0, 0, 0};

/* Time passes on a quiet bus up to t (the drives' own clocks run). */
static void wait_until(double t)
{
    now = t;
    rx(NULL, 0);
}

/* Past the power-on initialisation (0x2104, 20 ms): Switch on disabled. */
static void settle(void)
{
    if (now < 0.020) wait_until(0.020);
}

static void enable_all(void)
{
    settle();
    nmt(0x01, 0);
    cycle(0x0006, ZERO);
    cycle(0x0007, ZERO);
    cycle(0x000F, ZERO);
}

static void test_boot_and_enable(void)
{
    setup();
    CHECK(nout == 3);
    for (int j = 0; j < 3; j++) {
        CHECK(out[j].id == 0x701u + (uint32_t)j && out[j].dlc == 1 && out[j].data[0] == 0x00);
        CHECK(hilp_statusword(&bus, &cfg, j) == 0x0200); /* Not ready to switch on: initialising */
    }
    wait_until(0.019);
    CHECK(bus.drive[0].state == HILP_NOT_READY);
    wait_until(0.020); /* 0x2104 = 20 ms: transition 1 by itself */
    for (int j = 0; j < 3; j++)
        CHECK(hilp_statusword(&bus, &cfg, j) == 0x0250);
    /* Pre-operational: no PDOs. */
    cycle(0x0006, ZERO);
    CHECK(find(0x181) == NULL);
    CHECK(bus.drive[0].state == HILP_SWITCH_ON_DISABLED);
    nmt(0x01, 0);
    CHECK(bus.drive[2].nmt == HILP_NMT_OPERATIONAL);
    cycle(0x0006, ZERO);
    CHECK(tpdo_sw(1) == 0x0231 && tpdo_sw(2) == 0x0231 && tpdo_sw(3) == 0x0231);
    cycle(0x0007, ZERO);
    CHECK(tpdo_sw(1) == 0x0233);
    cycle(0x000F, ZERO);
    CHECK(tpdo_sw(1) == 0x1237 && tpdo_sw(3) == 0x1237);
    /* The TPDO layout: TPDO1 statusword and position (int32 LE), TPDO2 velocity (int32 LE, 0x606C). */
    const hilp_frame *f = find(0x182);
    CHECK(f != NULL && f->dlc == 6);
    const hilp_frame *f2 = find(0x282);
    CHECK(f2 != NULL && f2->dlc == 4 &&
          (int32_t)((uint32_t)f2->data[0] | (uint32_t)f2->data[1] << 8 | (uint32_t)f2->data[2] << 16 |
                    (uint32_t)f2->data[3] << 24) == bus.drive[1].last_velocity);
    int32_t pos;
    int16_t vel;
    CHECK(tpdo_pos(2) == bus.drive[1].last_position);
    hilp_measure(&plant, &cfg, 1, &pos, &vel); /* at rest: the plant moved on by far less than a count */
    CHECK(pos - tpdo_pos(2) <= 4 && pos - tpdo_pos(2) >= -4);
    /* An NMT for another node changes nothing; for node 2 only node 2. */
    nmt(0x80, 2);
    CHECK(bus.drive[1].nmt == HILP_NMT_PRE_OPERATIONAL && bus.drive[0].nmt == HILP_NMT_OPERATIONAL);
}

/* Injections that a drill needs: a drive that refuses to enable, one whose error control is silent. */
static void test_refuse_and_silent(void)
{
    hilp_config_default(&cfg);
    double q0[6];
    paper_initial_q(q0);
    CHECK(hilp_init(&plant, &cfg, q0) == FFD_OK);
    hilp_bus_default(&bus);
    now = 0.0;
    bus.drive[0].inject = HILP_INJ_NO_HEARTBEAT;
    bus.drive[1].inject = HILP_INJ_REFUSE_ENABLE;
    nout = hilp_bus_power_on(&bus, now, out, 64);
    CHECK(nout == 2 && find(0x701) == NULL && find(0x702) != NULL); /* no boot-up from node 1 */
    enable_all();
    for (int k = 0; k < 60; k++) { /* 120 ms: heartbeats of nodes 2 and 3 only */
        cycle(0x000F, ZERO);
        CHECK(find(0x701) == NULL);
    }
    CHECK(bus.drive[0].state == HILP_OPERATION_ENABLED && bus.drive[2].state == HILP_OPERATION_ENABLED);
    CHECK(bus.drive[1].state == HILP_SWITCH_ON_DISABLED && tpdo_sw(2) == 0x0250);
    /* a refusing drive still leaves Operation enabled when told to */
    bus.drive[0].inject = HILP_INJ_REFUSE_ENABLE;
    cycle(0x0006, ZERO);
    CHECK(bus.drive[0].state == HILP_READY_TO_SWITCH_ON);
    cycle(0x0007, ZERO);
    CHECK(bus.drive[0].state == HILP_READY_TO_SWITCH_ON);
    CHECK(strcmp(hilp_state_name(HILP_OPERATION_ENABLED), "operation enabled") == 0);
    CHECK(strcmp(hilp_state_name(HILP_NOT_READY), "not ready to switch on") == 0);
    CHECK(strcmp(hilp_state_name((hilp_cia402)8), "?") == 0);
}

static void test_torque_and_quick_stop(void)
{
    setup();
    enable_all();
    int16_t tq[3] = {100, -50, 0}; /* 1 N m, -0.5 N m */
    int32_t p0 = 0;
    cycle(0x000F, tq);
    p0 = tpdo_pos(1);
    CHECK(plant.tau_cmd[0] == 1.0 && plant.tau_cmd[1] == -0.5 && plant.tau_cmd[2] == 0.0);
    for (int k = 0; k < 100; k++)
        cycle(0x000F, tq);
    CHECK(tpdo_pos(1) > p0 + 100); /* joint 1 turns positive */
    /* Quick stop (0x0002, torque 0): Quick stop active, torque ramps to 0 in 10 ms, Switch on disabled. */
    cycle(0x0002, ZERO);
    CHECK(tpdo_sw(1) == 0x0217);
    CHECK(plant.tau_cmd[0] > 0.0 && plant.tau_cmd[0] < 1.0);
    int k = 1;
    while (bus.drive[0].state == HILP_QUICK_STOP_ACTIVE && k < 50) {
        cycle(0x0002, ZERO);
        k++;
    }
    CHECK(k == 5); /* 5 SYNCs of 2 ms */
    CHECK(tpdo_sw(1) == 0x0250 && plant.tau_cmd[0] == 0.0);
    /* Not re-enabled by Enable operation (option code 2): needs Shutdown first. */
    cycle(0x000F, ZERO);
    CHECK(bus.drive[0].state == HILP_SWITCH_ON_DISABLED);
}

static void test_faults(void)
{
    setup();
    enable_all();
    int16_t tq[3] = {100, 100, 100};
    cycle(0x000F, tq);
    nout = hilp_bus_fault(&bus, 1, out, 64);
    CHECK(nout == 1 && out[0].id == 0x082 && out[0].dlc == 8);
    CHECK(emcy_code(2) == 0x2310 && out[0].data[2] == 0x03);
    CHECK(hilp_statusword(&bus, &cfg, 1) == 0x021F);
    cycle(0x000F, tq);
    CHECK(tpdo_sw(2) == 0x0218 && plant.tau_cmd[1] == 0.0 && plant.tau_cmd[0] == 1.0);
    /* Fault reset as the firmware sends it: 0x0000, 0x0080 (rising edge), 0x0000. */
    cycle(0x0000, ZERO);
    CHECK(tpdo_sw(2) == 0x0218);
    cycle(0x0080, ZERO);
    CHECK(tpdo_sw(2) == 0x0250 && emcy_code(2) == 0x0000);
    CHECK(hilp_od_get(&bus, &plant, &cfg, 1, 0x603F, 0) == 0 && hilp_od_get(&bus, &plant, &cfg, 1, 0x1001, 0) == 0);
    /* RPDO with the wrong length: EMCY 0x8210. */
    enable_all();
    uint8_t d[3] = {0x0F, 0, 0};
    hilp_frame bad = frame(0x203, 3, d);
    rx(&bad, 1);
    CHECK(emcy_code(3) == 0x8210);
}

static void test_heartbeats(void)
{
    setup();
    nmt(0x01, 0);
    /* One second of cycles with the firmware's heartbeat every 100 ms: 10 heartbeats per drive. */
    int hb[3] = {0, 0, 0};
    double t_last_hb = 0.0;
    for (int k = 0; k < 500; k++) {
        if (k % 50 == 0) {
            t_last_hb = now;
            uint8_t s = 0x05;
            hilp_frame f = frame(0x77F, 1, &s);
            rx(&f, 1);
            for (int i = 0; i < nout; i++)
                if (out[i].id >= 0x701 && out[i].id <= 0x703) hb[out[i].id - 0x701]++;
        }
        cycle(0x0000, ZERO);
        for (int i = 0; i < nout; i++)
            if (out[i].id >= 0x701 && out[i].id <= 0x703) {
                hb[out[i].id - 0x701]++;
                CHECK(out[i].data[0] == 0x05);
            }
    }
    CHECK(hb[0] == 9 && hb[1] == 9 && hb[2] == 9); /* at 0.1 ... 0.9 s, after the boot-up at 0 */
    CHECK(bus.drive[0].emcy_sent == 0);
    /* The firmware's heartbeat stops: after 300 ms every drive raises EMCY 0x8130, once. */
    enable_all();
    int emcy = 0;
    double t_lost = t_last_hb;
    double t_emcy = -1.0;
    for (int k = 0; k < 250; k++) {
        cycle(0x000F, ZERO);
        for (int i = 0; i < nout; i++)
            if (out[i].id >= 0x081 && out[i].id <= 0x083) {
                emcy++;
                CHECK(out[i].data[0] == 0x30 && out[i].data[1] == 0x81);
                if (t_emcy < 0) t_emcy = now;
            }
    }
    CHECK(emcy == 3);
    CHECK(t_emcy - t_lost > 0.3 && t_emcy - t_lost < 0.31); /* consumer time 300 ms */
    CHECK(bus.drive[0].state == HILP_FAULT);
    /* Injected: a drive that stops its heartbeat and its TPDOs, and a stuck encoder. */
    setup();
    enable_all();
    bus.drive[0].inject = HILP_INJ_NO_HEARTBEAT | HILP_INJ_NO_TPDO;
    bus.drive[1].inject = HILP_INJ_ENCODER_STUCK;
    int16_t tq[3] = {0, 200, 0};
    cycle(0x000F, tq);
    int32_t stuck = tpdo_pos(2);
    int hb0 = 0;
    for (int k = 0; k < 200; k++) {
        cycle(0x000F, tq);
        CHECK(find(0x181) == NULL);
        if (find(0x701)) hb0++;
    }
    CHECK(hb0 == 0);
    CHECK(tpdo_pos(2) == stuck);
    int32_t real;
    int16_t v;
    hilp_measure(&plant, &cfg, 1, &real, &v);
    CHECK(real != stuck);
}

static void test_reset_node_and_ignored(void)
{
    setup();
    enable_all();
    nmt(0x81, 3);
    CHECK(nout >= 1 && find(0x703) != NULL && find(0x703)->data[0] == 0x00);
    CHECK(bus.drive[2].state == HILP_NOT_READY && bus.drive[2].nmt == HILP_NMT_PRE_OPERATIONAL);
    wait_until(now + 0.020);
    CHECK(bus.drive[2].state == HILP_SWITCH_ON_DISABLED);
    CHECK(bus.drive[0].state == HILP_OPERATION_ENABLED);
    long ign = bus.frames_ignored;
    uint8_t d[1] = {1};
    hilp_frame other = frame(0x555, 1, d);
    rx(&other, 1);
    CHECK(bus.frames_ignored == ign + 1);
    /* Output overflow is counted, never written past max_out. */
    ffd_status st;
    hilp_frame in = frame(0x080, 0, NULL);
    hilp_frame small[1];
    int n = hilp_bus_rx(&bus, &plant, &cfg, &in, 1, now, PERIOD, small, 1, &st);
    CHECK(n == 1 && bus.out_overflow >= 1);
}

/* hilp_bus_pump over a datagram socket pair standing in for vcan0: a whole enable sequence. */
static void test_pump(void)
{
    setup();
    settle();
    int sv[2];
    CHECK(socketpair(AF_UNIX, SOCK_SEQPACKET, 0, sv) == 0);
    int fw = sv[0], pl = sv[1];
    uint64_t rng = 12345;
    ffd_status st;
    uint8_t start[2] = {0x01, 0};
    hilp_frame f = frame(0x000, 2, start);
    CHECK(write(fw, &f, sizeof f) == (ssize_t)sizeof f);
    CHECK(hilp_bus_pump(pl, &bus, &plant, &cfg, now, PERIOD, 20, 0.0, &rng, &st) == 0); /* no SYNC: timeout */
    CHECK(bus.drive[0].nmt == HILP_NMT_OPERATIONAL);
    uint16_t cws[4] = {0x0006, 0x0007, 0x000F, 0x000F};
    uint16_t sw = 0;
    for (int k = 0; k < 4; k++) {
        for (int j = 0; j < 3; j++) {
            uint8_t d[4] = {(uint8_t)cws[k], 0, 50, 0};
            f = frame(0x201u + (uint32_t)j, 4, d);
            CHECK(write(fw, &f, sizeof f) == (ssize_t)sizeof f);
        }
        f = frame(0x080, 0, NULL);
        CHECK(write(fw, &f, sizeof f) == (ssize_t)sizeof f);
        CHECK(hilp_bus_pump(pl, &bus, &plant, &cfg, now, PERIOD, 1000, 0.0, &rng, &st) == 1);
        CHECK(st == FFD_OK);
        now += PERIOD;
        int tpdos = 0;
        hilp_frame r;
        while (recv(fw, &r, sizeof r, MSG_DONTWAIT) == (ssize_t)sizeof r)
            if (r.id >= 0x181 && r.id <= 0x183) {
                tpdos++;
                if (r.id == 0x181) sw = (uint16_t)(r.data[0] | (r.data[1] << 8));
            }
        CHECK(tpdos == 3);
    }
    CHECK(sw == 0x1237);
    CHECK(plant.tau_cmd[0] == 0.5);
    /* With loss 1 nothing gets through either way. */
    f = frame(0x080, 0, NULL);
    CHECK(write(fw, &f, sizeof f) == (ssize_t)sizeof f);
    long syncs = bus.syncs;
    CHECK(hilp_bus_pump(pl, &bus, &plant, &cfg, now, PERIOD, 10, 1.0, &rng, &st) == 0);
    CHECK(bus.syncs == syncs);
    close(fw);
    close(pl);
}

/* --- SDO client side of the tests (CiA 301 7.2.4.3) --- */

static const hilp_frame *sdo(int node, const uint8_t req[8])
{
    hilp_frame f = frame(0x600u + (uint32_t)node, 8, req);
    rx(&f, 1);
    return find(0x580u + (uint32_t)node);
}

static uint32_t le32(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}

/* Expedited upload; the value, or the abort code with *aborted = 1. */
static uint32_t sdo_read(int node, uint16_t index, uint8_t sub, int *aborted)
{
    uint8_t req[8] = {0x40, (uint8_t)index, (uint8_t)(index >> 8), sub, 0, 0, 0, 0};
    const hilp_frame *r = sdo(node, req);
    *aborted = r == NULL || r->data[0] == 0x80;
    return r ? le32(r->data + 4) : 0;
}

/* Expedited download of size bytes; 0 or the abort code. */
static uint32_t sdo_write(int node, uint16_t index, uint8_t sub, uint32_t v, int size)
{
    uint8_t req[8] = {(uint8_t)(0x23 | ((4 - size) << 2)),
                      (uint8_t)index,
                      (uint8_t)(index >> 8),
                      sub,
                      (uint8_t)v,
                      (uint8_t)(v >> 8),
                      (uint8_t)(v >> 16),
                      (uint8_t)(v >> 24)};
    const hilp_frame *r = sdo(node, req);
    if (r == NULL) return 0xFFFFFFFFu;
    if (r->data[0] == 0x80) return le32(r->data + 4);
    return r->data[0] == 0x60 && r->data[1] == req[1] && r->data[2] == req[2] && r->data[3] == sub ? 0 : 1;
}

static void test_sdo_server(void)
{
    setup();
    settle(); /* pre-operational: SDO works, PDOs do not */
    int ab;
    CHECK(sdo_read(1, 0x1000, 0, &ab) == 0x00020192 && !ab);
    CHECK(sdo_read(2, 0x1018, 1, &ab) == 0x004F5646 && !ab);
    CHECK(sdo_read(2, 0x1018, 4, &ab) == 2 && !ab);   /* serial number: the node id */
    CHECK(sdo_read(1, 0x6076, 0, &ab) == 100 && !ab); /* rated torque the scaling depends on */
    CHECK(sdo_read(1, 0x6091, 1, &ab) == 100 && sdo_read(1, 0x6091, 2, &ab) == 1);
    CHECK(sdo_read(1, 0x608F, 1, &ab) == 524288 && sdo_read(1, 0x608F, 2, &ab) == 100);
    /* expedited: a 1-byte upload says n = 3 unused bytes */
    uint8_t up[8] = {0x40, 0x01, 0x10, 0, 0, 0, 0, 0};
    CHECK(sdo(1, up)->data[0] == 0x4F);
    CHECK(sdo_write(1, 0x1017, 0, 250, 2) == 0 && sdo_read(1, 0x1017, 0, &ab) == 250);
    /* abort codes (CiA 301 table 22) */
    CHECK(sdo_write(1, 0x1234, 0, 1, 1) == 0x06020000); /* no object */
    CHECK(sdo_write(1, 0x1018, 9, 1, 4) == 0x06090011); /* no sub-index */
    CHECK(sdo_write(1, 0x1000, 0, 1, 4) == 0x06010002); /* read only */
    CHECK(sdo_write(1, 0x1017, 0, 1, 4) == 0x06070012); /* 4 bytes into UNSIGNED16 */
    CHECK(sdo_write(1, 0x1017, 0, 1, 1) == 0x06070013);
    CHECK(sdo_write(1, 0x6060, 0, 3, 1) == 0x06090030); /* profile position: not supported (0x6502) */
    CHECK(sdo_write(1, 0x605A, 0, 9, 2) == 0x06090030);
    CHECK(sdo_write(1, 0x1400, 1, 0x705, 4) == 0x06090030); /* a heartbeat COB-id for an RPDO */
    uint8_t block[8] = {0xC0, 0x00, 0x10, 0, 0, 0, 0, 0};
    const hilp_frame *r = sdo(1, block);
    CHECK(r && r->data[0] == 0x80 && le32(r->data + 4) == 0x05040001); /* block transfer */
    /* segmented upload of the device name, toggling */
    uint8_t init[8] = {0x40, 0x08, 0x10, 0, 0, 0, 0, 0};
    r = sdo(1, init);
    CHECK(r && r->data[0] == 0x41 && le32(r->data + 4) == 15);
    char name[32] = {0};
    int got = 0, t = 0, last = 0;
    for (int i = 0; i < 5 && !last; i++) {
        uint8_t seg[8] = {(uint8_t)(0x60 | (t << 4)), 0, 0, 0, 0, 0, 0, 0};
        r = sdo(1, seg);
        CHECK(r && (r->data[0] >> 5) == 0 && ((r->data[0] >> 4) & 1) == t);
        if (!r) break;
        int n = 7 - ((r->data[0] >> 1) & 7);
        memcpy(name + got, r->data + 1, (size_t)n);
        got += n;
        last = r->data[0] & 1;
        t ^= 1;
    }
    CHECK(last && got == 15 && strcmp(name, "OVF joint drive") == 0);
    /* a wrong toggle aborts */
    r = sdo(1, init);
    uint8_t bad[8] = {0x70, 0, 0, 0, 0, 0, 0, 0};
    r = sdo(1, bad);
    CHECK(r && r->data[0] == 0x80 && le32(r->data + 4) == 0x05030000);
    /* segmented download of 0x1017 (2 bytes, sized) */
    uint8_t dl[8] = {0x21, 0x17, 0x10, 0x00, 2, 0, 0, 0};
    r = sdo(1, dl);
    CHECK(r && r->data[0] == 0x60);
    uint8_t seg[8] = {(uint8_t)(0x00 | ((7 - 2) << 1) | 1), 0x2C, 0x01, 0, 0, 0, 0, 0};
    r = sdo(1, seg);
    CHECK(r && r->data[0] == 0x20 && sdo_read(1, 0x1017, 0, &ab) == 300);
    /* a segmented transfer the client abandons is aborted by the server after 1 s */
    r = sdo(1, dl);
    wait_until(now + 1.1);
    r = find(0x581);
    CHECK(r && r->data[0] == 0x80 && le32(r->data + 4) == 0x05040000 && r->data[1] == 0x17);
    /* NMT stopped: no SDO */
    nmt(0x02, 1);
    CHECK(sdo(1, up) == NULL);
}

/* PDO remapping by the CiA 301 procedure: drive 1's TPDO2 carries 0x6061 and 0x6077 instead of 0x606C. */
static void test_pdo_mapping(void)
{
    setup();
    settle();
    CHECK(sdo_write(1, 0x1A00, 0, 0, 1) == 0x06010000); /* TPDO1 is valid: its mapping is fixed */
    CHECK(sdo_write(1, 0x1A00, 1, 0x60610008, 4) == 0x06010000);
    CHECK(sdo_write(1, 0x1801, 1, 0x80000281, 4) == 0);
    CHECK(sdo_write(1, 0x1A01, 0, 0, 1) == 0);
    CHECK(sdo_write(1, 0x1A01, 1, 0x60400010, 4) == 0); /* written, checked at sub 0 */
    CHECK(sdo_write(1, 0x1A01, 1, 0x60610008, 4) == 0);
    CHECK(sdo_write(1, 0x1A01, 2, 0x60770010, 4) == 0);
    CHECK(sdo_write(1, 0x1A01, 3, 0x60760020, 4) == 0);
    CHECK(sdo_write(1, 0x1A01, 0, 3, 1) == 0x06040041); /* 0x6076 is not mappable */
    CHECK(sdo_write(1, 0x1A01, 0, 9, 1) == 0x06040042);
    CHECK(sdo_write(1, 0x1A01, 0, 2, 1) == 0);
    CHECK(sdo_write(1, 0x1801, 1, 0x00000281, 4) == 0);          /* valid again */
    CHECK(sdo_write(1, 0x1801, 1, 0x00000282, 4) == 0x06090030); /* COB-id only through invalid */
    /* an RPDO cannot map a read-only object */
    CHECK(sdo_write(1, 0x1401, 1, 0x80000301, 4) == 0 && sdo_write(1, 0x1601, 1, 0x60410010, 4) == 0);
    CHECK(sdo_write(1, 0x1601, 0, 1, 1) == 0x06040041);
    nmt(0x01, 0);
    cycle(0x0006, ZERO);
    cycle(0x000F, ZERO);
    const hilp_frame *f = find(0x281);
    CHECK(f && f->dlc == 3 && f->data[0] == 10 && f->data[1] == 0 && f->data[2] == 0); /* CST, no torque */
    CHECK(find(0x282) && find(0x282)->dlc == 4); /* drive 2 keeps its TPDO2: velocity, 32 bits */
    /* TPDO type 4: every 4th SYNC */
    CHECK(sdo_write(2, 0x1800, 2, 4, 1) == 0);
    int sent = 0;
    for (int k = 0; k < 12; k++) {
        cycle(0x000F, ZERO);
        sent += find(0x182) != NULL;
    }
    CHECK(sent == 3);
    /* NMT Reset communication restores the mapping and keeps the CiA 402 state */
    CHECK(bus.drive[0].state == HILP_OPERATION_ENABLED);
    CHECK(sdo_write(1, 0x1017, 0, 0, 2) == 0); /* heartbeat off: the boot-up is the only 0x701 */
    nmt(0x82, 1);
    CHECK(find(0x701) && find(0x701)->data[0] == 0x00 && bus.drive[0].nmt == HILP_NMT_PRE_OPERATIONAL);
    CHECK(bus.drive[0].state == HILP_OPERATION_ENABLED);
    int ab;
    CHECK(sdo_read(1, 0x1017, 0, &ab) == 100 && sdo_read(1, 0x1801, 1, &ab) == 0x281);
    CHECK(sdo_read(1, 0x1A01, 0, &ab) == 1 && sdo_read(1, 0x1A01, 1, &ab) == 0x606C0020);
    /* ... the whole node: the state machine restarts too */
    nmt(0x81, 1);
    CHECK(bus.drive[0].state == HILP_NOT_READY);
}

/* The state machine on the drive's own clock, in pre-operational, with switch-on, enable and brake
 * delays: the statusword shows each state only once it is reached. */
static void test_delays_and_own_clock(void)
{
    setup();
    for (int j = 0; j < 3; j++) {
        CHECK(hilp_drive_configure(&bus.drive[j], 0x2100, 0, 5) == 0);
        CHECK(hilp_drive_configure(&bus.drive[j], 0x2101, 0, 20) == 0);
        CHECK(hilp_drive_configure(&bus.drive[j], 0x2102, 0, 300) == 0);
        CHECK(hilp_drive_configure(&bus.drive[j], 0x2104, 0, 50) == 0);
    }
    nout = hilp_bus_power_on(&bus, now, out, 64);
    wait_until(0.049);
    CHECK(bus.drive[0].state == HILP_NOT_READY);
    CHECK(sdo_write(1, 0x6040, 0, 0x06, 2) == 0); /* not evaluated while initialising */
    wait_until(0.050);
    CHECK(bus.drive[0].state == HILP_READY_TO_SWITCH_ON); /* 1, then 2 with the latched Shutdown */
    /* no SYNC, no NMT start: the controlword by SDO, time passing on a quiet bus */
    CHECK(sdo_write(1, 0x6060, 0, 10, 1) == 0);
    CHECK(sdo_write(1, 0x6040, 0, 0x0F, 2) == 0);
    int ab;
    CHECK(sdo_read(1, 0x6041, 0, &ab) == 0x0231);
    wait_until(0.0549);
    CHECK(bus.drive[0].state == HILP_READY_TO_SWITCH_ON);
    wait_until(0.055);
    CHECK(bus.drive[0].state == HILP_SWITCHED_ON); /* switch-on delay 5 ms, then 4 by itself */
    wait_until(0.374);
    CHECK(sdo_read(1, 0x6041, 0, &ab) == 0x0233);
    wait_until(0.375); /* enable 20 ms + brake 300 ms */
    CHECK(sdo_read(1, 0x6041, 0, &ab) == 0x1237 && sdo_read(1, 0x6061, 0, &ab) == 10);
    /* a changed command cancels a transition under way */
    CHECK(sdo_write(1, 0x6040, 0, 0x07, 2) == 0);
    CHECK(bus.drive[0].state == HILP_SWITCHED_ON);
    CHECK(sdo_write(1, 0x6040, 0, 0x0F, 2) == 0);
    wait_until(now + 0.1);
    CHECK(sdo_write(1, 0x6040, 0, 0x06, 2) == 0);
    wait_until(now + 0.3);
    CHECK(bus.drive[0].state == HILP_READY_TO_SWITCH_ON);
}

static void test_quick_stop_options(void)
{
    int16_t tq[3] = {100, 100, 100};
    /* 6: ramp, then stay in Quick stop active; Enable operation returns (16), Disable voltage leaves (12) */
    setup();
    CHECK(hilp_drive_configure(&bus.drive[0], 0x605A, 0, 6) == 0);
    CHECK(hilp_drive_configure(&bus.drive[1], 0x605A, 0, 0) == 0);
    enable_all();
    cycle(0x000F, tq);
    cycle(0x0002, ZERO);
    CHECK(bus.drive[1].state == HILP_SWITCH_ON_DISABLED && plant.tau_cmd[1] == 0.0); /* 0: no ramp */
    CHECK(bus.drive[2].state == HILP_QUICK_STOP_ACTIVE && plant.tau_cmd[2] > 0.0);
    for (int k = 0; k < 10; k++)
        cycle(0x0002, ZERO);
    CHECK(bus.drive[0].state == HILP_QUICK_STOP_ACTIVE && plant.tau_cmd[0] == 0.0);
    CHECK(bus.drive[2].state == HILP_SWITCH_ON_DISABLED); /* 2: done after 10 ms */
    cycle(0x000F, tq);
    CHECK(bus.drive[0].state == HILP_OPERATION_ENABLED && plant.tau_cmd[0] == 1.0);
    cycle(0x0002, ZERO);
    cycle(0x0000, ZERO);
    CHECK(bus.drive[0].state == HILP_SWITCH_ON_DISABLED);
    /* 2: Disable voltage during the ramp does not cut it short */
    setup();
    enable_all();
    cycle(0x000F, tq);
    cycle(0x0002, ZERO);
    cycle(0x0000, ZERO);
    CHECK(bus.drive[0].state == HILP_QUICK_STOP_ACTIVE && plant.tau_cmd[0] > 0.0);
    for (int k = 0; k < 4; k++)
        cycle(0x0000, ZERO);
    CHECK(bus.drive[0].state == HILP_SWITCH_ON_DISABLED && plant.tau_cmd[0] == 0.0);
}

/* A fault reset succeeds only once the fault's cause is gone. */
static void test_fault_reset_needs_cause_gone(void)
{
    setup();
    enable_all();
    bus.drive[0].inject = HILP_INJ_FAULT;
    cycle(0x000F, ZERO);
    CHECK(emcy_code(1) == 0x2310);
    cycle(0x000F, ZERO);
    CHECK(bus.drive[0].state == HILP_FAULT);
    cycle(0x0000, ZERO);
    cycle(0x0080, ZERO);
    CHECK(bus.drive[0].state == HILP_FAULT && tpdo_sw(1) == 0x0218); /* still over current */
    bus.drive[0].inject = 0;
    cycle(0x0080, ZERO);
    CHECK(bus.drive[0].state == HILP_FAULT); /* no new edge */
    cycle(0x0000, ZERO);
    cycle(0x0080, ZERO);
    CHECK(bus.drive[0].state == HILP_SWITCH_ON_DISABLED && emcy_code(1) == 0x0000);
    /* the firmware's heartbeat lost: Fault until it is back */
    setup();
    enable_all();
    uint8_t op = 0x05;
    hilp_frame hb = frame(0x77F, 1, &op);
    rx(&hb, 1);
    for (int k = 0; k < 200; k++)
        cycle(0x000F, ZERO);
    CHECK(bus.drive[0].state == HILP_FAULT && (bus.drive[0].fault_cause & HILP_CAUSE_HEARTBEAT));
    CHECK(hilp_od_get(&bus, &plant, &cfg, 0, 0x1001, 0) == 0x11); /* generic + communication */
    cycle(0x0000, ZERO);
    cycle(0x0080, ZERO);
    CHECK(bus.drive[0].state == HILP_FAULT);
    rx(&hb, 1);
    cycle(0x0000, ZERO);
    cycle(0x0080, ZERO);
    CHECK(bus.drive[0].state == HILP_SWITCH_ON_DISABLED);
    CHECK(hilp_od_get(&bus, &plant, &cfg, 0, 0x1003, 0) == 1 &&
          hilp_od_get(&bus, &plant, &cfg, 0, 0x1003, 1) == 0x8130);
}

/* Statusword bits 4, 9, 11, 12 and the modes display: a drive in CSP ignores the target torque. */
static void test_statusword_and_modes(void)
{
    setup();
    enable_all();
    int16_t big[3] = {500, 0, 0}; /* 5 N m > the 4 N m torque limit */
    cycle(0x000F, big);
    CHECK(tpdo_sw(1) == 0x1A37 && tpdo_sw(2) == 0x1237); /* 11: internal limit active */
    hilp_frame in[2];
    CHECK(hilp_drive_configure(&bus.drive[0], 0x6060, 0, 8) == 0); /* cyclic synchronous position */
    uint8_t csp[4] = {0x0F, 0, 100, 0};
    in[0] = frame(0x201, 4, csp);
    in[1] = frame(0x080, 0, NULL);
    rx(in, 2);
    now += PERIOD;
    CHECK(tpdo_sw(1) == 0x0237 && plant.tau_cmd[0] == 0.0); /* 12 clear: target ignored */
    CHECK(hilp_od_get(&bus, &plant, &cfg, 0, 0x6061, 0) == 8);
    CHECK(hilp_drive_configure(&bus.drive[0], 0x6060, 0, 1) == 0x06090030); /* profile position: refused */
    rx(in, 2);
    CHECK(hilp_od_get(&bus, &plant, &cfg, 0, 0x6061, 0) == 8);
}

/* EMCY codes of CiA 301: RPDO too short (0x8210, not processed), too long (0x8220, processed). */
static void test_emcy_codes(void)
{
    setup();
    enable_all();
    uint8_t d[5] = {0x0F, 0, 50, 0, 10};
    hilp_frame in[2] = {frame(0x201, 5, d), frame(0x080, 0, NULL)};
    rx(in, 2);
    now += PERIOD;
    CHECK(emcy_code(1) == 0x8220 && find(0x081)->data[2] == 0x11);
    CHECK(bus.drive[0].state == HILP_OPERATION_ENABLED && plant.tau_cmd[0] == 0.5);
    in[0] = frame(0x201, 3, d);
    d[2] = 80;
    rx(in, 2);
    CHECK(emcy_code(1) == 0x8210 && plant.tau_cmd[0] == 0.5);
}

/* The CiA 301 SYNC counter: the plant advances by the periods the counter says have passed. */
static void test_sync_counter(void)
{
    setup();
    for (int j = 0; j < 3; j++)
        CHECK(hilp_drive_configure(&bus.drive[j], 0x1019, 0, 10) == 0);
    CHECK(hilp_drive_configure(&bus.drive[0], 0x1019, 0, 1) == 0x06090030);
    enable_all();
    double t0 = plant.t;
    const uint8_t seq[] = {1, 2, 3, 5, 5, 6, 9, 10, 1, 2};
    for (size_t i = 0; i < sizeof seq; i++) {
        hilp_frame f = frame(0x080, 1, &seq[i]);
        rx(&f, 1);
        CHECK(find(0x181) != NULL); /* every SYNC is answered */
    }
    /* 1 + 1 + 1 + 2 + 0 + 1 + 3 + 1 + 1 + 1 periods */
    CHECK_NEAR(plant.t - t0, 12 * PERIOD, 1e-12);
    CHECK(plant.sync_jumps == 2 && plant.sync_skipped == 3 && plant.sync_repeats == 1);
    hilp_frame plain = frame(0x080, 0, NULL);
    rx(&plain, 1);
    CHECK_NEAR(plant.t - t0, 13 * PERIOD, 1e-12);
    CHECK(plant.sync_periods >= 13);
}

/* The drive's EDS (drives/ovf-drive.eds) describes exactly this object dictionary; a DCF commissions. */
static void test_eds_and_dcf(void)
{
    static char text[200000];
    FILE *fp = fopen("drives/ovf-drive.eds", "rb");
    CHECK(fp != NULL);
    if (!fp) return;
    size_t n = fread(text, 1, sizeof text - 1, fp);
    fclose(fp);
    text[n] = 0;
    hilp_drive_emu a, b;
    hilp_drive_init(&a, 5);
    hilp_drive_init(&b, 5);
    char err[160] = "";
    int loaded = hilp_drive_load_dcf(&a, text, 1, err, sizeof err);
    CHECK(loaded > 100);
    if (loaded < 0) fprintf(stderr, "%s\n", err);
    CHECK(memcmp(a.od_init, b.od_init, sizeof a.od_init) == 0); /* DefaultValues = built-in defaults */
    /* slots in index / sub-index order, each found again by its address (the lookup's premise) */
    uint16_t ix, prev_ix = 0;
    uint8_t sx, prev_sx = 0;
    uint16_t dt;
    const char *acc, *txt, *on, *nm;
    int pdo, rel, ordered = 1, found = 1;
    int64_t def;
    for (int k = 0; hilp_od_describe(k, &ix, &sx, &dt, &acc, &pdo, &def, &rel, &txt, &on, &nm); k++) {
        ordered &= k == 0 || ((uint32_t)ix << 8 | sx) > ((uint32_t)prev_ix << 8 | prev_sx);
        found &= hilp_od_slot(ix, sx) == k;
        prev_ix = ix;
        prev_sx = sx;
    }
    CHECK(ordered && found);
    CHECK(a.od[hilp_od_slot(0x1800, 1)] == 0x185); /* $NODEID+0x180 */
    const char *dcf = "[1017]\nParameterName=Producer heartbeat time\nObjectType=0x7\nDataType=0x0006\n"
                      "AccessType=rw\nDefaultValue=100\nParameterValue=50\n"
                      "[1400sub1]\nDataType=0x0007\nAccessType=rw\nParameterValue=$NODEID+0x210\n";
    CHECK(hilp_drive_load_dcf(&a, dcf, 0, err, sizeof err) == 2);
    CHECK(a.od_init[hilp_od_slot(0x1017, 0)] == 50 && a.od[hilp_od_slot(0x1400, 1)] == 0x215);
    CHECK(hilp_drive_load_dcf(&a, "[1017]\nDataType=0x0006\nAccessType=rw\n", 1, err, sizeof err) == -1);
    CHECK(strstr(err, "missing") != NULL);
    CHECK(hilp_drive_load_dcf(&a, "[1F80]\nDataType=0x0007\nAccessType=rw\n", 0, err, sizeof err) == -1);
    CHECK(strstr(err, "no such object") != NULL);
    CHECK(hilp_drive_load_dcf(&a, "[1017]\nObjectType=0x7\nDataType=0x0007\nAccessType=rw\n", 0, err, sizeof err) ==
          -1);
    CHECK(hilp_drive_load_dcf(&a, "[1018sub1]\nDataType=0x0007\nAccessType=ro\nDefaultValue=7\n", 0, err, sizeof err) ==
          -1);
    CHECK(hilp_drive_load_dcf(&a, "[6060]\nObjectType=0x7\nDataType=0x0002\nAccessType=rw\nParameterValue=3\n", 0, err,
                              sizeof err) == -1);
    CHECK(a.od_init[hilp_od_slot(0x1017, 0)] == 50); /* a refused file changes nothing */
}

int main(void)
{
    test_refuse_and_silent();
    test_pump();
    test_boot_and_enable();
    test_torque_and_quick_stop();
    test_faults();
    test_heartbeats();
    test_reset_node_and_ignored();
    test_sdo_server();
    test_pdo_mapping();
    test_delays_and_own_clock();
    test_quick_stop_options();
    test_fault_reset_needs_cause_gone();
    test_statusword_and_modes();
    test_emcy_codes();
    test_sync_counter();
    test_eds_and_dcf();
    return CTEST_END("test_hil_drive");
}
