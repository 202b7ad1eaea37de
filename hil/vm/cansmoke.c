/* cansmoke.c - run-on-vcan smoke test: sends a CAN frame on a vcan interface and checks it comes back; also times a small numeric loop. */
/*
 * Usage: cansmoke [IFACE]            raw-socket round trip on IFACE (default vcan0)
 *        cansmoke --bench N          N iterations of a small RK4 loop, prints ns per iteration
 * Exit status 0 on success. Built natively and (static) for arm-linux-gnueabihf, the latter run
 * under qemu-arm-static, on the host or inside the run-on-vcan guest.
 */
#include <errno.h>
#include <linux/can.h>
#include <linux/can/raw.h>
#include <poll.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#include "canraw.h"

static int roundtrip(const char *iface)
{
    int tx = canraw_open("cansmoke", iface);
    int rx = canraw_open("cansmoke", iface);
    if (tx < 0 || rx < 0) return 1;
    /* Only our frame: the rig may run other traffic on the same bus. */
    struct can_filter flt = {.can_id = 0x123, .can_mask = CAN_SFF_MASK | CAN_EFF_FLAG | CAN_RTR_FLAG};
    setsockopt(rx, SOL_CAN_RAW, CAN_RAW_FILTER, &flt, sizeof flt);

    struct can_frame out;
    memset(&out, 0, sizeof out);
    out.can_id = 0x123;
    out.can_dlc = 8;
    const unsigned char payload[8] = {0xDE, 0xAD, 0xBE, 0xEF, 0x01, 0x02, 0x03, 0x04};
    memcpy(out.data, payload, sizeof payload);

    double t0 = canraw_now_s();
    if (write(tx, &out, sizeof out) != (ssize_t)sizeof out) {
        fprintf(stderr, "cansmoke: write: %s\n", strerror(errno));
        return 1;
    }
    struct pollfd pfd = {.fd = rx, .events = POLLIN};
    int n = poll(&pfd, 1, 2000);
    if (n <= 0) {
        fprintf(stderr, "cansmoke: no frame back within 2 s (%s)\n", n < 0 ? strerror(errno) : "timeout");
        return 1;
    }
    struct can_frame in;
    if (read(rx, &in, sizeof in) != (ssize_t)sizeof in) {
        fprintf(stderr, "cansmoke: read: %s\n", strerror(errno));
        return 1;
    }
    double dt = canraw_now_s() - t0;
    if (in.can_id != out.can_id || in.can_dlc != out.can_dlc || memcmp(in.data, out.data, 8) != 0) {
        fprintf(stderr, "cansmoke: frame came back different (id %03X dlc %u)\n", (unsigned)in.can_id,
                (unsigned)in.can_dlc);
        return 1;
    }
    printf("cansmoke: OK %s 123#DEADBEEF01020304 round trip %.0f us\n", iface, dt * 1e6);
    close(tx);
    close(rx);
    return 0;
}

/* One RK4 step of a damped oscillator: a fixed amount of floating-point work per iteration. */
static void rk4(double *x, double *v, double h)
{
    const double w2 = 4.0, c = 0.1;
    double k1x = *v, k1v = -w2 * *x - c * *v;
    double x2 = *x + 0.5 * h * k1x, v2 = *v + 0.5 * h * k1v;
    double k2x = v2, k2v = -w2 * x2 - c * v2;
    double x3 = *x + 0.5 * h * k2x, v3 = *v + 0.5 * h * k2v;
    double k3x = v3, k3v = -w2 * x3 - c * v3;
    double x4 = *x + h * k3x, v4 = *v + h * k3v;
    double k4x = v4, k4v = -w2 * x4 - c * v4;
    *x += h / 6.0 * (k1x + 2.0 * k2x + 2.0 * k3x + k4x);
    *v += h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v);
}

static int bench(long n)
{
    volatile double h = 1e-3;
    double x = 1.0, v = 0.0;
    double t0 = canraw_now_s();
    for (long i = 0; i < n; i++)
        rk4(&x, &v, h);
    double dt = canraw_now_s() - t0;
    printf("cansmoke: bench %ld iterations %.4f us/iter (x=%.6f)\n", n, dt * 1e6 / (double)n, x);
    return 0;
}

int main(int argc, char **argv)
{
    if (argc >= 2 && strcmp(argv[1], "--bench") == 0) return bench(argc >= 3 ? atol(argv[2]) : 1000000L);
    return roundtrip(argc >= 2 ? argv[1] : "vcan0");
}
