/* test_fw_seam_lockstep.c - the seam's lockstep clock: release frame, announced frames and datagrams, order, refusal off vcan. */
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

static void send_release(uint32_t counter, uint8_t frames, uint8_t dgrams)
{
    uint8_t d[6] = {
        (uint8_t)counter, (uint8_t)(counter >> 8), (uint8_t)(counter >> 16), (uint8_t)(counter >> 24), frames, dgrams};
    send_frame(FW_LOCKSTEP_COB_ID, d, sizeof d);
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

static void test_ticks_follow_the_releases(void)
{
    int sv[2];
    CHECK(socketpair(AF_UNIX, SOCK_DGRAM, 0, sv) == 0);
    sim_can = sv[1];
    struct fw_seam s;
    memset(&s, 0, sizeof s);
    s.can_fd = sv[0];
    CHECK(fw_seam_udp_open(&s, "127.0.0.1", 0, "0.0.0.0", 0) == 0);
    socklen_t sl = sizeof fw_udp;
    CHECK(getsockname(s.udp_fd, (struct sockaddr *)&fw_udp, &sl) == 0);
    sim_udp = socket(AF_INET, SOCK_DGRAM, 0);
    CHECK(sim_udp >= 0);
    s.lockstep = 1; /* what fw_seam_lockstep_enable sets on a vcan interface */
    CHECK(fw_seam_clock_start(&s, 100, 1.0) == 0);
    struct fw_can_frame f[8];
    struct fw_dgram g[4];
    uint64_t now = 0;

    /* tick 1 starts at once: the simulator waits for its SYNC */
    CHECK(tick(&s, &now) == 0 && now == 10000000ull);
    CHECK(fw_seam_can_recv(&s, f, 8) == 0 && fw_seam_udp_recv(&s, g, 4) == 0);

    /* tick 2: two frames and a datagram, then the release that announces them */
    const uint8_t a[2] = {1, 2}, b[1] = {3};
    send_frame(0x181, a, 2);
    send_frame(0x182, b, 1);
    send_dgram("pose-1");
    send_release(1, 2, 1);
    CHECK(tick(&s, &now) == 0 && now == 20000000ull);
    CHECK(fw_seam_can_recv(&s, f, 8) == 2);
    CHECK(f[0].id == 0x181 && f[0].len == 2 && f[0].data[1] == 2 && f[1].id == 0x182 && f[1].data[0] == 3);
    CHECK(fw_seam_udp_recv(&s, g, 4) == 1 && g[0].len == 6 && memcmp(g[0].data, "pose-1", 6) == 0);
    CHECK(fw_seam_can_recv(&s, f, 8) == 0); /* handed over once */

    /* tick 3: the release overtook its frame (another queue, another CPU): the tick waits for it */
    send_release(2, 1, 0);
    send_frame(0x183, b, 1);
    CHECK(tick(&s, &now) == 0 && now == 30000000ull);
    CHECK(fw_seam_can_recv(&s, f, 8) == 1 && f[0].id == 0x183);

    /* tick 4 announces nothing: a frame behind its release belongs to tick 5 */
    send_release(3, 0, 0);
    send_frame(0x184, b, 1);
    send_release(4, 1, 0);
    CHECK(tick(&s, &now) == 0 && now == 40000000ull);
    CHECK(fw_seam_can_recv(&s, f, 8) == 0);
    CHECK(tick(&s, &now) == 0 && now == 50000000ull);
    CHECK(fw_seam_can_recv(&s, f, 8) == 1 && f[0].id == 0x184);

    /* a release for the wrong tick: the simulator is out of step, the clock fails */
    send_release(9, 0, 0);
    CHECK(tick(&s, &now) == -1);

    fw_seam_close(&s);
    (void)close(sim_can);
    (void)close(sim_udp);
}

int main(void)
{
    alarm(60); /* a tick that waits for ever is a failure, not a hang of the test suite */
    test_refused_off_virtual_can();
    test_ticks_follow_the_releases();
    return CTEST_END("test_fw_seam_lockstep");
}
