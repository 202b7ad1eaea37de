/* test_link_hangup.c - the link server on a pty whose peer hangs up: it backs off instead of spinning, and still exits. */
#define _GNU_SOURCE
#include <fcntl.h>
#include <poll.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/syscall.h>
#include <time.h>
#include <unistd.h>

#include "../../firmware/mailbox.h"
#include "../../shared/link/link.h"
#include "ctest.h"

CTEST_STATE;

/*
 * The server's CPU time is bounded by a count, not by wall time: every wait
 * of a server that backs off is a voluntary context switch of its thread
 * (/proc/self/task/TID/status), and between two of them it may use at most
 * CPU_PER_WAKEUP_NS. A server that spins on poll() = POLLIN|POLLHUP and
 * read() = 0 never blocks, so its CPU time grows with no switch at all.
 */
enum {
    WAKEUPS = 10,                       /* back-off waits to observe after the hang-up */
    CPU_PER_WAKEUP_NS = 5 * 1000 * 1000 /* generous even under qemu-arm (one reopen attempt) */
};

typedef struct {
    const char *device;
    struct fw_mailbox *mb;
    const char *traj;
    pid_t tid;
    int rc;
} server_args;

static void *server(void *arg)
{
    server_args *a = arg;
    __atomic_store_n(&a->tid, (pid_t)syscall(SYS_gettid), __ATOMIC_SEQ_CST);
    a->rc = link_server_run(a->device, a->mb, a->traj);
    return NULL;
}

static long voluntary_switches(pid_t tid)
{
    char path[64], line[128];
    snprintf(path, sizeof path, "/proc/self/task/%d/status", (int)tid);
    FILE *f = fopen(path, "r");
    long n = -1;
    if (f == NULL) return -1;
    while (fgets(line, sizeof line, f))
        if (sscanf(line, "voluntary_ctxt_switches: %ld", &n) == 1) break;
    fclose(f);
    return n;
}

static int64_t cpu_ns(clockid_t clk)
{
    struct timespec ts;
    if (clock_gettime(clk, &ts) != 0) return -1;
    return (int64_t)ts.tv_sec * 1000000000 + ts.tv_nsec;
}

/* The next reply frame from the master side within polls x 100 ms; 0, or -1 if none. Request frames are
 * skipped: until the server has set the line raw, the pty's default echo returns what was written. */
static int read_reply(int master, link_msg *out, int polls)
{
    link_decoder d;
    link_frame f;
    link_decoder_init(&d);
    for (int i = 0; i < polls; i++) {
        struct pollfd pfd = {master, POLLIN, 0};
        if (poll(&pfd, 1, 100) <= 0) continue;
        uint8_t buf[256];
        ssize_t k = read(master, buf, sizeof buf);
        for (size_t off = 0; k > 0 && off < (size_t)k;) {
            size_t used = 0;
            int st = link_decoder_feed(&d, buf + off, (size_t)k - off, &used, &f);
            off += used;
            if (st == LINK_DEC_FRAME && f.type >= 0x80) return link_msg_decode(&f, out);
        }
    }
    return -1;
}

int main(void)
{
    char dir[] = "/tmp/link_hangup_XXXXXX";
    CHECK(mkdtemp(dir) != NULL);
    char traj[128];
    snprintf(traj, sizeof traj, "%s/traj.bin", dir);
    static struct fw_mailbox mb;
    CHECK(fw_mailbox_init(&mb, 500) == 0);

    int master = posix_openpt(O_RDWR | O_NOCTTY);
    CHECK(master >= 0 && grantpt(master) == 0 && unlockpt(master) == 0);
    char device[64];
    CHECK(ptsname_r(master, device, sizeof device) == 0);
    server_args a = {device, &mb, traj, 0, -1};
    pthread_t th;
    CHECK(pthread_create(&th, NULL, server, &a) == 0);

    /* A session works: the server has the line open. */
    link_msg m;
    memset(&m, 0, sizeof m);
    m.type = LINK_T_HELLO;
    m.u.hello.version = LINK_PROTO_VERSION;
    m.u.hello.nonce = 7;
    uint8_t wire[LINK_MAX_ENCODED];
    size_t n = link_msg_encode(&m, wire, sizeof wire);
    CHECK(n > 0);
    /* Resent like the host does until answered (a HELLO before the server opened the line and set it
     * raw may be lost); generous: only a dead server misses every one. */
    link_msg reply;
    int answered = 0;
    for (int i = 0; i < 300 && !answered; i++) {
        CHECK(write(master, wire, n) == (ssize_t)n);
        answered = read_reply(master, &reply, 2) == 0 && reply.type == LINK_T_HELLO_REPLY;
    }
    CHECK(answered);

    pid_t tid = __atomic_load_n(&a.tid, __ATOMIC_SEQ_CST);
    clockid_t clk;
    CHECK(tid > 0 && pthread_getcpuclockid(th, &clk) == 0);

    /* The peer hangs up. */
    close(master);
    const struct timespec nap = {0, 20 * 1000000L};
    nanosleep(&nap, NULL); /* let the server see it: the count below starts after the hang-up */
    long sw0 = voluntary_switches(tid);
    int64_t cpu0 = cpu_ns(clk);
    CHECK(sw0 >= 0 && cpu0 >= 0);
    long sw = sw0;
    int64_t cpu = cpu0;
    /* Until WAKEUPS waits are seen, or the CPU used exceeds what that many would allow. */
    while (sw - sw0 < WAKEUPS && cpu - cpu0 <= (int64_t)(WAKEUPS + 1) * CPU_PER_WAKEUP_NS) {
        nanosleep(&nap, NULL);
        sw = voluntary_switches(tid);
        cpu = cpu_ns(clk);
    }
    int64_t used = cpu - cpu0, allowed = (int64_t)(sw - sw0 + 1) * CPU_PER_WAKEUP_NS;
    printf("after the hang-up: %ld waits, %.3f ms CPU (allowed %.3f ms)\n", sw - sw0, (double)used / 1e6,
           (double)allowed / 1e6);
    CHECK(used <= allowed);

    /* And it still leaves when asked to, after the hang-up. */
    fw_mailbox_request_exit(&mb);
    CHECK(pthread_join(th, NULL) == 0);
    CHECK(a.rc == 0);
    fw_mailbox_destroy(&mb);
    unlink(traj);
    char tmp[160];
    snprintf(tmp, sizeof tmp, "%s.tmp", traj);
    unlink(tmp);
    rmdir(dir);
    return CTEST_END("test_link_hangup");
}
