/* canio.c - hilp_bus_pump: raw SocketCAN I/O around hilp_bus_rx, so the rig spends one foreign call per control cycle. */
#ifndef _POSIX_C_SOURCE
#define _POSIX_C_SOURCE 200809L /* poll, clock_gettime also under a plain -std=c11 (the cffi build) */
#endif
#include <errno.h>
#include <poll.h>
#include <sys/socket.h>
#include <time.h>

#include "plant.h"

#define PUMP_MAX_IN  64
#define PUMP_MAX_OUT 32

static double mono_ms(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec * 1e3 + (double)ts.tv_nsec * 1e-6;
}

/* xorshift64*: uniform in [0, 1). */
static double uniform(uint64_t *x)
{
    if (*x == 0) *x = 0x9E3779B97F4A7C15ull;
    *x ^= *x >> 12;
    *x ^= *x << 25;
    *x ^= *x >> 27;
    return (double)((*x * 2685821657736338717ull) >> 11) * (1.0 / 9007199254740992.0);
}

static int lost(double loss, uint64_t *rng)
{
    return loss > 0.0 && uniform(rng) < loss;
}

int hilp_bus_pump(int fd, hilp_bus *b, hilp_state *s, const hilp_config *c, double now, double period, int timeout_ms,
                  double loss, uint64_t *rng, ffd_status *status)
{
    hilp_frame in[PUMP_MAX_IN], out[PUMP_MAX_OUT];
    int n_in = 0, synced = 0;
    double deadline = mono_ms() + (double)(timeout_ms < 0 ? 0 : timeout_ms);
    *status = FFD_OK;
    while (!synced && n_in < PUMP_MAX_IN) {
        double left = deadline - mono_ms();
        struct pollfd pfd = {.fd = fd, .events = POLLIN, .revents = 0};
        int r = poll(&pfd, 1, left > 0.0 ? (int)(left + 0.999) : 0);
        if (r < 0) {
            if (errno == EINTR) continue;
            return -1;
        }
        if (r == 0) break; /* time is up */
        ssize_t got = recv(fd, &in[n_in], sizeof in[n_in], MSG_DONTWAIT);
        if (got < 0) {
            if (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR) continue;
            return -1;
        }
        if (got != (ssize_t)sizeof(hilp_frame)) continue; /* CAN FD or garbage: not ours */
        if (lost(loss, rng)) continue;
        if (hilp_bus_is_sync(b, &in[n_in])) synced = 1;
        n_in++;
    }
    int n_out = hilp_bus_rx(b, s, c, in, n_in, now, period, out, PUMP_MAX_OUT, status);
    for (int i = 0; i < n_out; i++) {
        if (lost(loss, rng)) continue;
        for (;;) {
            ssize_t w = send(fd, &out[i], sizeof out[i], 0);
            if (w == (ssize_t)sizeof out[i]) break;
            if (w < 0 && errno == EINTR) continue;
            if (w < 0 && errno == ENOBUFS) { /* queue full: the frame is lost, as on a real bus */
                b->out_overflow++;
                break;
            }
            return -1;
        }
    }
    return synced;
}
