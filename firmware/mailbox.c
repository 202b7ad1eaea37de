/* mailbox.c - RT/link thread mailbox: atomic command word, trylock status snapshot, trajectory double buffer. */
#include "mailbox.h"

#include <errno.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

int fw_mailbox_init(struct fw_mailbox *mb, uint32_t rate_hz)
{
    memset(mb, 0, sizeof *mb);
    atomic_init(&mb->cmd_word, 0u);
    atomic_init(&mb->rt_state, (unsigned)FW_STATE_BOOT);
    atomic_init(&mb->traj_active, 0);
    atomic_init(&mb->traj_pending, 0);
    atomic_init(&mb->exit_requested, 0);
    mb->rate_hz = rate_hz;
    for (int i = 0; i < 3; i++)
        mb->joint_min[i] = mb->joint_max[i] = mb->joint_vmax[i] = NAN;
    int e;
    if ((e = pthread_mutex_init(&mb->cmd_lock, NULL)) != 0 || (e = pthread_mutex_init(&mb->status_lock, NULL)) != 0 ||
        (e = pthread_mutex_init(&mb->log_lock, NULL)) != 0) {
        errno = e;
        return -1;
    }
    for (int i = 0; i < 2; i++) {
        mb->traj_buf[i] = malloc(TRAJ_MAX_BYTES);
        if (!mb->traj_buf[i]) return -1;
        /* Touch the pages now so that mlockall(MCL_CURRENT) locks them. */
        memset(mb->traj_buf[i], 0, TRAJ_MAX_BYTES);
    }
    memcpy(mb->status.version, FW_VERSION, sizeof FW_VERSION);
    mb->status.rate_hz = rate_hz;
    return 0;
}

void fw_mailbox_destroy(struct fw_mailbox *mb)
{
    free(mb->traj_buf[0]);
    free(mb->traj_buf[1]);
    mb->traj_buf[0] = mb->traj_buf[1] = NULL;
    (void)pthread_mutex_destroy(&mb->cmd_lock);
    (void)pthread_mutex_destroy(&mb->status_lock);
    (void)pthread_mutex_destroy(&mb->log_lock);
}

traj_status fw_mailbox_load_initial(struct fw_mailbox *mb, const char *traj_path)
{
    int a = atomic_load(&mb->traj_active);
    traj_header h;
    traj_status s = traj_load_file(traj_path, mb->traj_buf[a], TRAJ_MAX_BYTES, &mb->traj_len[a], mb->rate_hz, &h);
    if (s != TRAJ_OK) mb->traj_len[a] = 0;
    return s;
}

void fw_mailbox_request_exit(struct fw_mailbox *mb)
{
    atomic_store(&mb->exit_requested, 1);
}

int fw_mailbox_exit_requested(struct fw_mailbox *mb)
{
    return atomic_load(&mb->exit_requested);
}

void fw_mailbox_set_log(struct fw_mailbox *mb, const char *path, uint32_t run_id, int complete)
{
    if (pthread_mutex_lock(&mb->log_lock) != 0) return;
    size_t n = strlen(path);
    if (n >= sizeof mb->log_path) n = sizeof mb->log_path - 1;
    memcpy(mb->log_path, path, n);
    mb->log_path[n] = '\0';
    mb->log_run_id = run_id;
    mb->log_complete = complete;
    (void)pthread_mutex_unlock(&mb->log_lock);
}

/* ---- RT side ---- */

enum fw_cmd fw_mailbox_rt_take_command(struct fw_mailbox *mb, uint32_t done_seq, uint32_t *seq)
{
    unsigned w = atomic_load_explicit(&mb->cmd_word, memory_order_acquire);
    uint32_t s = w >> 4;
    if (w == 0 || s == done_seq) return FW_CMD_NONE;
    *seq = s;
    return (enum fw_cmd)(w & 15u);
}

int fw_mailbox_rt_publish(struct fw_mailbox *mb, const struct fw_status *s)
{
    if (pthread_mutex_trylock(&mb->status_lock) != 0) return 0;
    mb->status = *s;
    (void)pthread_mutex_unlock(&mb->status_lock);
    return 1;
}

const uint8_t *fw_mailbox_rt_traj(struct fw_mailbox *mb, int idle, size_t *len, int *replaced)
{
    *replaced = 0;
    int a = atomic_load_explicit(&mb->traj_active, memory_order_relaxed);
    if (idle && atomic_load_explicit(&mb->traj_pending, memory_order_acquire)) {
        a = 1 - a;
        atomic_store_explicit(&mb->traj_active, a, memory_order_relaxed);
        atomic_store_explicit(&mb->traj_pending, 0, memory_order_release);
        *replaced = 1;
    }
    *len = mb->traj_len[a];
    return *len ? mb->traj_buf[a] : NULL;
}

void fw_mailbox_rt_set_state(struct fw_mailbox *mb, enum fw_state st)
{
    atomic_store_explicit(&mb->rt_state, (unsigned)st, memory_order_release);
}

/* ---- link side ---- */

uint32_t fw_mailbox_post(struct fw_mailbox *mb, enum fw_cmd cmd)
{
    if (pthread_mutex_lock(&mb->cmd_lock) != 0) return 0;
    mb->cmd_seq = (mb->cmd_seq + 1u) & 0x0FFFFFFFu;
    if (mb->cmd_seq == 0) mb->cmd_seq = 1;
    uint32_t seq = mb->cmd_seq;
    atomic_store_explicit(&mb->cmd_word, (seq << 4) | ((unsigned)cmd & 15u), memory_order_release);
    (void)pthread_mutex_unlock(&mb->cmd_lock);
    return seq;
}

void fw_mailbox_status(struct fw_mailbox *mb, struct fw_status *out)
{
    if (pthread_mutex_lock(&mb->status_lock) != 0) {
        memset(out, 0, sizeof *out);
        return;
    }
    *out = mb->status;
    (void)pthread_mutex_unlock(&mb->status_lock);
}

int fw_mailbox_wait(struct fw_mailbox *mb, uint32_t seq, int timeout_ms, int32_t *result)
{
    struct fw_status st;
    const struct timespec ms = {0, 1000000L};
    for (int waited = 0;; waited++) {
        fw_mailbox_status(mb, &st);
        if (st.cmd_seq_done == seq) {
            if (result) *result = st.cmd_result;
            return 0;
        }
        if (waited >= timeout_ms) break;
        (void)nanosleep(&ms, NULL);
    }
    errno = ETIMEDOUT;
    return -1;
}

int fw_mailbox_may_replace(struct fw_mailbox *mb)
{
    unsigned st = atomic_load_explicit(&mb->rt_state, memory_order_acquire);
    int idle = st == FW_STATE_IDLE || st == FW_STATE_FAULT || st == FW_STATE_BOOT;
    return idle && !atomic_load_explicit(&mb->traj_pending, memory_order_acquire);
}

uint8_t *fw_mailbox_traj_spare(struct fw_mailbox *mb, size_t *capacity)
{
    if (!fw_mailbox_may_replace(mb)) {
        errno = EBUSY;
        return NULL;
    }
    if (capacity) *capacity = TRAJ_MAX_BYTES;
    return mb->traj_buf[1 - atomic_load_explicit(&mb->traj_active, memory_order_acquire)];
}

int fw_mailbox_traj_commit(struct fw_mailbox *mb, size_t len)
{
    if (!fw_mailbox_may_replace(mb)) {
        errno = EBUSY;
        return -1;
    }
    int spare = 1 - atomic_load_explicit(&mb->traj_active, memory_order_acquire);
    traj_header h;
    traj_status s = traj_validate(mb->traj_buf[spare], len, mb->rate_hz, &h);
    if (s != TRAJ_OK) return (int)s;
    mb->traj_len[spare] = len;
    atomic_store_explicit(&mb->traj_pending, 1, memory_order_release);
    return TRAJ_OK;
}

int fw_mailbox_log_info(struct fw_mailbox *mb, char *path, size_t cap, uint32_t *run_id, int *complete)
{
    if (pthread_mutex_lock(&mb->log_lock) != 0) return -1;
    int rc = 0;
    if (mb->log_run_id == 0 || cap == 0) {
        errno = ENOENT;
        rc = -1;
    } else {
        size_t n = strlen(mb->log_path);
        if (n >= cap) n = cap - 1;
        memcpy(path, mb->log_path, n);
        path[n] = '\0';
        if (run_id) *run_id = mb->log_run_id;
        if (complete) *complete = mb->log_complete;
    }
    (void)pthread_mutex_unlock(&mb->log_lock);
    return rc;
}

void fw_mailbox_set_joint_limits(struct fw_mailbox *mb, const double min[3], const double max[3], const double vmax[3])
{
    for (int i = 0; i < 3; i++) {
        mb->joint_min[i] = min[i];
        mb->joint_max[i] = max[i];
        mb->joint_vmax[i] = vmax[i];
    }
}

void fw_mailbox_set_limits(struct fw_mailbox *mb, const traj_limits *lim)
{
    mb->limits = *lim;
    mb->limits_set = 1;
}

const traj_limits *fw_mailbox_limits(const struct fw_mailbox *mb)
{
    return mb->limits_set ? &mb->limits : NULL;
}
