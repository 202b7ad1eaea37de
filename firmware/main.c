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
#include "traj.h"

/* The one static: set by the SIGTERM/SIGINT handler, polled by the loop every cycle. */
static volatile sig_atomic_t stop_signal;

static void on_signal(int sig) { stop_signal = sig; }

enum { EXIT_OK = 0, EXIT_RUNTIME = 1, EXIT_USAGE = 2, EXIT_CONFIG = 3, EXIT_SETUP = 4 };

#ifdef FW_HAVE_LINK_SERVER
struct link_args {
    const char *device;
    struct fw_mailbox *mb;
    const char *traj_path;
    int rc;
};
static void *link_main(void *arg)
{
    struct link_args *a = arg;
    a->rc = link_server_run(a->device, a->mb, a->traj_path);
    return NULL;
}
#endif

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
    for (size_t i = 0; i < sizeof buf; i += 4096) buf[i] = 0;
}

int main(int argc, char **argv)
{
    const char *config_path = "/etc/ovf-fw.conf";
    const char *opt_serial = NULL, *opt_can = NULL, *opt_traj = NULL, *opt_log = NULL, *opt_dil = NULL;
    int check_only = 0;
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        const char **dst = NULL;
        if (!strcmp(a, "--config")) dst = &config_path;
        else if (!strcmp(a, "--serial")) dst = &opt_serial;
        else if (!strcmp(a, "--can")) dst = &opt_can;
        else if (!strcmp(a, "--traj")) dst = &opt_traj;
        else if (!strcmp(a, "--log-dir")) dst = &opt_log;
        else if (!strcmp(a, "--time-dilation")) dst = &opt_dil;
        else if (!strcmp(a, "--check-config")) check_only = 1;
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

    /* ---- configuration ---- */
    struct fw_config cfg;
    char err[512];
    fw_config_defaults(&cfg);
    if (fw_config_load(&cfg, config_path, err, sizeof err) != 0) {
        fprintf(stderr, "ovf-fw: config: %s\n", err);
        return EXIT_CONFIG;
    }
    if ((opt_serial && copy_opt(cfg.serial_device, sizeof cfg.serial_device, opt_serial, "--serial")) ||
        (opt_can && copy_opt(cfg.can_interface, sizeof cfg.can_interface, opt_can, "--can")) ||
        (opt_traj && copy_opt(cfg.traj_path, sizeof cfg.traj_path, opt_traj, "--traj")) ||
        (opt_log && copy_opt(cfg.log_dir, sizeof cfg.log_dir, opt_log, "--log-dir")))
        return EXIT_USAGE;
    if (opt_dil) {
        char *end;
        errno = 0;
        cfg.time_dilation = strtod(opt_dil, &end);
        if (errno || end == opt_dil || *end) {
            fprintf(stderr, "ovf-fw: --time-dilation: '%s' is not a number\n", opt_dil);
            return EXIT_USAGE;
        }
    }
    if (fw_config_check(&cfg, err, sizeof err) != 0) {
        fprintf(stderr, "ovf-fw: config: %s\n", err);
        return EXIT_CONFIG;
    }
    if (check_only) {
        printf("%s: ok: rate_hz=%u time_dilation=%g can=%s nodes=%u,%u,%u vision_udp_port=%u traj=%s log_dir=%s\n",
               config_path, cfg.rate_hz, cfg.time_dilation, cfg.can_interface, cfg.joint[0].node_id,
               cfg.joint[1].node_id, cfg.joint[2].node_id, cfg.vision_udp_port, cfg.traj_path, cfg.log_dir);
        return EXIT_OK;
    }
#ifndef FW_HAVE_LINK_SERVER
    if (cfg.serial_device[0]) {
        fprintf(stderr, "ovf-fw: serial_device given but this build has no link server\n");
        return EXIT_CONFIG;
    }
#endif

    /* ---- start-up: all allocation happens here ---- */
    struct fw_mailbox *mb = malloc(sizeof *mb);
    struct fw_tlm_ring *ring = malloc(sizeof *ring);
    struct fw_core *core = malloc(sizeof *core);
    struct fw_in *in = malloc(sizeof *in);
    struct fw_out *out = malloc(sizeof *out);
    if (!mb || !ring || !core || !in || !out) {
        perror("ovf-fw: malloc");
        return EXIT_SETUP;
    }
    memset(ring, 0, sizeof *ring);
    memset(in, 0, sizeof *in);
    memset(out, 0, sizeof *out);
    fw_tlm_init(ring);
    if (fw_mailbox_init(mb, cfg.rate_hz) != 0) {
        perror("ovf-fw: mailbox");
        return EXIT_SETUP;
    }
    if (fw_core_init(core, &cfg, &cfg.robot) != 0) {
        fprintf(stderr, "ovf-fw: control core rejected the configuration or robot parameters\n");
        return EXIT_CONFIG;
    }
    traj_status ts = fw_mailbox_load_initial(mb, cfg.traj_path);
    if (ts != TRAJ_OK)
        fprintf(stderr, "ovf-fw: no trajectory loaded from %s: %s%s%s\n", cfg.traj_path, traj_status_str(ts),
                ts == TRAJ_E_IO ? ": " : "", ts == TRAJ_E_IO ? strerror(errno) : "");
    if (mkdir(cfg.log_dir, 0755) != 0 && errno != EEXIST) {
        fprintf(stderr, "ovf-fw: log_dir %s: %s\n", cfg.log_dir, strerror(errno));
        return EXIT_SETUP;
    }

    struct fw_seam seam = {.can_fd = -1, .udp_fd = -1};
    if (fw_seam_can_open(&seam, cfg.can_interface) != 0 ||
        fw_seam_udp_open(&seam, cfg.vision_bind_address, cfg.vision_udp_port) != 0) {
        fw_seam_close(&seam);
        return EXIT_SETUP;
    }

    struct sigaction sa;
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal;
    if (sigemptyset(&sa.sa_mask) != 0 || sigaction(SIGTERM, &sa, NULL) != 0 || sigaction(SIGINT, &sa, NULL) != 0) {
        perror("ovf-fw: sigaction");
        return EXIT_SETUP;
    }
    /* Helper threads inherit a mask that blocks SIGTERM/SIGINT: the loop thread gets them. */
    sigset_t block, old;
    if (sigemptyset(&block) != 0 || sigaddset(&block, SIGTERM) != 0 || sigaddset(&block, SIGINT) != 0) {
        perror("ovf-fw: sigset");
        return EXIT_SETUP;
    }
    int e = pthread_sigmask(SIG_BLOCK, &block, &old);
    if (e != 0) {
        errno = e;
        perror("ovf-fw: pthread_sigmask");
        return EXIT_SETUP;
    }
    struct fw_tlm_writer *lg = malloc(sizeof *lg); /* 64 KiB line buffer: start-up allocation */
    if (!lg) {
        perror("ovf-fw: malloc");
        return EXIT_SETUP;
    }
    fw_tlm_writer_init(lg, ring, mb, cfg.log_dir);
    pthread_t logger_thread;
    if ((e = pthread_create(&logger_thread, NULL, fw_tlm_writer_main, lg)) != 0) {
        errno = e;
        perror("ovf-fw: pthread_create(logger)");
        return EXIT_SETUP;
    }
#ifdef FW_HAVE_LINK_SERVER
    pthread_t link_thread;
    struct link_args la = {cfg.serial_device, mb, cfg.traj_path, 0};
    int have_link = cfg.serial_device[0] != '\0';
    if (have_link && (e = pthread_create(&link_thread, NULL, link_main, &la)) != 0) {
        errno = e;
        perror("ovf-fw: pthread_create(link)");
        return EXIT_SETUP;
    }
#endif
    if ((e = pthread_sigmask(SIG_SETMASK, &old, NULL)) != 0) {
        errno = e;
        perror("ovf-fw: pthread_sigmask");
        return EXIT_SETUP;
    }

    if (cfg.sched_fifo_priority > 0) {
        struct sched_param sp = {.sched_priority = cfg.sched_fifo_priority};
        if ((e = pthread_setschedparam(pthread_self(), SCHED_FIFO, &sp)) != 0) {
            errno = e;
            perror("ovf-fw: SCHED_FIFO (sched_fifo_priority > 0 needs CAP_SYS_NICE)");
            return EXIT_SETUP;
        }
    }
    prefault_stack();
    if (mlockall(MCL_CURRENT | MCL_FUTURE) != 0)
        perror("ovf-fw: warning: mlockall (page faults possible in the loop; run as root or raise RLIMIT_MEMLOCK)");

    fprintf(stderr, "ovf-fw: %s running at %u Hz (time dilation %g) on %s, vision UDP %s:%u\n", FW_VERSION,
            cfg.rate_hz, cfg.time_dilation, cfg.can_interface, cfg.vision_bind_address, cfg.vision_udp_port);

    /* ---- real-time loop: no allocation, no blocking call except the tick sleep ---- */
    traj_header th;
    int have_th = 0;
    int rc = EXIT_OK;
    uint32_t tx_failed = 0;
    if (fw_seam_clock_start(&seam, cfg.rate_hz, cfg.time_dilation) != 0) rc = EXIT_RUNTIME;
    while (rc == EXIT_OK) {
        if (fw_seam_clock_wait(&seam, &in->now_ns, &in->overruns, &in->late_us) != 0) {
            rc = EXIT_RUNTIME;
            break;
        }
        int nf = fw_seam_can_recv(&seam, in->frames, FW_IN_MAX_FRAMES);
        int nd = fw_seam_udp_recv(&seam, in->dgrams, FW_IN_MAX_DGRAMS);
        in->n_frames = nf > 0 ? (uint32_t)nf : 0;
        in->n_dgrams = nd > 0 ? (uint32_t)nd : 0;
        /* A receive error on the CAN socket is reported like a refused send (FW_FAULT_CAN_TX). */
        in->tx_failed = tx_failed + (nf < 0 ? 1u : 0u);
        in->signal = stop_signal != 0;
        in->cmd = fw_mailbox_rt_take_command(mb, core->cmd_seq_done, &in->cmd_seq);
        size_t len;
        int replaced;
        in->traj = fw_mailbox_rt_traj(mb, !out->traj_locked && core->state != FW_STATE_ENABLING, &len, &replaced);
        if (replaced || (in->traj && !have_th)) have_th = traj_parse_header(in->traj, len, 0, &th) == TRAJ_OK;
        if (!in->traj) have_th = 0;
        in->traj_count = have_th ? th.count : 0;
        if (!have_th) in->traj = NULL;

        fw_core_step(core, in, out);

        tx_failed = fw_seam_can_send(&seam, out->frames, out->n_frames);
        if (out->rec_valid)
            (void)fw_tlm_push(ring, &out->rec,
                              (out->run_started ? FW_TLM_START : 0u) | (out->run_ended ? FW_TLM_END : 0u));
        fw_mailbox_rt_set_state(mb, core->state);
        if (core->cycle % cfg.status_period_cycles == 0 || out->exit_now) {
            struct fw_status st;
            fw_core_status(core, have_th ? &th : NULL, &st);
            st.vision_bad = core->vision_bad;
            (void)fw_mailbox_rt_publish(mb, &st);
        }
        if (out->exit_now) {
            /* The last frames (disable voltage, NMT pre-operational) must get out: retry refused sends. */
            const struct timespec ms = {0, 1000000L};
            for (int k = 0; k < 20 && tx_failed; k++) {
                (void)nanosleep(&ms, NULL);
                tx_failed = fw_seam_can_send(&seam, out->frames, out->n_frames);
            }
            if (tx_failed) fprintf(stderr, "ovf-fw: %u final frames refused by the CAN socket\n", tx_failed);
            break;
        }
    }

    if (rc != EXIT_OK) {
        /* The loop failed: last-resort quick stop + zero torque, then NMT pre-operational. */
        fw_core_emergency_frames(core, out);
        const struct timespec ms = {0, 2000000L};
        for (int k = 0; k < 5; k++) {
            if (fw_seam_can_send(&seam, out->frames, out->n_frames) != 0) perror("ovf-fw: emergency stop frames");
            (void)nanosleep(&ms, NULL);
        }
    }
    /* ---- shutdown: the motors are safe (quick stop, disable, NMT pre-operational sent) ---- */
    fprintf(stderr,
            "ovf-fw: stopping (%s), %llu cycles, %llu overruns, faults 0x%04x (first %s, node %u, code 0x%x, "
            "cycle %llu), telemetry dropped %u\n",
            stop_signal ? "signal" : "error", (unsigned long long)core->cycle, (unsigned long long)core->overruns,
            core->faults, core->first_fault ? fw_fault_name(core->first_fault) : "none", core->fault_node,
            core->fault_code, (unsigned long long)core->fault_cycle, atomic_load(&ring->dropped));
    fw_mailbox_request_exit(mb);
    atomic_store(&lg->quit, 1);
    if ((e = pthread_join(logger_thread, NULL)) != 0) {
        errno = e;
        perror("ovf-fw: pthread_join(logger)");
    }
#ifdef FW_HAVE_LINK_SERVER
    if (have_link) {
        if ((e = pthread_join(link_thread, NULL)) != 0) {
            errno = e;
            perror("ovf-fw: pthread_join(link)");
        }
        if (la.rc != 0) rc = rc ? rc : EXIT_RUNTIME;
    }
#endif
    fw_seam_close(&seam);
    fw_mailbox_destroy(mb);
    free(out);
    free(in);
    free(core);
    free(ring);
    free(mb);
    if (lg->failed && rc == EXIT_OK) rc = EXIT_RUNTIME;
    free(lg);
    return rc;
}
