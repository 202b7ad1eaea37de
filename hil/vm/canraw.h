/* canraw.h - a raw SocketCAN socket bound to one interface, and the monotonic clock: the rig's small C bus programs (cansmoke, armvm-drives). */
#ifndef HIL_CANRAW_H
#define HIL_CANRAW_H

#include <errno.h>
#include <linux/can.h>
#include <net/if.h>
#include <stdio.h>
#include <string.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

static inline double canraw_now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + (double)ts.tv_nsec * 1e-9;
}

/* A blocking raw CAN socket bound to iface; -1 with the reason on stderr after "prog: ". */
static inline int canraw_open(const char *prog, const char *iface)
{
    int s = socket(PF_CAN, SOCK_RAW, CAN_RAW);
    if (s < 0) {
        fprintf(stderr, "%s: socket(PF_CAN): %s\n", prog, strerror(errno));
        return -1;
    }
    struct ifreq ifr;
    memset(&ifr, 0, sizeof ifr);
    strncpy(ifr.ifr_name, iface, IFNAMSIZ - 1);
    if (ioctl(s, SIOCGIFINDEX, &ifr) < 0) {
        fprintf(stderr, "%s: %s: %s\n", prog, iface, strerror(errno));
        close(s);
        return -1;
    }
    struct sockaddr_can addr;
    memset(&addr, 0, sizeof addr);
    addr.can_family = AF_CAN;
    addr.can_ifindex = ifr.ifr_ifindex;
    if (bind(s, (struct sockaddr *)&addr, sizeof addr) < 0) {
        fprintf(stderr, "%s: bind %s: %s\n", prog, iface, strerror(errno));
        close(s);
        return -1;
    }
    return s;
}

#endif /* HIL_CANRAW_H */
