/* seam_linux.c - Linux implementation of the hardware seam: SocketCAN raw socket, UDP socket, clock_nanosleep or lockstep ticks. */
#define _GNU_SOURCE /* sched_setaffinity, sched_getcpu, CPU_SET: the lockstep loop's pinning */
#include "seam.h"

#include <arpa/inet.h>
#include <errno.h>
#include <fcntl.h>
#include <linux/can.h>
#include <linux/can/error.h>
#include <linux/can/raw.h>
#include <linux/netlink.h>
#include <linux/rtnetlink.h>
#include <net/if.h>
#include <net/if_arp.h>
#include <netinet/in.h>
#include <poll.h>
#include <sched.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <termios.h>
#include <unistd.h>

_Static_assert(FW_CAN_ERR_TX_TIMEOUT == CAN_ERR_TX_TIMEOUT && FW_CAN_ERR_CRTL == CAN_ERR_CRTL &&
                   FW_CAN_ERR_BUSOFF == CAN_ERR_BUSOFF && FW_CAN_ERR_RESTARTED == CAN_ERR_RESTARTED &&
                   FW_CAN_ERR_CRTL_RX_PASSIVE == CAN_ERR_CRTL_RX_PASSIVE &&
                   FW_CAN_ERR_CRTL_TX_PASSIVE == CAN_ERR_CRTL_TX_PASSIVE,
               "error-frame constants must match linux/can/error.h");

int fw_seam_can_open(struct fw_seam *s, const char *ifname)
{
    s->can_fd = socket(PF_CAN, SOCK_RAW | SOCK_NONBLOCK, CAN_RAW);
    if (s->can_fd < 0) {
        perror("ovf-fw: socket(PF_CAN)");
        return -1;
    }
    struct ifreq ifr;
    memset(&ifr, 0, sizeof ifr);
    if (strlen(ifname) >= sizeof ifr.ifr_name) {
        fprintf(stderr, "ovf-fw: CAN interface name too long: %s\n", ifname);
        return -1;
    }
    memcpy(ifr.ifr_name, ifname, strlen(ifname) + 1);
    if (ioctl(s->can_fd, SIOCGIFINDEX, &ifr) < 0) {
        fprintf(stderr, "ovf-fw: CAN interface %s: %s\n", ifname, strerror(errno));
        return -1;
    }
    can_err_mask_t mask = CAN_ERR_TX_TIMEOUT | CAN_ERR_CRTL | CAN_ERR_BUSOFF | CAN_ERR_RESTARTED;
    if (setsockopt(s->can_fd, SOL_CAN_RAW, CAN_RAW_ERR_FILTER, &mask, sizeof mask) < 0) {
        if (errno != ENOPROTOOPT) {
            perror("ovf-fw: setsockopt(CAN_RAW_ERR_FILTER)");
            return -1;
        }
        /* qemu-user (HIL rig) does not forward SOL_CAN_RAW options; a board kernel always has them.
         * Bus-off then still shows as refused sends (FW_FAULT_CAN_TX) and heartbeat/TPDO timeouts. */
        fprintf(stderr,
                "ovf-fw: warning: CAN error frames unavailable (%s): bus-off/error-passive are detected "
                "only through refused sends and heartbeat/TPDO timeouts\n",
                strerror(errno));
    }
    struct sockaddr_can addr;
    memset(&addr, 0, sizeof addr);
    addr.can_family = AF_CAN;
    addr.can_ifindex = ifr.ifr_ifindex;
    if (bind(s->can_fd, (struct sockaddr *)&addr, sizeof addr) < 0) {
        perror("ovf-fw: bind(CAN)");
        return -1;
    }
    return 0;
}

/* One frame from the socket into *f: 1, 0 when none is waiting, 2 for a frame outside docs/can.md
 * (skipped), -1 on a socket error. */
static int can_read1(struct fw_seam *s, struct fw_can_frame *f)
{
    struct can_frame cf;
    ssize_t r = recv(s->can_fd, &cf, sizeof cf, MSG_DONTWAIT);
    if (r < 0) return errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR ? 0 : -1;
    if (r != (ssize_t)sizeof cf) return 2;
    if (cf.can_id & (CAN_RTR_FLAG | CAN_EFF_FLAG)) return 2; /* not part of docs/can.md */
    memset(f, 0, sizeof *f);
    if (cf.can_id & CAN_ERR_FLAG) {
        f->flags = FW_CAN_ERROR;
        f->id = cf.can_id & CAN_ERR_MASK;
    } else {
        f->id = cf.can_id & CAN_SFF_MASK;
    }
    f->len = cf.can_dlc > 8 ? 8 : cf.can_dlc;
    memcpy(f->data, cf.data, 8);
    return 1;
}

int fw_seam_can_recv(struct fw_seam *s, struct fw_can_frame *out, uint32_t max)
{
    uint32_t n = 0;
    if (s->lockstep) {
        for (; n < max && n < s->lk_nframes; n++)
            out[n] = s->lk_frames[n];
        s->lk_nframes = 0;
        return (int)n;
    }
    while (n < max) {
        int r = can_read1(s, &out[n]);
        if (r < 0) return -1;
        if (r == 0) break;
        if (r == 1) n++;
    }
    return (int)n;
}

uint32_t fw_seam_can_send(struct fw_seam *s, const struct fw_can_frame *f, uint32_t n)
{
    uint32_t failed = 0;
    for (uint32_t i = 0; i < n; i++) {
        struct can_frame cf;
        memset(&cf, 0, sizeof cf);
        cf.can_id = f[i].id & CAN_SFF_MASK;
        cf.can_dlc = f[i].len;
        memcpy(cf.data, f[i].data, 8);
        ssize_t r = send(s->can_fd, &cf, sizeof cf, MSG_DONTWAIT);
        if (r != (ssize_t)sizeof cf) {
            failed++;
        } else if (s->lockstep) {
            s->lk_sent++;
            s->lk_digest = fw_seam_lockstep_digest(s->lk_digest, cf.can_id);
        }
    }
    return failed;
}

uint16_t fw_seam_lockstep_digest(uint16_t d, uint32_t id)
{
    return (uint16_t)(d * 31u + (id & CAN_SFF_MASK) + 1u);
}

int fw_seam_lockstep_takes_command(const struct fw_seam *s)
{
    return s->lockstep && (s->lk_flags & FW_LOCKSTEP_F_COMMAND);
}

/* The tick end of tick n: it must get out (the simulator waits for it), so a full socket queue is
 * waited out; -1 only on a socket error. */
static int lockstep_tick_end(struct fw_seam *s, uint64_t n)
{
    struct can_frame cf;
    memset(&cf, 0, sizeof cf);
    cf.can_id = FW_LOCKSTEP_TICK_END_COB_ID;
    cf.can_dlc = FW_LOCKSTEP_TICK_END_LEN;
    uint32_t t = (uint32_t)n, c = s->lk_sent > 0xFFFFu ? 0xFFFFu : s->lk_sent;
    uint8_t d[FW_LOCKSTEP_TICK_END_LEN] = {
        (uint8_t)t, (uint8_t)(t >> 8), (uint8_t)(t >> 16),    (uint8_t)(t >> 24),
        (uint8_t)c, (uint8_t)(c >> 8), (uint8_t)s->lk_digest, (uint8_t)(s->lk_digest >> 8)};
    memcpy(cf.data, d, sizeof d);
    for (;;) {
        if (send(s->can_fd, &cf, sizeof cf, MSG_DONTWAIT) == (ssize_t)sizeof cf) break;
        if (errno != EAGAIN && errno != EWOULDBLOCK && errno != ENOBUFS && errno != EINTR) {
            perror("ovf-fw: lockstep: send(tick end)");
            return -1;
        }
        struct pollfd p = {s->can_fd, POLLOUT, 0};
        (void)poll(&p, 1, 1); /* ENOBUFS does not wake poll: retry after a millisecond */
    }
    s->lk_sent = 0;
    s->lk_digest = 0;
    return 0;
}

int fw_seam_udp_open(struct fw_seam *s, const char *address, uint32_t port, const char *sender, uint32_t sender_port)
{
    s->udp_fd = socket(AF_INET, SOCK_DGRAM | SOCK_NONBLOCK, 0);
    if (s->udp_fd < 0) {
        perror("ovf-fw: socket(UDP)");
        return -1;
    }
    struct sockaddr_in a;
    memset(&a, 0, sizeof a);
    a.sin_family = AF_INET;
    a.sin_port = htons((uint16_t)port);
    if (inet_pton(AF_INET, address, &a.sin_addr) != 1) {
        fprintf(stderr, "ovf-fw: vision_bind_address '%s' is not an IPv4 address\n", address);
        return -1;
    }
    if (bind(s->udp_fd, (struct sockaddr *)&a, sizeof a) < 0) {
        fprintf(stderr, "ovf-fw: bind(UDP %s:%u): %s\n", address, port, strerror(errno));
        return -1;
    }
    memset(&s->udp_sender, 0, sizeof s->udp_sender);
    s->udp_sender.sin_family = AF_INET;
    s->udp_sender.sin_port = htons((uint16_t)sender_port);
    if (inet_pton(AF_INET, sender, &s->udp_sender.sin_addr) != 1) {
        fprintf(stderr, "ovf-fw: vision_sender_address '%s' is not an IPv4 address\n", sender);
        return -1;
    }
    /* A connected UDP socket only queues datagrams from its peer (a port of 0
     * matches any source port on Linux): a flood from anywhere else never
     * reaches the queue, let alone the control loop. recv checks again. */
    if (s->udp_sender.sin_addr.s_addr != htonl(INADDR_ANY) &&
        connect(s->udp_fd, (struct sockaddr *)&s->udp_sender, sizeof s->udp_sender) < 0) {
        fprintf(stderr, "ovf-fw: connect(UDP %s:%u): %s\n", sender, sender_port, strerror(errno));
        return -1;
    }
    return 0;
}

static int from_sender(const struct fw_seam *s, const struct sockaddr_in *src)
{
    const struct sockaddr_in *w = &s->udp_sender;
    return src->sin_family == AF_INET &&
           (w->sin_addr.s_addr == htonl(INADDR_ANY) || w->sin_addr.s_addr == src->sin_addr.s_addr) &&
           (w->sin_port == 0 || w->sin_port == src->sin_port);
}

/* One datagram into *g: 1, 2 when it came from someone else than the sender (dropped), 0 when none
 * is waiting, -1 on a socket error. */
static int udp_read1(struct fw_seam *s, struct fw_dgram *g)
{
    uint8_t buf[FW_DGRAM_CAP + 1];
    struct sockaddr_in src;
    socklen_t sl = sizeof src;
    ssize_t r = recvfrom(s->udp_fd, buf, sizeof buf, MSG_DONTWAIT, (struct sockaddr *)&src, &sl);
    if (r < 0) return errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR ? 0 : -1;
    if (sl < (socklen_t)sizeof src || !from_sender(s, &src)) return 2;
    /* An oversized datagram is passed on with length 0 so that it is rejected and counted. */
    g->len = r > FW_DGRAM_CAP ? 0 : (uint32_t)r;
    memcpy(g->data, buf, g->len);
    return 1;
}

int fw_seam_udp_recv(struct fw_seam *s, struct fw_dgram *out, uint32_t max)
{
    /* Drain up to FW_SEAM_UDP_DRAIN datagrams and keep the newest max (a ring
     * over out): a burst beyond what one tick can use costs bounded time and
     * never leaves the newest pose queued behind older ones. */
    uint32_t n = 0, reads = 0;
    if (s->lockstep) {
        for (; n < max && n < s->lk_ndgrams; n++)
            out[n] = s->lk_dgrams[n];
        s->lk_ndgrams = 0;
        return (int)n;
    }
    while (max > 0 && reads < FW_SEAM_UDP_DRAIN) {
        int r = udp_read1(s, &out[n % max]);
        if (r < 0) return -1;
        if (r == 0) break;
        reads++;
        if (r == 1) n++;
    }
    if (n <= max) return (int)n;
    /* rotate the ring so that out[0..max) runs oldest to newest */
    uint32_t first = n % max;
    for (uint32_t k = 0; k < first; k++) {
        struct fw_dgram t = out[0];
        memmove(out, out + 1, (max - 1) * sizeof *out);
        out[max - 1] = t;
    }
    return (int)max;
}

static void ts_add(struct timespec *t, uint64_t ns)
{
    uint64_t total = (uint64_t)t->tv_nsec + ns;
    t->tv_sec += (time_t)(total / 1000000000ull);
    t->tv_nsec = (long)(total % 1000000000ull);
}

static int64_t ts_diff_ns(const struct timespec *a, const struct timespec *b)
{
    return (int64_t)(a->tv_sec - b->tv_sec) * 1000000000LL + (a->tv_nsec - b->tv_nsec);
}

/* Pins the calling thread to the CPU it runs on (seam.h, "Order"). */
static int pin_to_cpu(void)
{
    int cpu = sched_getcpu();
    cpu_set_t set;
    if (cpu < 0) {
        /* no getcpu: the first CPU the thread may use */
        if (sched_getaffinity(0, sizeof set, &set) != 0) return -1;
        for (cpu = 0; cpu < CPU_SETSIZE && !CPU_ISSET(cpu, &set); cpu++) {
        }
        if (cpu == CPU_SETSIZE) return -1;
    }
    CPU_ZERO(&set);
    CPU_SET(cpu, &set);
    if (sched_setaffinity(0, sizeof set, &set) != 0) return -1;
    return cpu;
}

int fw_seam_clock_start(struct fw_seam *s, uint32_t rate_hz, double time_dilation)
{
    s->nominal_period_ns = 1000000000ull / rate_hz;
    s->wall_period_ns = (uint64_t)((double)s->nominal_period_ns * time_dilation);
    s->tick = 0;
    if (s->lockstep) {
        int cpu = pin_to_cpu();
        if (cpu < 0) {
            perror("ovf-fw: lockstep: cannot pin the loop to one CPU (its frames could overtake each other)");
            return -1;
        }
        fprintf(stderr, "ovf-fw: lockstep: the loop runs on CPU %d only (its frames reach the bus in send order)\n",
                cpu);
    }
    if (clock_gettime(CLOCK_MONOTONIC, &s->next) != 0) {
        perror("ovf-fw: clock_gettime");
        return -1;
    }
    return 0;
}

/* Reads the socket until the simulator's release frame and every frame it announces have arrived. */
static int lockstep_can(struct fw_seam *s, int *released, uint32_t *want, uint32_t *got)
{
    while (!*released || *got < *want) {
        struct fw_can_frame f;
        int r = can_read1(s, &f);
        if (r < 0) {
            perror("ovf-fw: lockstep: recv(CAN)");
            return -1;
        }
        if (r == 0) return 0;
        if (r == 2) continue;
        if (!(f.flags & FW_CAN_ERROR) && f.id == FW_LOCKSTEP_COB_ID) {
            uint32_t counter =
                (uint32_t)f.data[0] | (uint32_t)f.data[1] << 8 | (uint32_t)f.data[2] << 16 | (uint32_t)f.data[3] << 24;
            if (*released || f.len != FW_LOCKSTEP_RELEASE_LEN || counter != (uint32_t)(s->tick - 1)) {
                fprintf(stderr, "ovf-fw: lockstep: release %u (len %u) at tick %llu: the simulator is out of step\n",
                        counter, f.len, (unsigned long long)s->tick);
                return -1;
            }
            *released = 1;
            want[0] = f.data[4];
            want[1] = f.data[5];
            s->lk_flags = f.data[6];
            continue;
        }
        (*got)++;
        if (s->lk_nframes < FW_IN_MAX_FRAMES)
            s->lk_frames[s->lk_nframes++] = f;
        else
            s->lk_lost++;
    }
    return 0;
}

static int lockstep_wait(struct fw_seam *s)
{
    s->tick++;
    s->lk_nframes = s->lk_ndgrams = 0;
    s->lk_flags = 0;
    if (s->tick == 1) return 0; /* the simulator waits for this tick's frames */
    if (lockstep_tick_end(s, s->tick - 1) != 0) return -1;
    int released = 0;
    uint32_t want[2] = {0, 0}, got_frames = 0, got_dgrams = 0;
    for (;;) {
        if (lockstep_can(s, &released, &want[0], &got_frames) != 0) return -1;
        while (got_dgrams < want[1] || !released) {
            struct fw_dgram g;
            int r = udp_read1(s, &g);
            if (r < 0) {
                perror("ovf-fw: lockstep: recv(UDP)");
                return -1;
            }
            if (r == 0) break;
            if (r == 2) continue; /* not from the vision sender: not the simulator's */
            got_dgrams++;
            if (s->lk_ndgrams < FW_IN_MAX_DGRAMS)
                s->lk_dgrams[s->lk_ndgrams++] = g;
            else
                s->lk_lost++;
        }
        if (released && got_frames >= want[0] && got_dgrams >= want[1]) return 0;
        /* No wall-clock timeout: without the simulator there is no time. SIGTERM/SIGINT interrupt the
         * poll; the loop sees them at the next released tick (the simulator keeps releasing while the
         * shutdown sequence runs). */
        struct pollfd p[2] = {{s->can_fd, POLLIN, 0}, {s->udp_fd, POLLIN, 0}};
        if (poll(p, 2, -1) < 0 && errno != EINTR) {
            perror("ovf-fw: lockstep: poll");
            return -1;
        }
    }
}

int fw_seam_clock_wait(struct fw_seam *s, uint64_t *now_ns, uint32_t *overruns, uint32_t *late_us)
{
    if (s->lockstep) {
        if (lockstep_wait(s) != 0) return -1;
        *overruns = 0;
        *late_us = 0;
        *now_ns = s->tick * s->nominal_period_ns;
        return 0;
    }
    ts_add(&s->next, s->wall_period_ns);
    s->tick++;
    int r;
    while ((r = clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &s->next, NULL)) == EINTR) {
    }
    if (r != 0) {
        errno = r;
        perror("ovf-fw: clock_nanosleep");
        return -1;
    }
    struct timespec now;
    if (clock_gettime(CLOCK_MONOTONIC, &now) != 0) {
        perror("ovf-fw: clock_gettime");
        return -1;
    }
    int64_t late = ts_diff_ns(&now, &s->next);
    if (late < 0) late = 0;
    uint64_t missed = (uint64_t)late / s->wall_period_ns;
    if (missed) {
        ts_add(&s->next, missed * s->wall_period_ns);
        s->tick += missed;
    }
    double nominal_late_us = (double)late * ((double)s->nominal_period_ns / (double)s->wall_period_ns) / 1000.0;
    *late_us = nominal_late_us > 4e9 ? 4000000000u : (uint32_t)nominal_late_us;
    *overruns = missed > 0xFFFFFFFFull ? 0xFFFFFFFFu : (uint32_t)missed;
    *now_ns = s->tick * s->nominal_period_ns;
    return 0;
}

/* The link kind of ifname from rtnetlink (RTM_GETLINK: ifi_type and IFLA_LINKINFO/IFLA_INFO_KIND). */
static int netif_kind(const char *ifname, unsigned *type, char *kind, size_t cap)
{
    unsigned idx = if_nametoindex(ifname);
    if (idx == 0) return -1;
    int fd = socket(AF_NETLINK, SOCK_RAW | SOCK_CLOEXEC, NETLINK_ROUTE);
    if (fd < 0) return -1;
    struct {
        struct nlmsghdr h;
        struct ifinfomsg i;
    } req;
    memset(&req, 0, sizeof req);
    req.h.nlmsg_len = sizeof req;
    req.h.nlmsg_type = RTM_GETLINK;
    req.h.nlmsg_flags = NLM_F_REQUEST;
    req.h.nlmsg_seq = 1;
    req.i.ifi_family = AF_UNSPEC;
    req.i.ifi_index = (int)idx;
    union {
        struct nlmsghdr h;
        uint8_t b[16384];
    } resp;
    ssize_t n = -1;
    if (send(fd, &req, sizeof req, 0) == (ssize_t)sizeof req) n = recv(fd, &resp, sizeof resp, 0);
    (void)close(fd);
    kind[0] = '\0';
    if (n < (ssize_t)NLMSG_LENGTH(sizeof(struct ifinfomsg))) return -1;
    struct nlmsghdr *h = &resp.h;
    if (!NLMSG_OK(h, (unsigned)n) || h->nlmsg_type != RTM_NEWLINK) return -1;
    struct ifinfomsg *ifi = NLMSG_DATA(h);
    *type = ifi->ifi_type;
    int len = (int)IFLA_PAYLOAD(h);
    for (struct rtattr *a = IFLA_RTA(ifi); RTA_OK(a, len); a = RTA_NEXT(a, len)) {
        if (a->rta_type != IFLA_LINKINFO) continue;
        int ilen = (int)RTA_PAYLOAD(a);
        for (struct rtattr *b = RTA_DATA(a); RTA_OK(b, ilen); b = RTA_NEXT(b, ilen)) {
            if (b->rta_type != IFLA_INFO_KIND) continue;
            size_t k = RTA_PAYLOAD(b);
            if (k >= cap) k = cap - 1;
            memcpy(kind, RTA_DATA(b), k);
            kind[k] = '\0';
        }
    }
    return 0;
}

int fw_seam_lockstep_enable(struct fw_seam *s, const char *ifname)
{
    unsigned type = 0;
    char kind[32];
    if (netif_kind(ifname, &type, kind, sizeof kind) != 0) {
        fprintf(stderr, "ovf-fw: lockstep refused: cannot read the link type of %s over rtnetlink (%s)\n", ifname,
                strerror(errno));
        return -1;
    }
    if (type != ARPHRD_CAN || (strcmp(kind, "vcan") != 0 && strcmp(kind, "vxcan") != 0)) {
        fprintf(stderr,
                "ovf-fw: lockstep refused: %s is not a virtual CAN interface (type %u, kind '%s'); lockstep is "
                "for simulation only, set lockstep = 0 on a real bus\n",
                ifname, type, kind);
        return -1;
    }
    s->lockstep = 1;
    s->lk_nframes = s->lk_ndgrams = s->lk_lost = s->lk_sent = 0;
    s->lk_digest = 0;
    s->lk_flags = 0;
    fprintf(stderr,
            "ovf-fw: *** LOCKSTEP SIMULATION CLOCK on %s (%s): every tick waits for the simulator's release on "
            "CAN id 0x%03X; wall time plays no part. Never on a real machine. ***\n",
            ifname, kind, FW_LOCKSTEP_COB_ID);
    return 0;
}

void fw_seam_close(struct fw_seam *s)
{
    /* the last tick's frames (the shutdown's NMT Reset communication): the simulator takes them too */
    if (s->lockstep && s->can_fd >= 0 && s->tick > 0 && s->lk_sent > 0) (void)lockstep_tick_end(s, s->tick);
    if (s->can_fd >= 0) (void)close(s->can_fd);
    if (s->udp_fd >= 0) (void)close(s->udp_fd);
    s->can_fd = s->udp_fd = -1;
}

static speed_t baud_code(long baud)
{
    switch (baud) {
    case 9600:
        return B9600;
    case 19200:
        return B19200;
    case 38400:
        return B38400;
    case 57600:
        return B57600;
    case 115200:
        return B115200;
    case 230400:
        return B230400;
    case 460800:
        return B460800;
    case 921600:
        return B921600;
    default:
        return 0;
    }
}

int fw_seam_serial_open(const char *spec, int quiet)
{
    char path[256];
    long baud = 115200;
    const char *at = strrchr(spec, '@');
    size_t n = at ? (size_t)(at - spec) : strlen(spec);
    if (n == 0 || n >= sizeof path) {
        fprintf(stderr, "link: bad serial device '%s'\n", spec);
        return -1;
    }
    memcpy(path, spec, n);
    path[n] = '\0';
    if (at) baud = strtol(at + 1, NULL, 10);
    speed_t sp = baud_code(baud);
    if (sp == 0) {
        fprintf(stderr, "link: unsupported baud rate %ld\n", baud);
        return -1;
    }
    int fd = open(path, O_RDWR | O_NOCTTY | O_NONBLOCK | O_CLOEXEC);
    if (fd < 0) {
        if (!quiet) fprintf(stderr, "link: open %s: %s\n", path, strerror(errno));
        return -1;
    }
    struct termios tio;
    if (tcgetattr(fd, &tio) == 0) {
        cfmakeraw(&tio);
        tio.c_cflag |= CLOCAL | CREAD;
        tio.c_cflag &= (tcflag_t)~CRTSCTS;
        tio.c_cc[VMIN] = 0;
        tio.c_cc[VTIME] = 0;
        cfsetispeed(&tio, sp);
        cfsetospeed(&tio, sp);
        if (tcsetattr(fd, TCSANOW, &tio) != 0) {
            fprintf(stderr, "link: tcsetattr %s: %s\n", path, strerror(errno));
            close(fd);
            return -1;
        }
    }
    return fd;
}

long fw_seam_serial_read(int fd, uint8_t *buf, size_t cap, int timeout_ms)
{
    struct pollfd pfd = {fd, POLLIN, 0};
    int pr = poll(&pfd, 1, timeout_ms);
    if (pr < 0) return errno == EINTR ? 0 : FW_SERIAL_HANGUP;
    if (pr == 0) return 0;
    /* A hung-up pty or tty reports POLLIN together with POLLHUP and read()
     * then returns 0 at once, again and again: that is the end of the line,
     * not "no data" (a non-blocking read without data fails with EAGAIN). */
    ssize_t k = read(fd, buf, cap);
    if (k > 0) return (long)k;
    if (k < 0 && (errno == EAGAIN || errno == EINTR) && !(pfd.revents & (POLLHUP | POLLERR | POLLNVAL))) return 0;
    return FW_SERIAL_HANGUP;
}

int fw_seam_serial_write(int fd, const uint8_t *p, size_t len, int timeout_ms)
{
    struct timespec t0, t;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    while (len > 0) {
        ssize_t k = write(fd, p, len);
        if (k > 0) {
            p += k;
            len -= (size_t)k;
            continue;
        }
        if (k < 0 && errno != EAGAIN && errno != EINTR) return -1; /* line gone: the host times out and retries */
        clock_gettime(CLOCK_MONOTONIC, &t);
        if ((t.tv_sec - t0.tv_sec) * 1000 + (t.tv_nsec - t0.tv_nsec) / 1000000 > timeout_ms) return -1;
        struct pollfd pfd = {fd, POLLOUT, 0};
        (void)poll(&pfd, 1, 10);
    }
    return 0;
}
