/* fw_harness.c - test firmware: the real link_server/mailbox/store/traj code with a simulated RT loop instead of CAN. */
#include <errno.h>
#include <pthread.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "../../firmware/config.h"
#include "../../firmware/mailbox.h"
#include "../../firmware/traj.h"
#include "../../firmware/trajmeta.h"

/*
 * Usage: fw_harness DEVICE[@BAUD] TRAJ_PATH LOG_DIR [RATE_HZ [FAULT_BITS]]
 * FAULT_BITS (e.g. 0x10) latches those faults at start-up (state FAULT until RESET);
 * "boot" instead keeps the loop in BOOT (drives not up: no image taken over)
 * until SIGUSR1: the test decides when the drives come up, not a clock.
 * SIGUSR2 stalls the loop (no cycle, no snapshot) until the next SIGUSR2: a
 * loop that does not run, for as long as the test needs it; it says
 * "fw_harness: loop stalled" on stderr once it is. The link
 * server's "link: serving" line on stderr says the harness is ready (its
 * signal handlers are set before): the tests wait for it, not for a time.
 * The RT thread is a stand-in for the daemon's control loop: it takes
 * commands from the mailbox, "flies" the active trajectory 20x faster than
 * real time, writes a telemetry CSV (reference plus a small deterministic
 * tracking error) and publishes the status snapshot every millisecond.
 * Used by tests/link (pty uploads, fault injection, power loss, bench); the
 * CAN-driven daemon itself is tested by the firmware and HIL suites.
 * The robot model and limits are the configuration's defaults, or those of the
 * file $FW_HARNESS_CONFIG (firmware/config.c syntax) if set.
 * The run log starts like the daemon's: the column line, then the provenance
 * lines of trajmeta_format_log.
 */

typedef struct {
    struct fw_mailbox *mb;
    const char *log_dir;
    const char *meta_path;
    uint32_t faults;
    int boot;
    volatile sig_atomic_t *stop;
} rt_args;

static volatile sig_atomic_t g_stop;
static volatile sig_atomic_t g_drives_up;
static volatile sig_atomic_t g_stalled;
static struct fw_mailbox g_mb; /* test program: the daemon owns its mailbox the same way */

static void on_signal(int sig)
{
    (void)sig;
    g_stop = 1;
    fw_mailbox_request_exit(&g_mb); /* one lock-free atomic store: async-signal-safe */
}

static void on_drives_up(int sig)
{
    (void)sig;
    g_drives_up = 1;
}

static void on_stall(int sig)
{
    (void)sig;
    g_stalled = !g_stalled;
}

static void *rt_loop(void *arg)
{
    rt_args *a = arg;
    struct fw_mailbox *mb = a->mb;
    struct fw_status st;
    memset(&st, 0, sizeof st);
    snprintf(st.version, sizeof st.version, "%s", FW_VERSION);
    st.rate_hz = mb->rate_hz;
    st.faults = a->faults;
    st.first_fault = a->faults & -a->faults;
    st.state = a->faults ? FW_STATE_FAULT : a->boot ? FW_STATE_BOOT : FW_STATE_IDLE;
    fw_mailbox_rt_set_state(mb, (enum fw_state)st.state);
    uint32_t done = 0, sample = 0;
    int stalled = 0;
    FILE *log = NULL;
    char path[512] = "";
    const struct timespec tick = {0, 1000000L};
    while (!*a->stop && !fw_mailbox_exit_requested(mb)) {
        if (g_stalled) {
            if (!stalled) fprintf(stderr, "fw_harness: loop stalled\n"); /* the test waits for this line */
            stalled = 1;
            nanosleep(&tick, NULL);
            continue;
        }
        stalled = 0;
        if (st.state == FW_STATE_BOOT && g_drives_up) st.state = FW_STATE_IDLE;
        int idle = st.state == FW_STATE_IDLE || st.state == FW_STATE_FAULT;
        size_t len = 0;
        int replaced = 0;
        const uint8_t *img = fw_mailbox_rt_traj(mb, idle, &len, &replaced);
        traj_header h;
        st.has_traj = img && traj_validate(img, len, mb->rate_hz, &h) == TRAJ_OK;
        if (st.has_traj) {
            st.traj_id = traj_id(h.hash);
            memcpy(st.traj_sha, h.hash, 32);
            st.traj_samples = h.count;
            st.traj_rate_hz = h.rate_hz;
        }
        uint32_t seq = 0;
        enum fw_cmd cmd = fw_mailbox_rt_take_command(mb, done, &seq);
        if (cmd != FW_CMD_NONE) {
            done = seq;
            st.cmd_seq_done = seq;
            st.cmd_result = FW_CMD_OK;
            if (cmd == FW_CMD_START) {
                if (st.state != FW_STATE_IDLE)
                    st.cmd_result = st.faults ? FW_CMD_E_FAULTS : FW_CMD_E_STATE;
                else if (!st.has_traj)
                    st.cmd_result = FW_CMD_E_NO_TRAJ;
                else {
                    st.run_id++;
                    snprintf(path, sizeof path, "%s/run-%u.csv", a->log_dir, (unsigned)st.run_id);
                    log = fopen(path, "w");
                    if (log)
                        fprintf(log, "cycle,t,sample,x_ref,y_ref,psi_ref,x_g,y_g,psi_g,x_ch,y_ch,psi_ch,"
                                     "theta1,theta2,theta3,faults\n");
                    if (log) {
                        traj_meta_set set;
                        const traj_meta *m = NULL;
                        char head[1024];
                        if (trajmeta_load(a->meta_path, &set) == 0) m = trajmeta_find(&set, st.traj_sha);
                        if (trajmeta_format_log(st.traj_sha, m, head, sizeof head) > 0) fputs(head, log);
                    }
                    fw_mailbox_set_log(mb, path, st.run_id, 0);
                    sample = 0;
                    st.state = FW_STATE_RUNNING;
                }
            } else if (cmd == FW_CMD_STOP) {
                if (st.state == FW_STATE_RUNNING) st.state = FW_STATE_IDLE;
            } else if (cmd == FW_CMD_RESET_FAULTS) {
                st.faults = 0;
                st.first_fault = 0;
                if (st.state == FW_STATE_FAULT) st.state = FW_STATE_IDLE;
            } else {
                st.cmd_result = FW_CMD_E_UNKNOWN;
            }
        }
        if (st.state == FW_STATE_RUNNING) {
            for (int k = 0; k < 20 && sample < st.traj_samples; k++, sample++) {
                double v[10];
                traj_sample(img, sample, v);
                double lag = 0.002 * (double)(st.traj_samples - sample) / (double)st.traj_samples;
                if (log)
                    fprintf(log, "%u,%.6f,%u,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,0x%x\n",
                            (unsigned)sample, v[0], (unsigned)sample, v[1], v[2], v[3], v[1] - lag, v[2] + lag,
                            v[3] + lag, v[7], v[8], v[9], v[4], v[5], v[6], (unsigned)st.faults);
            }
            st.sample_index = sample;
            if (sample >= st.traj_samples) {
                if (log) fclose(log);
                log = NULL;
                fw_mailbox_set_log(mb, path, st.run_id, 1);
                st.state = FW_STATE_IDLE;
            }
        }
        if (st.state != FW_STATE_RUNNING && log) {
            fclose(log);
            log = NULL;
            fw_mailbox_set_log(mb, path, st.run_id, 1);
        }
        fw_mailbox_rt_set_state(mb, (enum fw_state)st.state);
        st.cycles++;
        (void)fw_mailbox_rt_publish(mb, &st);
        nanosleep(&tick, NULL);
    }
    if (log) fclose(log);
    return NULL;
}

int main(int argc, char **argv)
{
    if (argc < 4) {
        fprintf(stderr, "usage: %s DEVICE[@BAUD] TRAJ_PATH LOG_DIR [RATE_HZ [FAULT_BITS]]\n", argv[0]);
        return 2;
    }
    uint32_t rate = argc > 4 ? (uint32_t)strtoul(argv[4], NULL, 10) : 500;
    if (fw_mailbox_init(&g_mb, rate) != 0) {
        perror("fw_mailbox_init");
        return 1;
    }
    struct fw_config cfg; /* the joint limits HELLO reports: the configuration's defaults, as the daemon's */
    fw_config_defaults(&cfg);
    const char *cfg_path = getenv("FW_HARNESS_CONFIG");
    char err[400];
    if (cfg_path != NULL && fw_config_load(&cfg, cfg_path, err, sizeof err) != 0) {
        fprintf(stderr, "fw_harness: %s\n", err);
        return 2;
    }
    double lo[3], hi[3], vmax[3];
    for (int i = 0; i < 3; i++) {
        lo[i] = cfg.joint[i].min_rad;
        hi[i] = cfg.joint[i].max_rad;
        vmax[i] = cfg.joint[i].rate_max_rad_s;
    }
    fw_mailbox_set_joint_limits(&g_mb, lo, hi, vmax);
    traj_limits lim; /* and those COMMIT checks a trajectory against */
    fw_config_traj_limits(&cfg, &lim);
    fw_mailbox_set_limits(&g_mb, &lim);
    traj_status ts = fw_mailbox_load_initial(&g_mb, argv[2]);
    fprintf(stderr, "fw_harness: initial trajectory: %s\n", traj_status_str(ts));
    struct sigaction sa;
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal;
    sigaction(SIGTERM, &sa, NULL);
    sigaction(SIGINT, &sa, NULL);
    sa.sa_handler = on_drives_up;
    sigaction(SIGUSR1, &sa, NULL);
    sa.sa_handler = on_stall;
    sigaction(SIGUSR2, &sa, NULL);
    uint32_t faults = 0;
    int boot = argc > 5 && strcmp(argv[5], "boot") == 0;
    if (argc > 5 && !boot) faults = (uint32_t)strtoul(argv[5], NULL, 0);
    static char meta_path[600];
    if (trajmeta_path(argv[2], meta_path, sizeof meta_path) != 0) return 2;
    rt_args a = {&g_mb, argv[3], meta_path, faults, boot, &g_stop};
    pthread_t rt;
    if (pthread_create(&rt, NULL, rt_loop, &a) != 0) {
        perror("pthread_create");
        return 1;
    }
    /* The link server starts once the loop has published its first snapshot: before that the status
     * reads as a daemon booting, and a test that uploaded then would see a loop that takes nothing. */
    const struct timespec ms = {0, 1000000L};
    for (struct fw_status first; fw_mailbox_status(&g_mb, &first), first.cycles == 0 && !g_stop;)
        nanosleep(&ms, NULL);
    /* the link thread is the main thread here */
    int rc = link_server_run(argv[1], &g_mb, argv[2]);
    fw_mailbox_request_exit(&g_mb);
    pthread_join(rt, NULL);
    fw_mailbox_destroy(&g_mb);
    return rc == 0 ? 0 : 1;
}
