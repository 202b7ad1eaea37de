/* main.c - ovf-fw daemon: start-up (config, memory, sockets, threads), the real-time loop, safe shutdown on SIGTERM/SIGINT. */
#include <errno.h>
#include <pthread.h>
#include <sched.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

#include "config.h"
#include "core.h"
#include "mailbox.h"
#include "seam.h"
#include "telemetry.h"
#include "trajmeta.h"
#include "traj.h"

/* The one static: set by the SIGTERM/SIGINT handler, polled by the loop every cycle. */
static volatile sig_atomic_t stop_signal;

static void on_signal(int sig)
{
    stop_signal = sig;
}

enum { EXIT_OK = 0, EXIT_RUNTIME = 1, EXIT_USAGE = 2, EXIT_CONFIG = 3, EXIT_SETUP = 4, GO_ON = -1 };

/* Everything the daemon acquires, so that one shut-down path releases exactly what start-up got. */
struct daemon {
    struct fw_config cfg;
    const char *config_path;
    struct fw_mailbox *mb;
    struct fw_tlm_ring *ring;
    struct fw_core *core;
    struct fw_in *in;
    struct fw_out *out;
    struct fw_tlm_writer *lg;
    struct fw_seam seam;
    int mb_ready, logger_started, link_started, ran;
    pthread_t logger_thread, link_thread;
    int link_rc;
    char meta_path[300]; /* the stored trajectory's provenance file (trajmeta.h) */
};

static void *link_main(void *arg)
{
    struct daemon *d = arg;
    d->link_rc = link_server_run(d->cfg.serial_device, d->mb, d->cfg.traj_path);
    return NULL;
}

/* A pthread_* result: 0, or perror'd as "ovf-fw: what" and -1. */
static int check_pthread(int e, const char *what)
{
    if (e == 0) return 0;
    errno = e;
    fprintf(stderr, "ovf-fw: %s: %s\n", what, strerror(e));
    return -1;
}

static void usage(FILE *f)
{
    fprintf(f, "usage: ovf-fw [--config FILE] [--serial DEVICE] [--can IFACE] [--traj FILE] [--log-dir DIR]\n"
               "              [--time-dilation X] [--check-config] [--version]\n"
               "  --config FILE       configuration (default /etc/ovf-fw.conf; docs/firmware.md)\n"
               "  --serial DEVICE     start the link server on DEVICE (overrides serial_device)\n"
               "  --time-dilation X   wall-clock period = X / rate_hz (HIL under qemu), overrides the config\n"
               "  --check-config      parse and check the configuration, print it, exit\n");
}

static int copy_opt(char *dst, size_t cap, const char *src, const char *name)
{
    if (strlen(src) >= cap) {
        fprintf(stderr, "ovf-fw: %s: value too long\n", name);
        return -1;
    }
    memcpy(dst, src, strlen(src) + 1);
    return 0;
}

/* Touch stack pages once so that mlockall keeps them resident (no page faults in the loop). */
static void prefault_stack(void)
{
    volatile unsigned char buf[128 * 1024];
    for (size_t i = 0; i < sizeof buf; i += 4096)
        buf[i] = 0;
}

/* Command line and configuration: GO_ON, or the exit status (--version, --help, --check-config
 * and every error end here). */
static int parse(int argc, char **argv, struct daemon *d)
{
    const char *opt_serial = NULL, *opt_can = NULL, *opt_traj = NULL, *opt_log = NULL, *opt_dil = NULL;
    int check_only = 0;
    d->config_path = "/etc/ovf-fw.conf";
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        const char **dst = NULL;
        if (!strcmp(a, "--config"))
            dst = &d->config_path;
        else if (!strcmp(a, "--serial"))
            dst = &opt_serial;
        else if (!strcmp(a, "--can"))
            dst = &opt_can;
        else if (!strcmp(a, "--traj"))
            dst = &opt_traj;
        else if (!strcmp(a, "--log-dir"))
            dst = &opt_log;
        else if (!strcmp(a, "--time-dilation"))
            dst = &opt_dil;
        else if (!strcmp(a, "--check-config"))
            check_only = 1;
        else if (!strcmp(a, "--version")) {
            printf("%s\n", FW_VERSION);
            return EXIT_OK;
        } else if (!strcmp(a, "--help") || !strcmp(a, "-h")) {
            usage(stdout);
            return EXIT_OK;
        } else {
            fprintf(stderr, "ovf-fw: unknown option %s\n", a);
            usage(stderr);
            return EXIT_USAGE;
        }
        if (dst) {
            if (i + 1 >= argc) {
                fprintf(stderr, "ovf-fw: %s needs a value\n", a);
                return EXIT_USAGE;
            }
            *dst = argv[++i];
        }
    }
    struct fw_config *cfg = &d->cfg;
    char err[512];
    fw_config_defaults(cfg);
    if (fw_config_load(cfg, d->config_path, err, sizeof err) != 0) {
        fprintf(stderr, "ovf-fw: config: %s\n", err);
        return EXIT_CONFIG;
    }
    if ((opt_serial && copy_opt(cfg->serial_device, sizeof cfg->serial_device, opt_serial, "--serial")) ||
        (opt_can && copy_opt(cfg->can_interface, sizeof cfg->can_interface, opt_can, "--can")) ||
        (opt_traj && copy_opt(cfg->traj_path, sizeof cfg->traj_path, opt_traj, "--traj")) ||
        (opt_log && copy_opt(cfg->log_dir, sizeof cfg->log_dir, opt_log, "--log-dir")))
        return EXIT_USAGE;
    if (opt_dil) {
        char *end;
        errno = 0;
        cfg->time_dilation = strtod(opt_dil, &end);
        if (errno || end == opt_dil || *end) {
            fprintf(stderr, "ovf-fw: --time-dilation: '%s' is not a number\n", opt_dil);
            return EXIT_USAGE;
        }
    }
    if (fw_config_check(cfg, err, sizeof err) != 0) {
        fprintf(stderr, "ovf-fw: config: %s\n", err);
        return EXIT_CONFIG;
    }
    if (check_only) {
        printf("%s: ok: rate_hz=%u time_dilation=%g can=%s nodes=%u,%u,%u vision_udp_port=%u traj=%s log_dir=%s\n",
               d->config_path, cfg->rate_hz, cfg->time_dilation, cfg->can_interface, cfg->joint[0].node_id,
               cfg->joint[1].node_id, cfg->joint[2].node_id, cfg->vision_udp_port, cfg->traj_path, cfg->log_dir);
        return EXIT_OK;
    }
    return GO_ON;
}

/* Memory, core, trajectory, log directory, sockets: all allocation happens here. */
static int start_memory_and_io(struct daemon *d)
{
    const struct fw_config *cfg = &d->cfg;
    d->mb = malloc(sizeof *d->mb);
    d->ring = calloc(1, sizeof *d->ring);
    d->core = malloc(sizeof *d->core);
    d->in = calloc(1, sizeof *d->in);
    d->out = calloc(1, sizeof *d->out);
    d->lg = malloc(sizeof *d->lg); /* 64 KiB line buffer */
    if (!d->mb || !d->ring || !d->core || !d->in || !d->out || !d->lg) {
        perror("ovf-fw: malloc");
        return EXIT_SETUP;
    }
    fw_tlm_init(d->ring);
    if (fw_mailbox_init(d->mb, cfg->rate_hz) != 0) {
        perror("ovf-fw: mailbox");
        return EXIT_SETUP;
    }
    d->mb_ready = 1;
    const struct fw_joint_config *j = cfg->joint;
    fw_mailbox_set_joint_limits(d->mb, (double[3]){j[0].min_rad, j[1].min_rad, j[2].min_rad},
                                (double[3]){j[0].max_rad, j[1].max_rad, j[2].max_rad},
                                (double[3]){j[0].rate_max_rad_s, j[1].rate_max_rad_s, j[2].rate_max_rad_s});
    traj_limits lim;
    fw_config_traj_limits(cfg, &lim);
    fw_mailbox_set_limits(d->mb, &lim);
    if (fw_core_init(d->core, cfg, &cfg->robot) != 0) {
        fprintf(stderr, "ovf-fw: control core rejected the configuration or robot parameters\n");
        return EXIT_CONFIG;
    }
    for (int k = 0; k < FW_NJ; k++) { /* the drives' configuration files, parsed once (docs/can.md section 6) */
        const struct fw_joint_config *jc = &cfg->joint[k];
        if (!jc->dcf[0]) continue;
        char err[256];
        struct co_dcf *dcf = malloc(sizeof *dcf);
        if (!dcf) {
            perror("ovf-fw: malloc");
            return EXIT_SETUP;
        }
        int rc = co_dcf_load(dcf, jc->dcf, (uint8_t)jc->node_id, err, sizeof err);
        if (rc != 0) fprintf(stderr, "ovf-fw: joint%d_dcf: %s\n", k + 1, err);
        if (rc == 0 && (rc = fw_core_set_dcf(d->core, k, dcf, err, sizeof err)) != 0)
            fprintf(stderr, "ovf-fw: joint%d_dcf %s: %s\n", k + 1, jc->dcf, err);
        free(dcf);
        if (rc != 0) return EXIT_CONFIG;
    }
    traj_status ts = fw_mailbox_load_initial(d->mb, cfg->traj_path);
    if (ts != TRAJ_OK)
        fprintf(stderr, "ovf-fw: no trajectory loaded from %s: %s%s%s\n", cfg->traj_path, traj_status_str(ts),
                ts == TRAJ_E_IO ? ": " : "", ts == TRAJ_E_IO ? strerror(errno) : "");
    if (mkdir(cfg->log_dir, 0755) != 0 && errno != EEXIST) {
        fprintf(stderr, "ovf-fw: log_dir %s: %s\n", cfg->log_dir, strerror(errno));
        return EXIT_SETUP;
    }
    fw_core_continue_runs(d->core, fw_tlm_last_run(cfg->log_dir));
    if (fw_seam_can_open(&d->seam, cfg->can_interface) != 0 ||
        fw_seam_udp_open(&d->seam, cfg->vision_bind_address, cfg->vision_udp_port, cfg->vision_sender_address,
                         cfg->vision_sender_port) != 0)
        return EXIT_SETUP;
    if (cfg->lockstep && fw_seam_lockstep_enable(&d->seam, cfg->can_interface) != 0) return EXIT_CONFIG;
    return EXIT_OK;
}

/* Signal handler, the logger and link threads (they block SIGTERM/SIGINT: the loop thread gets
 * them), real-time scheduling and locked memory. */
static int start_threads(struct daemon *d)
{
    struct sigaction sa;
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal;
    if (sigemptyset(&sa.sa_mask) != 0 || sigaction(SIGTERM, &sa, NULL) != 0 || sigaction(SIGINT, &sa, NULL) != 0) {
        perror("ovf-fw: sigaction");
        return EXIT_SETUP;
    }
    sigset_t block, old;
    if (sigemptyset(&block) != 0 || sigaddset(&block, SIGTERM) != 0 || sigaddset(&block, SIGINT) != 0) {
        perror("ovf-fw: sigset");
        return EXIT_SETUP;
    }
    if (check_pthread(pthread_sigmask(SIG_BLOCK, &block, &old), "pthread_sigmask") != 0) return EXIT_SETUP;
    fw_tlm_writer_init(d->lg, d->ring, d->mb, d->cfg.log_dir);
    if (trajmeta_path(d->cfg.traj_path, d->meta_path, sizeof d->meta_path) == 0)
        fw_tlm_writer_set_meta(d->lg, d->meta_path);
    int rc = EXIT_OK;
    if (check_pthread(pthread_create(&d->logger_thread, NULL, fw_tlm_writer_main, d->lg), "pthread_create(logger)"))
        rc = EXIT_SETUP;
    else
        d->logger_started = 1;
    if (rc == EXIT_OK && d->cfg.serial_device[0]) {
        if (check_pthread(pthread_create(&d->link_thread, NULL, link_main, d), "pthread_create(link)"))
            rc = EXIT_SETUP;
        else
            d->link_started = 1;
    }
    if (check_pthread(pthread_sigmask(SIG_SETMASK, &old, NULL), "pthread_sigmask") != 0) rc = EXIT_SETUP;
    if (rc != EXIT_OK) return rc;
    if (d->cfg.sched_fifo_priority > 0) {
        struct sched_param sp = {.sched_priority = d->cfg.sched_fifo_priority};
        if (check_pthread(pthread_setschedparam(pthread_self(), SCHED_FIFO, &sp),
                          "SCHED_FIFO (sched_fifo_priority > 0 needs CAP_SYS_NICE)"))
            return EXIT_SETUP;
    }
    prefault_stack();
    if (mlockall(MCL_CURRENT | MCL_FUTURE) != 0)
        perror("ovf-fw: warning: mlockall (page faults possible in the loop; run as root or raise RLIMIT_MEMLOCK)");
    return EXIT_OK;
}

/* Send the frames of the last cycle, retrying refused sends (the final disable voltage and NMT
 * frames must get out). */
static void send_final(struct daemon *d, uint32_t tx_failed)
{
    const struct timespec ms = {0, 1000000L};
    for (int k = 0; k < 20 && tx_failed; k++) {
        (void)nanosleep(&ms, NULL);
        tx_failed = fw_seam_can_send(&d->seam, d->out->frames, d->out->n_frames);
    }
    if (tx_failed) fprintf(stderr, "ovf-fw: %u final frames refused by the CAN socket\n", tx_failed);
}

/* The loop failed: last-resort quick stop + zero torque, then NMT pre-operational. */
static void send_emergency(struct daemon *d)
{
    fw_core_emergency_frames(d->core, d->out);
    const struct timespec ms = {0, 2000000L};
    for (int k = 0; k < 5; k++) {
        if (fw_seam_can_send(&d->seam, d->out->frames, d->out->n_frames) != 0) perror("ovf-fw: emergency stop frames");
        (void)nanosleep(&ms, NULL);
    }
}

/* Lockstep only (seam.h FW_LOCKSTEP_F_COMMAND): the simulator released this tick for a link command
 * its host sent while the clock stood; the tick waits until the link thread has posted it (or
 * SIGTERM/SIGINT ends the wait), so the command takes effect at this tick however busy the machine. No time passes in lockstep while the loop waits. */
static enum fw_cmd lockstep_wait_command(struct daemon *d, uint32_t *seq)
{
    const struct timespec ms = {0, 1000000L};
    enum fw_cmd cmd = FW_CMD_NONE;
    while (cmd == FW_CMD_NONE && !stop_signal) {
        (void)nanosleep(&ms, NULL);
        cmd = fw_mailbox_rt_take_command(d->mb, d->core->cmd_seq_done, seq);
    }
    return cmd;
}

/* The real-time loop: no allocation, no blocking call except the tick sleep. Returns at the end
 * of SHUTDOWN (EXIT_OK) or when the clock fails (EXIT_RUNTIME, after the emergency frames). */
static int run(struct daemon *d)
{
    const struct fw_config *cfg = &d->cfg;
    struct fw_in *in = d->in;
    struct fw_out *out = d->out;
    struct fw_core *core = d->core;
    traj_header th;
    int have_th = 0;
    uint32_t tx_failed = 0, vision_restarts = 0;
    fprintf(stderr, "ovf-fw: %s running at %u Hz (time dilation %g) on %s, vision UDP %s:%u\n", FW_VERSION,
            cfg->rate_hz, cfg->time_dilation, cfg->can_interface, cfg->vision_bind_address, cfg->vision_udp_port);
    d->ran = 1;
    int clock_ok = fw_seam_clock_start(&d->seam, cfg->rate_hz, cfg->time_dilation) == 0;
    for (;;) {
        if (!clock_ok || fw_seam_clock_wait(&d->seam, &in->now_ns, &in->overruns, &in->late_us) != 0) {
            send_emergency(d);
            return EXIT_RUNTIME;
        }
        int nf = fw_seam_can_recv(&d->seam, in->frames, FW_IN_MAX_FRAMES);
        int nd = fw_seam_udp_recv(&d->seam, in->dgrams, FW_IN_MAX_DGRAMS);
        in->n_frames = nf > 0 ? (uint32_t)nf : 0;
        in->n_dgrams = nd > 0 ? (uint32_t)nd : 0;
        /* A receive error on the CAN socket is reported like a refused send (FW_FAULT_CAN_TX). */
        in->tx_failed = tx_failed + (nf < 0 ? 1u : 0u);
        in->signal = stop_signal != 0;
        in->cmd = fw_mailbox_rt_take_command(d->mb, core->cmd_seq_done, &in->cmd_seq);
        if (in->cmd == FW_CMD_NONE && fw_seam_lockstep_takes_command(&d->seam))
            in->cmd = lockstep_wait_command(d, &in->cmd_seq);
        size_t len;
        int replaced;
        in->traj = fw_mailbox_rt_traj(d->mb, !out->traj_locked && core->state != FW_STATE_ENABLING, &len, &replaced);
        if (replaced || (in->traj && !have_th)) have_th = traj_parse_header(in->traj, len, 0, &th) == TRAJ_OK;
        if (!in->traj) have_th = 0;
        in->traj_count = have_th ? th.count : 0;
        if (!have_th) in->traj = NULL;

        fw_core_step(core, in, out);
        if (core->vision_rx.restarts != vision_restarts) { /* rare: logging here does not load the loop */
            vision_restarts = core->vision_rx.restarts;
            fprintf(stderr, "ovf-fw: vision stream restarted (seq %u -> %u): resynchronised\n",
                    (unsigned)core->vision_rx.prev_seq, (unsigned)core->vision_rx.new_seq);
        }

        tx_failed = fw_seam_can_send(&d->seam, out->frames, out->n_frames);
        if (out->rec_valid)
            (void)fw_tlm_push(d->ring, &out->rec,
                              (out->run_started ? FW_TLM_START : 0u) | (out->run_ended ? FW_TLM_END : 0u));
        fw_mailbox_rt_set_state(d->mb, core->state);
        if (core->cycle % cfg->status_period_cycles == 0 || out->exit_now) {
            struct fw_status st;
            fw_core_status(core, have_th ? &th : NULL, &st);
            (void)fw_mailbox_rt_publish(d->mb, &st);
        }
        if (out->exit_now) {
            send_final(d, tx_failed);
            return EXIT_OK;
        }
    }
}

/* The one way out after parse: stop and join every thread that was started, release everything
 * start-up acquired. Returns the exit status (rc, or EXIT_RUNTIME if a helper thread failed). */
static int shut_down(struct daemon *d, int rc)
{
    const struct fw_core *core = d->core;
    if (d->ran)
        fprintf(stderr,
                "ovf-fw: stopping (%s), %llu cycles, %llu overruns, faults 0x%04x (first %s, node %u, code 0x%x, "
                "cycle %llu), telemetry dropped %u\n",
                stop_signal ? "signal" : "error", (unsigned long long)core->cycle, (unsigned long long)core->overruns,
                core->faults, core->first_fault ? fw_fault_name(core->first_fault) : "none", core->fault_node,
                core->fault_code, (unsigned long long)core->fault_cycle, atomic_load(&d->ring->dropped));
    if (d->mb_ready) fw_mailbox_request_exit(d->mb);
    if (d->logger_started) {
        atomic_store(&d->lg->quit, 1);
        (void)check_pthread(pthread_join(d->logger_thread, NULL), "pthread_join(logger)");
        if (d->lg->failed && rc == EXIT_OK) rc = EXIT_RUNTIME;
    }
    if (d->link_started) {
        (void)check_pthread(pthread_join(d->link_thread, NULL), "pthread_join(link)");
        if (d->link_rc != 0 && rc == EXIT_OK) rc = EXIT_RUNTIME;
    }
    fw_seam_close(&d->seam);
    if (d->mb_ready) fw_mailbox_destroy(d->mb);
    free(d->lg);
    free(d->out);
    free(d->in);
    free(d->core);
    free(d->ring);
    free(d->mb);
    return rc;
}

int main(int argc, char **argv)
{
    struct daemon d;
    memset(&d, 0, sizeof d);
    d.seam.can_fd = d.seam.udp_fd = -1;
    int rc = parse(argc, argv, &d);
    if (rc != GO_ON) return rc;
    rc = start_memory_and_io(&d);
    if (rc == EXIT_OK) rc = start_threads(&d);
    if (rc == EXIT_OK) rc = run(&d);
    return shut_down(&d, rc);
}
