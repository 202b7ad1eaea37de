/* test_drive.c - unit tests of the simulated CiA 301/402 drives (hil/plant/drive.c) against docs/can.md, driven like the firmware does. */
#include <math.h>
#include <stdio.h>
#include <string.h>
#include <sys/socket.h>
#include <unistd.h>

#include "ctest.h"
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
    if (dlc)
        memcpy(f.data, data, dlc);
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

/* One firmware cycle: the three RPDOs (same controlword, per-joint torque), then SYNC; time advances. */
static void cycle(uint16_t cw, const int16_t tq[3])
{
    hilp_frame in[4];
    for (int j = 0; j < 3; j++) {
        uint8_t d[5] = {(uint8_t)(cw & 0xFF), (uint8_t)(cw >> 8), (uint8_t)((uint16_t)tq[j] & 0xFF),
                        (uint8_t)((uint16_t)tq[j] >> 8), 10};
        in[j] = frame(0x201u + (uint32_t)j, 5, d);
    }
    in[3] = frame(0x080, 0, NULL);
    rx(in, 4);
    now += PERIOD;
}

static const hilp_frame *find(uint32_t id)
{
    for (int i = 0; i < nout; i++)
        if (out[i].id == id)
            return &out[i];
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
    if (!f)
        return 0;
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
    const double d2r = 3.14159265358979323846 / 180.0;
    double q0[6] = {0.2, 0.7, 0.0, 80.50 * d2r, -119.51 * d2r, -51.00 * d2r};
    CHECK(hilp_init(&plant, &cfg, q0) == FFD_OK);
    hilp_bus_default(&bus);
    now = 0.0;
    nout = hilp_bus_power_on(&bus, now, out, 64);
}

static const int16_t ZERO[3] = {0, 0, 0};

static void enable_all(void)
{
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
        CHECK(hilp_statusword(&bus, j) == 0x0240);
    }
    /* Pre-operational: no PDOs. */
    cycle(0x0006, ZERO);
    CHECK(find(0x181) == NULL);
    CHECK(bus.drive[0].state == HILP_SWITCH_ON_DISABLED);
    nmt(0x01, 0);
    CHECK(bus.drive[2].nmt == HILP_NMT_OPERATIONAL);
    cycle(0x0006, ZERO);
    CHECK(tpdo_sw(1) == 0x0221 && tpdo_sw(2) == 0x0221 && tpdo_sw(3) == 0x0221);
    cycle(0x0007, ZERO);
    CHECK(tpdo_sw(1) == 0x0223);
    cycle(0x000F, ZERO);
    CHECK(tpdo_sw(1) == 0x0227 && tpdo_sw(3) == 0x0227);
    /* The TPDO layout: position (int32 LE) and velocity (int16 LE) as hilp_measure gives them. */
    const hilp_frame *f = find(0x182);
    CHECK(f != NULL && f->dlc == 8);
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
    const double d2r = 3.14159265358979323846 / 180.0;
    double q0[6] = {0.2, 0.7, 0.0, 80.50 * d2r, -119.51 * d2r, -51.00 * d2r};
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
    CHECK(bus.drive[1].state == HILP_SWITCH_ON_DISABLED && tpdo_sw(2) == 0x0240);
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
    CHECK(tpdo_sw(1) == 0x0207);
    CHECK(plant.tau_cmd[0] > 0.0 && plant.tau_cmd[0] < 1.0);
    int k = 1;
    while (bus.drive[0].state == HILP_QUICK_STOP_ACTIVE && k < 50) {
        cycle(0x0002, ZERO);
        k++;
    }
    CHECK(k == 5); /* 5 SYNCs of 2 ms */
    CHECK(tpdo_sw(1) == 0x0240 && plant.tau_cmd[0] == 0.0);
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
    CHECK(hilp_statusword(&bus, 1) == 0x020F);
    cycle(0x000F, tq);
    CHECK(tpdo_sw(2) == 0x0208 && plant.tau_cmd[1] == 0.0 && plant.tau_cmd[0] == 1.0);
    /* Fault reset as the firmware sends it: 0x0000, 0x0080 (rising edge), 0x0000. */
    cycle(0x0000, ZERO);
    CHECK(tpdo_sw(2) == 0x0208);
    cycle(0x0080, ZERO);
    CHECK(tpdo_sw(2) == 0x0240 && emcy_code(2) == 0x0000);
    CHECK(bus.drive[1].emcy_code == 0);
    /* RPDO with the wrong length: EMCY 0x8210. */
    enable_all();
    uint8_t d[4] = {0x0F, 0, 0, 0};
    hilp_frame bad = frame(0x203, 4, d);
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
                if (out[i].id >= 0x701 && out[i].id <= 0x703)
                    hb[out[i].id - 0x701]++;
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
                if (t_emcy < 0)
                    t_emcy = now;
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
        if (find(0x701))
            hb0++;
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
    CHECK(bus.drive[2].state == HILP_SWITCH_ON_DISABLED && bus.drive[2].nmt == HILP_NMT_PRE_OPERATIONAL);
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
            uint8_t d[5] = {(uint8_t)cws[k], 0, 50, 0, 10};
            f = frame(0x201u + (uint32_t)j, 5, d);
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
                if (r.id == 0x181)
                    sw = (uint16_t)(r.data[0] | (r.data[1] << 8));
            }
        CHECK(tpdos == 3);
    }
    CHECK(sw == 0x0227);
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

int main(void)
{
    test_refuse_and_silent();
    test_pump();
    test_boot_and_enable();
    test_torque_and_quick_stop();
    test_faults();
    test_heartbeats();
    test_reset_node_and_ignored();
    return CTEST_END("test_hil_drive");
}
