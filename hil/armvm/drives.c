/* drives.c - the rig's three drives and plant (hil/plant) as one C program on a vcan bus: starts the firmware, plays its drives, reports the SYNC/RPDO/TPDO exchange and the firmware's cost. */
/*
 * Usage: armvm-drives IFACE CONFIG EDS SECONDS [--busoff-after S] -- FIRMWARE [ARGS...]
 *
 * The bus partner of `make hil-armvm` (docs/hil.md, "ARM kernel guest"). Built for ARM it runs inside the
 * qemu-system-arm guest beside the natively running firmware; built for the host it runs the same
 * workload in the run-on-vcan x86 guest with the firmware under qemu-arm (the comparison).
 * The drives load EDS and are commissioned with the node and COB-ids of the firmware configuration
 * CONFIG, read by the firmware's own parser, as the rig's drives are (hil/plant/__init__.py, bus()).
 * The plant's nominal time is the wall clock since power-on over the configured time dilation.
 * FIRMWARE runs with "--config CONFIG" appended for SECONDS of wall time, then gets SIGTERM; the
 * drives keep answering until it has exited. A second raw socket records every frame (kernel
 * receive time stamps) to count the exchange and time the SYNCs. --busoff-after S: S seconds after
 * all three drives went operational, one SocketCAN error frame "controller bus-off" (what a board's
 * CAN controller driver sends, linux/can/error.h) goes on the bus: the firmware should latch
 * FW_FAULT_CAN_BUS (its stop line names it). Prints one line
 * "ARMVM-JSON: {...}" on stdout; exit status 0 if the firmware booted the drives, ran the cyclic
 * SYNC/RPDO/TPDO exchange and stopped cleanly, else 1 (2: usage or set-up error).
 */
#include <errno.h>
#include <linux/can.h>
#include <linux/can/error.h>
#include <linux/can/raw.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <sys/socket.h>
#include <sys/time.h>
#include <sys/types.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include "../vm/canraw.h"
#include "commission.h"
#include "config.h"
#include "paper.h"
#include "plant.h"

enum { MAX_SYNCS = 1 << 20, EDS_MAX = 1 << 18, EXIT_GRACE_S = 60 };

struct tally {
    long sync, nmt_start, sdo_req, sdo_resp, master_hb, drive_hb, emcy, other;
    long rpdo[FW_NJ], tpdo[FW_NJ];
    double *sync_t; /* kernel receive times of the SYNCs, s */
    long n_sync_t;
    long ts_missing; /* frames without a time stamp */
};

static void classify(struct tally *t, const struct fw_config *cfg, const struct can_frame *f, double ts, int have_ts)
{
    uint32_t id = f->can_id & CAN_SFF_MASK;
    if (f->can_id & (CAN_EFF_FLAG | CAN_RTR_FLAG | CAN_ERR_FLAG)) {
        t->other++;
        return;
    }
    if (id == cfg->sync_cob_id) {
        t->sync++;
        if (!have_ts)
            t->ts_missing++;
        else if (t->n_sync_t < MAX_SYNCS)
            t->sync_t[t->n_sync_t++] = ts;
        return;
    }
    if (id == 0) {
        if (f->can_dlc == 2 && f->data[0] == 0x01) t->nmt_start++;
        return;
    }
    if (id == 0x700 + cfg->master_node_id) {
        t->master_hb++;
        return;
    }
    for (int j = 0; j < FW_NJ; j++) {
        const struct fw_joint_config *jc = &cfg->joint[j];
        if (id == jc->rpdo_cob_id) {
            t->rpdo[j]++;
            return;
        }
        if (id == jc->tpdo_cob_id || id == jc->tpdo2_cob_id) {
            t->tpdo[j]++;
            return;
        }
        if (id == 0x600 + jc->node_id) {
            t->sdo_req++;
            return;
        }
        if (id == 0x580 + jc->node_id) {
            t->sdo_resp++;
            return;
        }
        if (id == 0x80 + jc->node_id) {
            t->emcy++;
            return;
        }
        if (id == 0x700 + jc->node_id) { /* boot-up and heartbeat */
            t->drive_hb++;
            return;
        }
    }
    t->other++;
}

/* Every frame the monitor socket holds now. 0, or -1 on a socket error. */
static int drain(int mon, struct tally *t, const struct fw_config *cfg)
{
    for (;;) {
        struct can_frame f;
        char ctrl[CMSG_SPACE(sizeof(struct timeval)) + 64];
        struct iovec iov = {.iov_base = &f, .iov_len = sizeof f};
        struct msghdr mh;
        memset(&mh, 0, sizeof mh);
        mh.msg_iov = &iov;
        mh.msg_iovlen = 1;
        mh.msg_control = ctrl;
        mh.msg_controllen = sizeof ctrl;
        ssize_t n = recvmsg(mon, &mh, MSG_DONTWAIT);
        if (n < 0) {
            if (errno == EINTR) continue;
            if (errno == EAGAIN || errno == EWOULDBLOCK) return 0;
            fprintf(stderr, "armvm-drives: monitor recvmsg: %s\n", strerror(errno));
            return -1;
        }
        if (n != (ssize_t)sizeof f) continue;
        double ts = 0.0;
        int have_ts = 0;
        for (struct cmsghdr *cm = CMSG_FIRSTHDR(&mh); cm; cm = CMSG_NXTHDR(&mh, cm)) {
            if (cm->cmsg_level == SOL_SOCKET && cm->cmsg_type == SCM_TIMESTAMP) {
                struct timeval tv;
                memcpy(&tv, CMSG_DATA(cm), sizeof tv);
                ts = (double)tv.tv_sec + (double)tv.tv_usec * 1e-6;
                have_ts = 1;
            }
        }
        classify(t, cfg, &f, ts, have_ts);
    }
}

static int cmp_double(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

static char *read_file(const char *path)
{
    FILE *f = fopen(path, "rb");
    if (!f) {
        fprintf(stderr, "armvm-drives: %s: %s\n", path, strerror(errno));
        return NULL;
    }
    char *buf = malloc(EDS_MAX + 1);
    size_t n = buf ? fread(buf, 1, EDS_MAX, f) : 0;
    int bad = ferror(f) || n == EDS_MAX;
    fclose(f);
    if (!buf || bad) {
        fprintf(stderr, "armvm-drives: %s: unreadable or larger than %d bytes\n", path, EDS_MAX);
        free(buf);
        return NULL;
    }
    buf[n] = '\0';
    return buf;
}

/* CPU time (user + system) process pid has used so far, s; -1 if /proc cannot tell. */
static double proc_cpu_s(pid_t pid)
{
    char path[64], buf[1024];
    snprintf(path, sizeof path, "/proc/%d/stat", (int)pid);
    FILE *f = fopen(path, "r");
    if (!f) return -1.0;
    size_t n = fread(buf, 1, sizeof buf - 1, f);
    fclose(f);
    buf[n] = '\0';
    const char *p = strrchr(buf, ')'); /* after the command name: state is field 3, utime 14, stime 15 */
    unsigned long long ut = 0, st = 0;
    if (!p || sscanf(p + 2, "%*c %*d %*d %*d %*d %*d %*u %*u %*u %*u %*u %llu %llu", &ut, &st) != 2) return -1.0;
    return (double)(ut + st) / (double)sysconf(_SC_CLK_TCK);
}

static double tv_s(struct timeval tv)
{
    return (double)tv.tv_sec + (double)tv.tv_usec * 1e-6;
}

/* One run: the bus partner's drives and plant, the firmware child, and what was seen. */
struct run {
    const char *iface, *conf_path;
    double seconds, busoff_after; /* wall s; the bus-off drill after all drives are operational (< 0: none) */
    struct fw_config cfg;
    hilp_bus bus;
    hilp_config pc;
    hilp_state ps;
    struct tally t;
    int fd, mon; /* the drives' socket, the monitor's */
    pid_t pid;
    double t0, wall_period;
    ffd_status plant_status;
    long pumped_syncs, pump_errors, syncs_operational, syncs_term;
    int was_operational[FW_NJ], status;
    struct rusage fw_ru;
    double t_busoff, t_term, t_exit, t_operational, cpu_operational, cpu_term; /* wall s since t0; CPU s */
};

/* The configuration, the commissioned drives, the plant and the two sockets. 0, or 2 (said why). */
static int set_up(struct run *r, const char *eds_path)
{
    char err[256];
    fw_config_defaults(&r->cfg);
    if (fw_config_load(&r->cfg, r->conf_path, err, sizeof err) != 0) {
        fprintf(stderr, "armvm-drives: %s: %s\n", r->conf_path, err);
        return 2;
    }
    char *eds = read_file(eds_path);
    if (!eds) return 2;
    int bad = hilp_commission_from_fw(&r->bus, &r->cfg, eds, err, sizeof err);
    free(eds);
    if (bad) {
        fprintf(stderr, "armvm-drives: %s\n", err);
        return 2;
    }
    double q0[6];
    paper_initial_q(q0);
    hilp_config_default(&r->pc);
    hilp_scale_from_fw(&r->pc, &r->cfg);
    if (hilp_init(&r->ps, &r->pc, q0) != FFD_OK) {
        fprintf(stderr, "armvm-drives: no plant from the configuration's drive scaling at the paper's initial q\n");
        return 2;
    }
    r->t.sync_t = malloc(sizeof(double) * MAX_SYNCS);
    r->fd = canraw_open("armvm-drives", r->iface);
    r->mon = canraw_open("armvm-drives", r->iface);
    int on = 1, rcvbuf = 4 << 20;
    if (!r->t.sync_t || r->fd < 0 || r->mon < 0 || setsockopt(r->mon, SOL_SOCKET, SO_TIMESTAMP, &on, sizeof on) != 0) {
        fprintf(stderr, "armvm-drives: cannot open the bus sockets\n");
        return 2;
    }
    (void)setsockopt(r->mon, SOL_SOCKET, SO_RCVBUF, &rcvbuf, sizeof rcvbuf); /* capped by rmem_max: best effort */
    r->wall_period = (1.0 / (double)r->cfg.rate_hz) * r->cfg.time_dilation;  /* period x dilation */
    return 0;
}

/* The drives' boot-up messages, then FIRMWARE ARGS... --config CONFIG as a child. 0, or 2 (said why). */
static int start_firmware(struct run *r, char **fw_args, int n_args)
{
    r->t0 = canraw_now_s();
    hilp_frame out[32];
    int n_out = hilp_bus_power_on(&r->bus, 0.0, out, 32);
    for (int i = 0; i < n_out; i++)
        if (send(r->fd, &out[i], sizeof out[i], 0) != (ssize_t)sizeof out[i]) {
            fprintf(stderr, "armvm-drives: send boot-up: %s\n", strerror(errno));
            return 2;
        }
    char **fw_argv = calloc((size_t)n_args + 3, sizeof *fw_argv);
    if (!fw_argv) return 2;
    for (int i = 0; i < n_args; i++)
        fw_argv[i] = fw_args[i];
    fw_argv[n_args] = "--config";
    fw_argv[n_args + 1] = (char *)r->conf_path;
    fflush(NULL);
    r->pid = fork();
    if (r->pid < 0) {
        fprintf(stderr, "armvm-drives: fork: %s\n", strerror(errno));
        free(fw_argv);
        return 2;
    }
    if (r->pid == 0) {
        close(r->fd);
        close(r->mon);
        execvp(fw_argv[0], fw_argv);
        fprintf(stderr, "armvm-drives: exec %s: %s\n", fw_argv[0], strerror(errno));
        _exit(127);
    }
    free(fw_argv);
    return 0;
}

/* The drives answer the firmware until it has exited: SIGTERM after r->seconds, SIGKILL EXIT_GRACE_S later;
 * the bus-off error frame if asked for; the monitor counts every frame. */
static void fly(struct run *r)
{
    const double period = 1.0 / (double)r->cfg.rate_hz, dilation = r->cfg.time_dilation;
    int timeout_ms = (int)(r->wall_period * 1e3 / 2.0);
    if (timeout_ms < 1) timeout_ms = 1;
    uint64_t rng = 1;
    r->t_busoff = r->t_operational = r->cpu_operational = r->cpu_term = -1.0;
    for (int exited = 0;;) {
        double now_wall = canraw_now_s() - r->t0;
        if (r->t_term == 0.0 && now_wall >= r->seconds) {
            r->cpu_term = proc_cpu_s(r->pid);
            r->syncs_term = r->t.sync;
            (void)kill(r->pid, SIGTERM);
            r->t_term = now_wall;
        }
        if (wait4(r->pid, &r->status, WNOHANG, &r->fw_ru) == r->pid) exited = 1;
        if (!exited && r->t_term > 0.0 && now_wall - r->t_term > EXIT_GRACE_S) {
            (void)kill(r->pid, SIGKILL);
            (void)wait4(r->pid, &r->status, 0, &r->fw_ru);
            exited = 1;
        }
        if (exited) {
            r->t_exit = now_wall;
            break;
        }
        ffd_status st = FFD_OK;
        int rc = hilp_bus_pump(r->fd, &r->bus, &r->ps, &r->pc, now_wall / dilation, period, timeout_ms, 0.0, &rng, &st);
        if (rc < 0) r->pump_errors++;
        if (rc > 0) r->pumped_syncs++;
        if (st != FFD_OK && r->plant_status == FFD_OK) r->plant_status = st;
        int all = 1;
        for (int j = 0; j < FW_NJ; j++) {
            if (r->bus.drive[j].nmt == HILP_NMT_OPERATIONAL) r->was_operational[j] = 1;
            all = all && r->bus.drive[j].nmt == HILP_NMT_OPERATIONAL;
        }
        if (drain(r->mon, &r->t, &r->cfg) != 0) break;
        if (r->busoff_after >= 0.0 && r->t_busoff < 0.0 && r->t_operational >= 0.0 &&
            now_wall - r->t_operational >= r->busoff_after) {
            struct can_frame ef;
            memset(&ef, 0, sizeof ef);
            ef.can_id = CAN_ERR_FLAG | CAN_ERR_BUSOFF;
            ef.can_dlc = CAN_ERR_DLC;
            if (send(r->fd, &ef, sizeof ef, 0) != (ssize_t)sizeof ef)
                fprintf(stderr, "armvm-drives: send error frame: %s\n", strerror(errno));
            else
                r->t_busoff = now_wall;
        }
        if (all && r->t_operational < 0.0) {
            r->t_operational = now_wall;
            r->cpu_operational = proc_cpu_s(r->pid);
            r->syncs_operational = r->t.sync;
        }
    }
    (void)drain(r->mon, &r->t, &r->cfg);
}

/* The "ARMVM-JSON: {...}" line; 1 if the firmware booted the drives, ran the exchange and stopped cleanly,
 * else 0 (-1: out of memory). */
static int report(const struct run *r)
{
    const struct tally *t = &r->t;
    /* SYNC intervals on the bus (kernel time stamps), in units of the wall-clock period. */
    long ni = t->n_sync_t > 1 ? t->n_sync_t - 1 : 0;
    double *iv = malloc(sizeof(double) * (size_t)(ni > 0 ? ni : 1));
    if (!iv) return -1;
    for (long i = 0; i < ni; i++)
        iv[i] = (t->sync_t[i + 1] - t->sync_t[i]) / r->wall_period;
    long i_max = 0;
    for (long i = 1; i < ni; i++)
        if (iv[i] > iv[i_max]) i_max = i;
    double max_gap_at = ni ? t->sync_t[i_max] - t->sync_t[0] : 0.0;
    qsort(iv, (size_t)ni, sizeof *iv, cmp_double);
    long late = 0;
    for (long i = 0; i < ni; i++)
        late += iv[i] > 1.5;
    double q_min = ni ? iv[0] : 0.0, q_med = ni ? iv[ni / 2] : 0.0, q_p99 = ni ? iv[(ni * 99) / 100] : 0.0,
           q_max = ni ? iv[ni - 1] : 0.0;
    free(iv);
    double sync_span = t->n_sync_t > 1 ? t->sync_t[t->n_sync_t - 1] - t->sync_t[0] : 0.0;
    struct rusage self;
    getrusage(RUSAGE_SELF, &self);
    double fw_cpu = tv_s(r->fw_ru.ru_utime) + tv_s(r->fw_ru.ru_stime);
    long steady_syncs = r->syncs_term - r->syncs_operational;
    double steady_us = r->cpu_operational >= 0.0 && r->cpu_term >= 0.0 && steady_syncs > 0
                           ? (r->cpu_term - r->cpu_operational) * 1e6 / (double)steady_syncs
                           : -1.0;
    int fw_rc = WIFEXITED(r->status) ? WEXITSTATUS(r->status) : -1;
    int fw_sig = WIFSIGNALED(r->status) ? WTERMSIG(r->status) : 0;

    int exchange = t->sync > 0 && r->plant_status == FFD_OK && r->pump_errors == 0 && t->ts_missing == 0;
    for (int j = 0; j < FW_NJ; j++)
        exchange = exchange && r->was_operational[j] && t->rpdo[j] > 0 && t->tpdo[j] > 0;
    int ok = exchange && fw_rc == 0 && r->t_term > 0.0 && (r->busoff_after < 0.0 || r->t_busoff >= 0.0);
    const hilp_drive_emu *d = r->bus.drive;
    printf("ARMVM-JSON: {\"ok\": %s, \"iface\": \"%s\", \"rate_hz\": %u, \"time_dilation\": %g, "
           "\"wall_period_ms\": %.3f, \"run_s\": %.3f, \"exit_after_sigterm_s\": %.3f, \"operational_after_s\": %.3f, "
           "\"busoff_sent_at_s\": %.3f, "
           "\"fw_rc\": %d, \"fw_signal\": %d, \"fw_cpu_s\": %.3f, \"fw_cpu_us_per_sync\": %.1f, "
           "\"fw_user_s\": %.3f, \"fw_sys_s\": %.3f, \"fw_cpu_us_per_sync_operational\": %.1f, "
           "\"syncs_operational\": %ld, "
           "\"fw_max_rss_kb\": %ld, \"drives_cpu_s\": %.3f, "
           "\"syncs\": %ld, \"plant_syncs\": %ld, \"sync_rate_hz\": %.3f, "
           "\"sync_interval_periods\": {\"min\": %.3f, \"median\": %.3f, \"p99\": %.3f, \"max\": %.3f, "
           "\"late_gt_1.5\": %ld, \"max_at_s\": %.3f}, "
           "\"rpdo\": [%ld, %ld, %ld], \"tpdo\": [%ld, %ld, %ld], \"nmt_start\": %ld, \"sdo_requests\": %ld, "
           "\"sdo_responses\": %ld, \"master_heartbeats\": %ld, \"drive_heartbeats\": %ld, \"emcy\": %ld, "
           "\"other_frames\": %ld, "
           "\"drives_operational\": [%d, %d, %d], \"drives_nmt_at_end\": [%d, %d, %d], "
           "\"drives_state_at_end\": [\"%s\", \"%s\", \"%s\"], \"plant_status\": %d, \"pump_errors\": %ld, "
           "\"sizeof_time_t\": %zu, \"sizeof_long\": %zu}\n",
           ok ? "true" : "false", r->iface, (unsigned)r->cfg.rate_hz, r->cfg.time_dilation, r->wall_period * 1e3,
           r->t_term, r->t_exit - r->t_term, r->t_operational, r->t_busoff, fw_rc, fw_sig, fw_cpu,
           t->sync ? fw_cpu * 1e6 / (double)t->sync : 0.0, tv_s(r->fw_ru.ru_utime), tv_s(r->fw_ru.ru_stime), steady_us,
           steady_syncs, r->fw_ru.ru_maxrss, tv_s(self.ru_utime) + tv_s(self.ru_stime), t->sync, r->pumped_syncs,
           sync_span > 0.0 ? (double)(t->n_sync_t - 1) / sync_span : 0.0, q_min, q_med, q_p99, q_max, late, max_gap_at,
           t->rpdo[0], t->rpdo[1], t->rpdo[2], t->tpdo[0], t->tpdo[1], t->tpdo[2], t->nmt_start, t->sdo_req,
           t->sdo_resp, t->master_hb, t->drive_hb, t->emcy, t->other, r->was_operational[0], r->was_operational[1],
           r->was_operational[2], d[0].nmt, d[1].nmt, d[2].nmt, hilp_state_name(d[0].state),
           hilp_state_name(d[1].state), hilp_state_name(d[2].state), (int)r->plant_status, r->pump_errors,
           sizeof(time_t), sizeof(long));
    fflush(stdout);
    return ok;
}

int main(int argc, char **argv)
{
    static struct run r; /* the bus and the plant are large */
    int a_fw = 6;
    r.busoff_after = -1.0;
    if (argc >= 8 && strcmp(argv[5], "--busoff-after") == 0) {
        r.busoff_after = atof(argv[6]);
        a_fw = 8;
    }
    if (argc < a_fw + 1 || strcmp(argv[a_fw - 1], "--") != 0) {
        fprintf(stderr, "usage: armvm-drives IFACE CONFIG EDS SECONDS [--busoff-after S] -- FIRMWARE [ARGS...]\n");
        return 2;
    }
    r.iface = argv[1];
    r.conf_path = argv[2];
    r.seconds = atof(argv[4]);
    if (set_up(&r, argv[3]) != 0 || start_firmware(&r, argv + a_fw, argc - a_fw) != 0) return 2;
    fly(&r);
    int ok = report(&r);
    free(r.t.sync_t);
    close(r.fd);
    close(r.mon);
    return ok < 0 ? 2 : ok ? 0 : 1;
}
