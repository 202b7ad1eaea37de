/* test_fw_seam_lockstep.c - the seam's lockstep clock: tick end and release frames, announced frames and datagrams, order, command ticks, pinning, refusal off vcan. */
#define _GNU_SOURCE /* sched_getaffinity, CPU_COUNT */
#include <sched.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include <arpa/inet.h>
#include <linux/can.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include "ctest.h"
#include "seam.h"

CTEST_STATE;

/* The simulator's side: a datagram socket pair stands in for the CAN socket (one struct can_frame
 * per datagram, as SocketCAN raw delivers them), a UDP socket sends the vision datagrams. */
static int sim_can = -1, sim_udp = -1;
static struct sockaddr_in fw_udp;

static void send_frame(uint32_t id, const uint8_t *data, uint8_t len)
{
    struct can_frame cf;
    memset(&cf, 0, sizeof cf);
    cf.can_id = id;
    cf.can_dlc = len;
    memcpy(cf.data, data, len);
    CHECK(send(sim_can, &cf, sizeof cf, 0) == (ssize_t)sizeof cf);
}

static void send_release(uint32_t counter, uint8_t frames, uint8_t dgrams, uint8_t flags)
{
    uint8_t d[FW_LOCKSTEP_RELEASE_LEN] = {(uint8_t)counter,
                                          (uint8_t)(counter >> 8),
                                          (uint8_t)(counter >> 16),
                                          (uint8_t)(counter >> 24),
                                          frames,
                                          dgrams,
                                          flags};
    send_frame(FW_LOCKSTEP_COB_ID, d, sizeof d);
}

/* The next frame the firmware sent: its id and data. */
static void next_sent(struct can_frame *cf)
{
    memset(cf, 0, sizeof *cf);
    CHECK(recv(sim_can, cf, sizeof *cf, 0) == (ssize_t)sizeof *cf);
}

/* The firmware's tick end of tick n, announcing frames frames with digest d (0: not checked). */
static void expect_tick_end(uint32_t n, uint32_t frames, uint16_t digest)
{
    struct can_frame cf;
    next_sent(&cf);
    CHECK(cf.can_id == FW_LOCKSTEP_TICK_END_COB_ID && cf.can_dlc == FW_LOCKSTEP_TICK_END_LEN);
    uint32_t t =
        (uint32_t)cf.data[0] | (uint32_t)cf.data[1] << 8 | (uint32_t)cf.data[2] << 16 | (uint32_t)cf.data[3] << 24;
    CHECK(t == n);
    CHECK(((uint32_t)cf.data[4] | (uint32_t)cf.data[5] << 8) == frames);
    CHECK(((uint16_t)(cf.data[6] | cf.data[7] << 8)) == digest);
}

static void send_dgram(const char *text)
{
    CHECK(sendto(sim_udp, text, strlen(text), 0, (const struct sockaddr *)&fw_udp, sizeof fw_udp) ==
          (ssize_t)strlen(text));
}

static int tick(struct fw_seam *s, uint64_t *now_ns)
{
    uint32_t overruns = 99, late_us = 99;
    int r = fw_seam_clock_wait(s, now_ns, &overruns, &late_us);
    CHECK(r != 0 || (overruns == 0 && late_us == 0));
    return r;
}

static void test_refused_off_virtual_can(void)
{
    struct fw_seam s;
    memset(&s, 0, sizeof s);
    s.can_fd = s.udp_fd = -1;
    /* the loopback interface is no CAN bus at all: lockstep must not start (and says why on stderr) */
    CHECK(fw_seam_lockstep_enable(&s, "lo") == -1);
    CHECK(fw_seam_lockstep_enable(&s, "no-such-if0") == -1);
    CHECK(s.lockstep == 0);
}

/* A lockstep seam at 100 Hz whose bus is a socket pair (the simulator's end: sim_can) and whose
 * vision socket the simulator reaches from sim_udp. */
static void open_lockstep_seam(struct fw_seam *s)
{
    int sv[2];
    CHECK(socketpair(AF_UNIX, SOCK_DGRAM, 0, sv) == 0);
    sim_can = sv[1];
    memset(s, 0, sizeof *s);
    s->can_fd = sv[0];
    CHECK(fw_seam_udp_open(s, "127.0.0.1", 0, "0.0.0.0", 0) == 0);
    socklen_t sl = sizeof fw_udp;
    CHECK(getsockname(s->udp_fd, (struct sockaddr *)&fw_udp, &sl) == 0);
    sim_udp = socket(AF_INET, SOCK_DGRAM, 0);
    CHECK(sim_udp >= 0);
    s->lockstep = 1; /* what fw_seam_lockstep_enable sets on a vcan interface */
    CHECK(fw_seam_clock_start(s, 100, 1.0) == 0);
}

/* The simulator's ends, after the seam's close (which sends the last tick end to sim_can). */
static void close_sim_ends(void)
{
    (void)close(sim_can);
    (void)close(sim_udp);
    sim_can = sim_udp = -1;
}

static void test_ticks_follow_the_releases(void)
{
    struct fw_seam s;
    open_lockstep_seam(&s);
    struct fw_can_frame f[8];
    struct fw_dgram g[4];
    uint64_t now = 0;

    /* the lockstep loop runs on one CPU only: its frames reach the bus in send order */
    cpu_set_t set;
    CHECK(sched_getaffinity(0, sizeof set, &set) == 0 && CPU_COUNT(&set) == 1);

    /* tick 1 starts at once: the simulator waits for its frames */
    CHECK(tick(&s, &now) == 0 && now == 10000000ull);
    CHECK(fw_seam_can_recv(&s, f, 8) == 0 && fw_seam_udp_recv(&s, g, 4) == 0);
    struct fw_can_frame out[3] = {{0x201, 4, 0, {1, 2, 3, 4}}, {0x080, 1, 0, {1}}, {0x77F, 1, 0, {5}}};
    CHECK(fw_seam_can_send(&s, out, 3) == 0);
    struct can_frame cf;
    next_sent(&cf);
    CHECK(cf.can_id == 0x201 && cf.can_dlc == 4 && cf.data[3] == 4);
    next_sent(&cf);
    CHECK(cf.can_id == 0x080);
    next_sent(&cf);
    CHECK(cf.can_id == 0x77F);
    uint16_t dg = fw_seam_lockstep_digest(fw_seam_lockstep_digest(fw_seam_lockstep_digest(0, 0x201), 0x080), 0x77F);
    /* the digest tells the order: the same ids in another order give another digest */
    CHECK(dg != fw_seam_lockstep_digest(fw_seam_lockstep_digest(fw_seam_lockstep_digest(0, 0x080), 0x201), 0x77F));

    /* tick 2: two frames and a datagram, then the release that announces them; the wait began with
     * tick 1's end (its three frames, their digest) */
    const uint8_t a[2] = {1, 2}, b[1] = {3};
    send_frame(0x181, a, 2);
    send_frame(0x182, b, 1);
    send_dgram("pose-1");
    send_release(1, 2, 1, 0);
    CHECK(tick(&s, &now) == 0 && now == 20000000ull);
    expect_tick_end(1, 3, dg);
    CHECK(fw_seam_can_recv(&s, f, 8) == 2);
    CHECK(f[0].id == 0x181 && f[0].len == 2 && f[0].data[1] == 2 && f[1].id == 0x182 && f[1].data[0] == 3);
    CHECK(fw_seam_udp_recv(&s, g, 4) == 1 && g[0].len == 6 && memcmp(g[0].data, "pose-1", 6) == 0);
    CHECK(fw_seam_can_recv(&s, f, 8) == 0); /* handed over once */
    CHECK(!fw_seam_lockstep_takes_command(&s));

    /* tick 3: the release overtook its frame (another queue, another CPU): the tick waits for it;
     * released for a link command (the main loop then waits for the link thread's post) */
    send_release(2, 1, 0, FW_LOCKSTEP_F_COMMAND);
    send_frame(0x183, b, 1);
    CHECK(tick(&s, &now) == 0 && now == 30000000ull);
    expect_tick_end(2, 0, 0); /* tick 2 sent nothing */
    CHECK(fw_seam_can_recv(&s, f, 8) == 1 && f[0].id == 0x183);
    CHECK(fw_seam_lockstep_takes_command(&s));

    /* tick 4 announces nothing: a frame behind its release belongs to tick 5 */
    send_release(3, 0, 0, 0);
    send_frame(0x184, b, 1);
    send_release(4, 1, 0, 0);
    CHECK(tick(&s, &now) == 0 && now == 40000000ull);
    CHECK(!fw_seam_lockstep_takes_command(&s)); /* one tick only */
    CHECK(fw_seam_can_recv(&s, f, 8) == 0);
    CHECK(tick(&s, &now) == 0 && now == 50000000ull);
    CHECK(fw_seam_can_recv(&s, f, 8) == 1 && f[0].id == 0x184);
    expect_tick_end(3, 0, 0);
    expect_tick_end(4, 0, 0);

    /* a release of the old length (no flags): the simulator is out of step, the clock fails */
    uint8_t old[6] = {5, 0, 0, 0, 0, 0};
    send_frame(FW_LOCKSTEP_COB_ID, old, sizeof old);
    CHECK(tick(&s, &now) == -1);
    expect_tick_end(5, 0, 0);
    /* the last tick's frames get their tick end on close */
    CHECK(fw_seam_can_send(&s, out, 1) == 0);
    next_sent(&cf);
    CHECK(cf.can_id == 0x201);
    fw_seam_close(&s);
    expect_tick_end(6, 1, fw_seam_lockstep_digest(0, 0x201));
    close_sim_ends();
}

static void test_a_release_for_the_wrong_tick_fails_the_clock(void)
{
    struct fw_seam s;
    open_lockstep_seam(&s);
    uint64_t now = 0;
    CHECK(tick(&s, &now) == 0);
    send_release(9, 0, 0, 0);
    CHECK(tick(&s, &now) == -1);
    expect_tick_end(1, 0, 0);
    fw_seam_close(&s);
    close_sim_ends();
}

int main(void)
{
    alarm(60); /* a tick that waits for ever is a failure, not a hang of the test suite */
    test_refused_off_virtual_can();
    test_ticks_follow_the_releases();
    test_a_release_for_the_wrong_tick_fails_the_clock();
    return CTEST_END("test_fw_seam_lockstep");
}
