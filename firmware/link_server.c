/* link_server.c - the firmware end of the serial upload/command link (non-real-time thread, see docs/link.md). */
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

#include "../shared/link/link.h"
#include "mailbox.h"
#include "seam.h"
#include "store.h"
#include "traj.h"
#include "trajmeta.h"

/*
 * Runs in the daemon's link thread, never in the RT cycle: it only talks to
 * the RT loop through mailbox.h (commands, status snapshot, spare trajectory
 * buffer). Requests are processed strictly in sequence order; a duplicate is
 * answered from the cached reply so that a retransmitted START never starts
 * twice and a retransmitted COMMIT never commits twice.
 *
 * An upload is received into the mailbox's spare buffer (bounded by
 * TRAJ_MAX_BYTES), its SHA-256 is computed on the fly, and on COMMIT the
 * image is validated again (traj_validate at the control rate), written to
 * <traj_path>.tmp, fsync'ed, read back and hashed, renamed over traj_path,
 * the folder fsync'ed, and only then handed to the RT loop. The upload's
 * provenance (LINK_F_META) is published first, beside it (trajmeta.h).
 * The commit runs in a worker thread started with the server: however long
 * the storage takes, every request meanwhile (a retransmitted COMMIT or any
 * other) is answered IN_PROGRESS with the commit's stage and is not processed, so
 * the host waits exactly as long as the firmware is working; the final reply
 * is then sent by itself and cached for the commit's seq.
 */

_Static_assert(sizeof(ffd_params) == LINK_ROBOT_VALUES * sizeof(double), "HELLO_REPLY robot: ffd_params doubles");
_Static_assert(sizeof(((link_hello_reply *)0)->robot) == sizeof(ffd_params), "HELLO_REPLY robot size");

enum {
    POLL_MS = 100,             /* exit request noticed within this */
    UPLOAD_IDLE_MS = 30000,    /* an upload without traffic for this long is dropped */
    CMD_GUARD_MS = 10000,      /* a control loop that takes no command for this long is dead */
    TX_WAIT_MS = 2000,         /* give up writing a reply after this */
    TAKEOVER_SNAPSHOTS = 4,    /* status snapshots of the RT loop within which it shows a committed image */
    TAKEOVER_GUARD_MS = 10000, /* ... unless it is dead */
    JOB_POLL_MS = 5,           /* a finished commit is answered within this */
    RX_BUF = 4096
};

/* The commit worker: a thread started with the server that validates and stores a committed upload
 * while the link thread goes on answering the line (IN_PROGRESS). One of the two at a time uses the
 * storage, the provenance and the mailbox: the link thread hands them over with a queued job and
 * has them back once the job is done (state, under lock). */
typedef enum { JOB_IDLE, JOB_QUEUED, JOB_DONE } job_state;

typedef struct {
    pthread_mutex_t lock;
    pthread_cond_t wake;
    int state;     /* job_state */
    int quit;      /* the server ends: the worker returns once nothing is queued */
    uint8_t stage; /* link_stage of the job being worked on */
    uint16_t seq;  /* of its UPLOAD_COMMIT */
    int64_t start_ms;
    uint32_t size;
    uint8_t sha[32];
} commit_job;

typedef struct {
    int fd;
    struct fw_mailbox *mb;
    store st;
    store meta_st;      /* <traj_path>.meta */
    traj_meta_set meta; /* its content */
    traj_meta up_meta;  /* provenance of the upload in progress */
    link_session sess;
    link_decoder dec;
    /* upload in progress */
    int up_active;
    uint32_t up_size, up_received;
    uint8_t up_sha[32];
    traj_sha256_ctx up_hash;
    uint8_t *spare;
    int64_t last_rx_ms;
    /* telemetry file of the last LOG_INFO */
    char log_path[256];
    uint32_t log_run;
    /* commit in the worker: every request is answered IN_PROGRESS until it is done */
    commit_job job;
    link_msg job_out; /* the worker's reply (the worker's until the job is done) */
    int commit_pending;
    /* a command (start/stop/reset) posted to the RT loop and not taken yet: answered IN_PROGRESS too */
    int cmd_pending;
    uint32_t cmd_seq; /* fw_mailbox_post's */
    uint8_t cmd_type; /* the request's link_type */
    uint16_t cmd_req; /* the request's seq */
    int64_t cmd_ms;   /* when it was posted */
    /* scratch */
    link_frame frame;
    link_msg in, out;
    uint8_t tx[LINK_MAX_ENCODED];
} server;

/* A commit or a command is being carried out: requests are answered IN_PROGRESS meanwhile. */
static int job_pending(const server *s)
{
    return s->commit_pending || s->cmd_pending;
}

static int64_t now_ms(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000 + ts.tv_nsec / 1000000;
}

/* A default mutex of the server's own, locked and unlocked by the same thread: cannot fail. */
static void job_lock(commit_job *j)
{
    (void)pthread_mutex_lock(&j->lock);
}

static void job_unlock(commit_job *j)
{
    (void)pthread_mutex_unlock(&j->lock);
}

static void job_stage(server *s, uint8_t stage)
{
    job_lock(&s->job);
    s->job.stage = stage;
    job_unlock(&s->job);
}

static void write_all(server *s, const uint8_t *p, size_t len)
{
    if (s->fd >= 0)
        (void)fw_seam_serial_write(s->fd, p, len, TX_WAIT_MS); /* line gone: the host times out and retries */
}

static void upload_drop(server *s)
{
    s->up_active = 0;
    s->up_received = 0;
    s->spare = NULL;
}

static void reply_error(link_msg *out, uint16_t code, const char *fmt, ...) __attribute__((format(printf, 3, 4)));

static void reply_error(link_msg *out, uint16_t code, const char *fmt, ...)
{
    out->type = LINK_T_ERROR;
    out->u.error.code = code;
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(out->u.error.text, sizeof out->u.error.text, fmt, ap);
    va_end(ap);
}

static uint32_t control_rate(server *s)
{
    struct fw_status st;
    fw_mailbox_status(s->mb, &st);
    return st.rate_hz ? st.rate_hz : s->mb->rate_hz;
}

static void do_hello(server *s)
{
    if (s->up_active) upload_drop(s);
    link_hello_reply *h = &s->out.u.hello_reply;
    s->out.type = LINK_T_HELLO_REPLY;
    h->version = LINK_PROTO_VERSION;
    h->chunk_max = LINK_CHUNK_MAX;
    h->window = LINK_WINDOW;
    h->max_traj_bytes = TRAJ_MAX_BYTES;
    h->rate_hz = control_rate(s);
    for (int i = 0; i < 3; i++) { /* the configuration's (NaN if the daemon gave none) */
        h->joint_min[i] = s->mb->joint_min[i];
        h->joint_max[i] = s->mb->joint_max[i];
        h->joint_vmax[i] = s->mb->joint_vmax[i];
    }
    snprintf(h->fw_version, sizeof h->fw_version, "%s", FW_VERSION);
    const traj_limits *lim = fw_mailbox_limits(s->mb);
    if (lim != NULL)
        memcpy(h->robot, &lim->robot, sizeof h->robot);
    else
        for (int i = 0; i < LINK_ROBOT_VALUES; i++)
            h->robot[i] = (double)NAN; /* not configured: unknown */
}

static void do_status(server *s)
{
    struct fw_status st;
    fw_mailbox_status(s->mb, &st);
    link_status *o = &s->out.u.status;
    s->out.type = LINK_T_STATUS;
#define COPY_S_(x, kind, name)    o->name = st.name;
#define COPY_A_(x, kind, name, n) memcpy(o->name, st.name, sizeof o->name);
    LINK_F_STATUS(COPY_S_, COPY_A_, ~)                /* the snapshot has the STATUS fields under their own names */
    if (o->rate_hz == 0) o->rate_hz = s->mb->rate_hz; /* before the loop's first snapshot */
    o->upload_active = s->up_active ? 1 : 0;
    o->upload_received = s->up_received;
    const traj_meta *m = o->has_traj ? trajmeta_find(&s->meta, o->traj_sha) : NULL;
    if (m != NULL) { /* only the entry bound to the stored trajectory's hash */
#define META_A_(x, kind, name, n) memcpy(o->name, m->name, sizeof o->name);
        LINK_F_META(~, META_A_, ~)
#undef META_A_
    }
}

/* Why the spare buffer is not available: executing, or the previous upload not taken over yet. */
static void busy_reason(server *s, link_msg *out)
{
    struct fw_status st;
    fw_mailbox_status(s->mb, &st);
    if (st.state == FW_STATE_IDLE || st.state == FW_STATE_FAULT || st.state == FW_STATE_BOOT)
        reply_error(out, LINK_E_BUSY, "previous upload not yet taken over by the control loop (state %s): retry",
                    st.state == FW_STATE_BOOT    ? "boot"
                    : st.state == FW_STATE_FAULT ? "fault"
                                                 : "idle");
    else
        reply_error(out, LINK_E_BUSY, "trajectory executing: abort it with host stop first");
}

static void do_begin(server *s)
{
    const link_upload_begin *b = &s->in.u.begin;
    if (s->up_active) upload_drop(s); /* a new BEGIN replaces an unfinished upload */
    if (b->size > TRAJ_MAX_BYTES) {
        reply_error(&s->out, LINK_E_TOO_LARGE, "%u bytes > firmware maximum %u (%u samples)", (unsigned)b->size,
                    (unsigned)TRAJ_MAX_BYTES, (unsigned)TRAJ_MAX_SAMPLES);
        return;
    }
    if (b->size < TRAJ_HEADER_BYTES) {
        reply_error(&s->out, LINK_E_INVALID, "%u bytes is shorter than a trajectory header", (unsigned)b->size);
        return;
    }
    size_t cap = 0;
    uint8_t *spare = fw_mailbox_traj_spare(s->mb, &cap);
    if (spare == NULL || cap < b->size) {
        busy_reason(s, &s->out);
        return;
    }
    memset(&s->up_meta, 0, sizeof s->up_meta);
#define META_A_(x, kind, name, n) memcpy(s->up_meta.name, b->name, sizeof s->up_meta.name);
    LINK_F_META(~, META_A_, ~)
#undef META_A_
    if (!trajmeta_valid(&s->up_meta)) {
        reply_error(&s->out, LINK_E_INVALID, "metadata: scenario or planner text with a control character");
        return;
    }
    s->spare = spare;
    s->up_active = 1;
    s->up_size = b->size;
    s->up_received = 0;
    memcpy(s->up_sha, b->sha, 32);
    traj_sha256_init(&s->up_hash);
    s->out.type = LINK_T_OK;
}

static void do_chunk(server *s)
{
    const link_chunk *c = &s->in.u.chunk;
    if (!s->up_active) {
        reply_error(&s->out, LINK_E_NO_UPLOAD, "chunk without UPLOAD_BEGIN");
        return;
    }
    if (c->offset != s->up_received) {
        reply_error(&s->out, LINK_E_OFFSET, "chunk at %u, expected %u", (unsigned)c->offset, (unsigned)s->up_received);
        upload_drop(s);
        return;
    }
    if ((uint64_t)c->offset + c->len > s->up_size) {
        reply_error(&s->out, LINK_E_TOO_LARGE, "chunk beyond the announced %u bytes", (unsigned)s->up_size);
        upload_drop(s);
        return;
    }
    memcpy(s->spare + c->offset, c->data, c->len);
    traj_sha256_update(&s->up_hash, c->data, c->len);
    uint32_t before = s->up_received;
    s->up_received += c->len;
    if (before < TRAJ_HEADER_BYTES && s->up_received >= TRAJ_HEADER_BYTES) {
        /* Early check of the header: a wrong rate or size fails now, not after the whole transfer. */
        traj_header h;
        traj_status ts = traj_parse_header(s->spare, s->up_received, control_rate(s), &h);
        if (ts == TRAJ_OK && traj_image_size(h.count) != s->up_size) ts = TRAJ_E_SIZE;
        if (ts != TRAJ_OK) {
            reply_error(&s->out, LINK_E_INVALID, "header: %s (control rate %u Hz)", traj_status_str(ts),
                        (unsigned)control_rate(s));
            upload_drop(s);
            return;
        }
    }
    s->out.type = LINK_T_OK;
}

/* SHA-256 of the candidate file as it is on disk, read back in small blocks. */
static int hash_file(const char *path, uint32_t expect_len, uint8_t out[32])
{
    int fd = open(path, O_RDONLY | O_CLOEXEC);
    if (fd < 0) return -1;
    traj_sha256_ctx h;
    traj_sha256_init(&h);
    uint8_t buf[4096];
    uint32_t total = 0;
    for (;;) {
        ssize_t k = read(fd, buf, sizeof buf);
        if (k < 0 && errno == EINTR) continue;
        if (k < 0) {
            close(fd);
            return -1;
        }
        if (k == 0) break;
        traj_sha256_update(&h, buf, (size_t)k);
        total += (uint32_t)k;
    }
    close(fd);
    traj_sha256_final(&h, out);
    return total == expect_len ? 0 : -1;
}

/* The embedded hash of the trajectory file on disk now; 0, or -1 if there is none readable. */
static int disk_hash(const server *s, uint8_t out[32])
{
    int fd = open(s->st.path, O_RDONLY | O_CLOEXEC);
    if (fd < 0) return -1;
    ssize_t k = pread(fd, out, 32, 32);
    (void)close(fd);
    return k == 32 ? 0 : -1;
}

/* The provenance file for the upload with embedded hash `hash`, published before the trajectory
 * (trajmeta.h: every crash leaves an entry for whichever trajectory survives). 0, or -1 replied. */
static int publish_meta(server *s, const uint8_t hash[32], link_msg *out)
{
    uint8_t disk[32];
    traj_meta_set next;
    memcpy(s->up_meta.traj_sha, hash, 32);
    trajmeta_next(&s->meta, disk_hash(s, disk) == 0 ? disk : NULL, &s->up_meta, &next);
    uint8_t buf[TRAJMETA_FILE_BYTES];
    trajmeta_encode(&next, buf);
    store_status ss = store_begin(&s->meta_st, sizeof buf);
    if (ss == STORE_OK) ss = store_write(&s->meta_st, 0, buf, sizeof buf);
    if (ss == STORE_OK) ss = store_flush(&s->meta_st);
    if (ss == STORE_OK) ss = store_publish(&s->meta_st);
    if (ss != STORE_OK) {
        int e = s->meta_st.err;
        const char *what = s->meta_st.what ? s->meta_st.what : "store";
        store_abort(&s->meta_st);
        /* the file on disk is the old one or the new one: both hold the stored trajectory's entry */
        if (trajmeta_load(s->meta_st.path, &s->meta) != 0) memset(&s->meta, 0, sizeof s->meta);
        reply_error(out, LINK_E_IO, "metadata %s: %s; previous trajectory kept",
                    ss == STORE_E_IO ? what : store_status_str(ss), ss == STORE_E_IO ? strerror(e) : "");
        return -1;
    }
    s->meta = next;
    return 0;
}

static void send_msg(server *s, int cache)
{
    size_t n = link_msg_encode(&s->out, s->tx, sizeof s->tx);
    if (n == 0) { /* cannot happen with the messages built above; answer something decodable */
        s->out.type = LINK_T_ERROR;
        s->out.u.error.code = LINK_E_BAD_MSG;
        snprintf(s->out.u.error.text, sizeof s->out.u.error.text, "firmware could not encode its reply");
        n = link_msg_encode(&s->out, s->tx, sizeof s->tx);
    }
    if (cache) link_session_store_reply(&s->sess, s->tx, n);
    write_all(s, s->tx, n);
}

/* Validates and stores a complete upload (size bytes in the spare buffer, SHA-256 sha), then hands it
 * to the RT loop; the reply in *out. Runs in the commit worker, reporting its stage as it goes. */
static void commit_store(server *s, uint32_t size, const uint8_t sha[32], link_msg *out)
{
    size_t cap = 0;
    uint8_t *spare = fw_mailbox_traj_spare(s->mb, &cap);
    if (spare == NULL) {
        busy_reason(s, out);
        return;
    }
    job_stage(s, LINK_STAGE_VALIDATE);
    traj_header h;
    traj_status ts = traj_validate(spare, size, control_rate(s), &h);
    if (ts != TRAJ_OK) {
        reply_error(out, LINK_E_INVALID, "%s (control rate %u Hz)", traj_status_str(ts), (unsigned)control_rate(s));
        return;
    }
    traj_refusal why;
    const traj_limits *lim = fw_mailbox_limits(s->mb);
    if (lim == NULL) {
        reply_error(out, LINK_E_INVALID, "no trajectory limits configured");
        return;
    }
    if (traj_check_meaning(spare, lim, &why) != TRAJ_OK) {
        char msg[200];
        traj_refusal_str(&why, msg, sizeof msg);
        reply_error(out, LINK_E_INVALID, "%s", msg);
        return;
    }
    job_stage(s, LINK_STAGE_META);
    if (publish_meta(s, h.hash, out) != 0) return;
    job_stage(s, LINK_STAGE_WRITE);
    store_status ss = store_begin(&s->st, size);
    if (ss == STORE_OK) ss = store_write(&s->st, 0, spare, size);
    if (ss == STORE_OK) {
        job_stage(s, LINK_STAGE_SYNC);
        ss = store_flush(&s->st);
    }
    if (ss == STORE_OK) {
        job_stage(s, LINK_STAGE_VERIFY);
        uint8_t disk[32];
        if (hash_file(s->st.tmp, size, disk) != 0 || memcmp(disk, sha, 32) != 0) {
            store_abort(&s->st);
            reply_error(out, LINK_E_IO, "read-back of %s differs: storage faulty, previous kept", s->st.tmp);
            return;
        }
    }
    if (ss == STORE_OK) {
        job_stage(s, LINK_STAGE_PUBLISH);
        ss = store_publish(&s->st);
    }
    if (ss != STORE_OK) {
        int e = s->st.err;
        const char *what = s->st.what ? s->st.what : "store";
        store_abort(&s->st);
        reply_error(out, LINK_E_IO, "%s: %s; previous trajectory kept", ss == STORE_E_IO ? what : store_status_str(ss),
                    ss == STORE_E_IO ? strerror(e) : "");
        return;
    }
    job_stage(s, LINK_STAGE_TAKEOVER);
    int rc = fw_mailbox_traj_commit(s->mb, size);
    if (rc != TRAJ_OK) {
        reply_error(out, LINK_E_IO, "stored, but the control loop refused it (%s): restart the firmware",
                    rc < 0 ? "busy" : traj_status_str((traj_status)rc));
        return;
    }
    /* Reply once the RT loop took the image over (its status snapshot shows it), so that a STATUS
     * right after COMMITTED reads the new trajectory back. It takes an image over at its next idle
     * cycle: wait until it shows it, or is booting (not before the drives are up), or has published
     * TAKEOVER_SNAPSHOTS snapshots without it; counted in the loop's cycles, not in time. The wall
     * bound only guards against a dead loop (IN_PROGRESS is answered meanwhile). */
    struct fw_status now;
    const struct timespec ms = {0, 1000000L};
    fw_mailbox_status(s->mb, &now);
    uint64_t cycles = now.cycles;
    int snapshots = 0;
    for (int64_t t0 = now_ms(); now_ms() - t0 < TAKEOVER_GUARD_MS; nanosleep(&ms, NULL)) {
        fw_mailbox_status(s->mb, &now);
        if (now.has_traj && now.traj_id == traj_id(h.hash)) break;
        if (now.state == FW_STATE_BOOT) break;
        if (now.cycles != cycles && ++snapshots >= TAKEOVER_SNAPSHOTS) break;
        cycles = now.cycles;
    }
    out->type = LINK_T_COMMITTED;
    out->u.committed.id = traj_id(h.hash);
    out->u.committed.bytes = size;
    memcpy(out->u.committed.sha, sha, 32);
}

/* The commit worker's loop: one queued job at a time; returns once told to quit with nothing queued. */
static void *commit_worker(void *arg)
{
    server *s = arg;
    commit_job *j = &s->job;
    job_lock(j);
    for (;;) {
        while (j->state != JOB_QUEUED && !j->quit)
            (void)pthread_cond_wait(&j->wake, &j->lock);
        if (j->state != JOB_QUEUED) break;
        uint32_t size = j->size;
        uint8_t sha[32];
        memcpy(sha, j->sha, 32);
        job_unlock(j);
        memset(&s->job_out, 0, sizeof s->job_out); /* the link thread reads it only once the job is done */
        commit_store(s, size, sha, &s->job_out);
        job_lock(j);
        j->state = JOB_DONE;
    }
    job_unlock(j);
    return NULL;
}

/* UPLOAD_COMMIT: the checks of the transfer itself here; validation and storage go to the worker, and
 * the line is answered IN_PROGRESS until it is done (commit_collect sends the reply). */
static void do_commit(server *s)
{
    if (!s->up_active) {
        reply_error(&s->out, LINK_E_NO_UPLOAD, "commit without UPLOAD_BEGIN");
        return;
    }
    if (s->up_received != s->up_size) {
        reply_error(&s->out, LINK_E_INCOMPLETE, "%u of %u bytes received", (unsigned)s->up_received,
                    (unsigned)s->up_size);
        upload_drop(s);
        return;
    }
    uint8_t sha[32];
    traj_sha256_final(&s->up_hash, sha);
    uint32_t size = s->up_size;
    upload_drop(s);
    if (memcmp(sha, s->up_sha, 32) != 0 || memcmp(sha, s->in.u.commit.sha, 32) != 0) {
        reply_error(&s->out, LINK_E_HASH, "SHA-256 of the %u received bytes differs from the host's", (unsigned)size);
        return;
    }
    commit_job *j = &s->job;
    job_lock(j);
    j->size = size;
    memcpy(j->sha, sha, 32);
    j->seq = s->in.seq;
    j->start_ms = now_ms();
    j->stage = LINK_STAGE_QUEUED;
    j->state = JOB_QUEUED;
    (void)pthread_cond_signal(&j->wake);
    job_unlock(j);
    s->commit_pending = 1;
}

/* IN_PROGRESS for request seq: the commit or command being worked on and its stage. Never cached: a
 * retransmission asks again. */
static void reply_in_progress(server *s, uint16_t seq)
{
    commit_job *j = &s->job;
    memset(&s->out, 0, sizeof s->out);
    s->out.type = LINK_T_IN_PROGRESS;
    s->out.seq = seq;
    int64_t since = s->cmd_ms;
    if (s->cmd_pending) {
        s->out.u.in_progress.working_seq = s->cmd_req;
        s->out.u.in_progress.working_type = s->cmd_type;
        s->out.u.in_progress.stage = LINK_STAGE_COMMAND;
    } else {
        job_lock(j);
        s->out.u.in_progress.working_seq = j->seq;
        s->out.u.in_progress.stage = j->stage;
        since = j->start_ms;
        job_unlock(j);
        s->out.u.in_progress.working_type = LINK_T_UPLOAD_COMMIT;
    }
    int64_t elapsed = now_ms() - since;
    s->out.u.in_progress.elapsed_ms = elapsed < 0 ? 0 : elapsed > UINT32_MAX ? UINT32_MAX : (uint32_t)elapsed;
    send_msg(s, 0);
}

/* Once the worker is done: its reply goes out and is cached as the answer to the commit's seq (the
 * session advances only now), and the link thread has the storage and the mailbox back. */
static void commit_collect(server *s)
{
    commit_job *j = &s->job;
    job_lock(j);
    int done = j->state == JOB_DONE;
    uint16_t seq = j->seq;
    if (done) j->state = JOB_IDLE;
    job_unlock(j);
    if (!done) return;
    s->commit_pending = 0;
    s->out = s->job_out;
    s->out.seq = seq;
    send_msg(s, 1);
}

static const char *cmd_result_str(int32_t r)
{
    switch (r) {
    case FW_CMD_E_STATE:
        return "not allowed in the current state";
    case FW_CMD_E_NO_TRAJ:
        return "no valid trajectory stored: upload one";
    case FW_CMD_E_FAULTS:
        return "faults latched: check `host status`, then reset";
    case FW_CMD_E_START_POSE:
        return "measured gripper pose too far from the trajectory's first sample";
    case FW_CMD_E_VISION:
        return "no fresh vision data";
    default:
        return "unknown command result";
    }
}

/* START / STOP / RESET: posted to the RT loop; the reply (command_collect) once the loop took it, the
 * line answered IN_PROGRESS meanwhile: a loop that runs late (a busy machine, a slow simulator in
 * lockstep) is waited for, only a dead one is reported. */
static void do_command(server *s, enum fw_cmd cmd)
{
    if (cmd == FW_CMD_START && s->up_active) {
        reply_error(&s->out, LINK_E_STATE, "an upload is in progress: finish or abort it first");
        return;
    }
    uint32_t seq = fw_mailbox_post(s->mb, cmd);
    if (seq == 0) {
        reply_error(&s->out, LINK_E_STATE, "the command could not be posted to the control loop");
        return;
    }
    s->cmd_pending = 1;
    s->cmd_seq = seq;
    s->cmd_type = s->in.type;
    s->cmd_req = s->in.seq;
    s->cmd_ms = now_ms();
}

/* The command's reply once the RT loop took it (or is dead): sent and cached for its seq. */
static void command_collect(server *s)
{
    int32_t result = 0;
    int taken = fw_mailbox_wait(s->mb, s->cmd_seq, 0, &result) == 0;
    if (!taken && now_ms() - s->cmd_ms < CMD_GUARD_MS) return;
    memset(&s->out, 0, sizeof s->out);
    s->out.seq = s->cmd_req;
    s->cmd_pending = 0;
    if (!taken)
        reply_error(&s->out, LINK_E_STATE, "control loop took no command for %d s: is it running?",
                    CMD_GUARD_MS / 1000);
    else if (result != FW_CMD_OK)
        reply_error(&s->out, LINK_E_STATE, "%s", cmd_result_str(result));
    else
        s->out.type = LINK_T_OK;
    send_msg(s, 1);
}

static int log_size(const char *path, uint32_t *size)
{
    struct stat sb;
    if (stat(path, &sb) != 0) return -1;
    /* Compare in 64 bits: with a 32-bit off_t (ARM without large-file
     * support) (off_t)UINT32_MAX is -1 and every size would read as 4 GiB. */
    if (sb.st_size < 0) return -1;
    *size = (uint64_t)sb.st_size > UINT32_MAX ? UINT32_MAX : (uint32_t)sb.st_size;
    return 0;
}

static void do_log_info(server *s)
{
    uint32_t run = 0, size = 0;
    int complete = 0;
    if (fw_mailbox_log_info(s->mb, s->log_path, sizeof s->log_path, &run, &complete) != 0 ||
        log_size(s->log_path, &size) != 0) {
        s->log_path[0] = '\0';
        reply_error(&s->out, LINK_E_NO_LOG, "no telemetry log yet: fly a trajectory first");
        return;
    }
    s->log_run = run;
    s->out.type = LINK_T_LOG_INFO_REPLY;
    s->out.u.log_info.size = size;
    s->out.u.log_info.id = run;
    s->out.u.log_info.complete = complete ? 1 : 0;
}

static void do_log_read(server *s)
{
    const link_log_read *r = &s->in.u.log_read;
    if (s->log_path[0] == '\0') {
        reply_error(&s->out, LINK_E_NO_LOG, "LOG_INFO first");
        return;
    }
    int fd = open(s->log_path, O_RDONLY | O_CLOEXEC);
    if (fd < 0) {
        reply_error(&s->out, LINK_E_NO_LOG, "log %s: %s", s->log_path, strerror(errno));
        return;
    }
    ssize_t k = pread(fd, s->out.u.chunk.data, r->len, (off_t)r->offset);
    int e = errno;
    close(fd);
    if (k < 0) {
        reply_error(&s->out, LINK_E_IO, "read log: %s", strerror(e));
        return;
    }
    if (k == 0) {
        reply_error(&s->out, LINK_E_RANGE, "offset %u is past the end of the log", (unsigned)r->offset);
        return;
    }
    s->out.type = LINK_T_DATA;
    s->out.u.chunk.offset = r->offset;
    s->out.u.chunk.len = (uint16_t)k;
}

static void process(server *s)
{
    memset(&s->out, 0, sizeof s->out);
    s->out.seq = s->in.seq;
    switch (s->in.type) {
    case LINK_T_HELLO:
        do_hello(s);
        break;
    case LINK_T_GET_STATUS:
        do_status(s);
        break;
    case LINK_T_UPLOAD_BEGIN:
        do_begin(s);
        break;
    case LINK_T_UPLOAD_CHUNK:
        do_chunk(s);
        break;
    case LINK_T_UPLOAD_COMMIT:
        do_commit(s);
        break;
    case LINK_T_UPLOAD_ABORT:
        upload_drop(s);
        s->out.type = LINK_T_OK;
        break;
    case LINK_T_START:
        do_command(s, FW_CMD_START);
        break;
    case LINK_T_STOP:
        do_command(s, FW_CMD_STOP);
        break;
    case LINK_T_RESET:
        do_command(s, FW_CMD_RESET_FAULTS);
        break;
    case LINK_T_LOG_INFO:
        do_log_info(s);
        break;
    case LINK_T_LOG_READ:
        do_log_read(s);
        break;
    default:
        reply_error(&s->out, LINK_E_BAD_MSG, "request type 0x%02x not handled", (unsigned)s->in.type);
        break;
    }
}

static void on_frame(server *s)
{
    if (s->frame.type >= 0x80)
        return; /* a reply type: our own echo or line noise that passed the CRC; never answer it */
    if (link_msg_decode(&s->frame, &s->in) != 0) {
        memset(&s->out, 0, sizeof s->out);
        s->out.seq = s->frame.seq;
        reply_error(&s->out, LINK_E_BAD_MSG, "malformed %s (%u bytes): host and firmware protocol differ?",
                    link_type_name(s->frame.type), (unsigned)s->frame.len);
        send_msg(s, 0);
        return;
    }
    s->last_rx_ms = now_ms();
    if (job_pending(s)) { /* nothing is processed meanwhile; its reply follows */
        reply_in_progress(s, s->in.seq);
        return;
    }
    switch (link_session_classify(&s->sess, &s->in)) {
    case LINK_SEQ_NEW:
        process(s);
        if (job_pending(s))
            reply_in_progress(s, s->in.seq); /* at once: the host waits as long as the firmware says it works */
        else
            send_msg(s, 1);
        break;
    case LINK_SEQ_REPEAT:
        write_all(s, s->sess.reply, s->sess.reply_len);
        break;
    case LINK_SEQ_GAP:
        memset(&s->out, 0, sizeof s->out);
        s->out.type = LINK_T_RESYNC;
        s->out.seq = (uint16_t)(s->sess.expected - 1);
        s->out.u.resync.expected = s->sess.expected;
        send_msg(s, 0);
        break;
    case LINK_SEQ_REFUSED:
        upload_drop(s);
        memset(&s->out, 0, sizeof s->out);
        s->out.seq = s->in.seq;
        reply_error(&s->out, LINK_E_VERSION, "firmware speaks link protocol %d, host sent %u", LINK_PROTO_VERSION,
                    (unsigned)s->in.u.hello.version);
        send_msg(s, 0);
        break;
    default:
        memset(&s->out, 0, sizeof s->out);
        s->out.seq = s->in.seq;
        reply_error(&s->out, LINK_E_NO_SESSION, "send HELLO first (firmware restarted?)");
        send_msg(s, 0);
        break;
    }
}

/* The commit worker, started once with the server (no thread is created later). 0, or -1 (reported). */
static int worker_start(server *s, pthread_t *t)
{
    int e = pthread_mutex_init(&s->job.lock, NULL);
    if (e == 0 && (e = pthread_cond_init(&s->job.wake, NULL)) != 0) (void)pthread_mutex_destroy(&s->job.lock);
    if (e == 0 && (e = pthread_create(t, NULL, commit_worker, s)) != 0) {
        (void)pthread_cond_destroy(&s->job.wake);
        (void)pthread_mutex_destroy(&s->job.lock);
    }
    if (e != 0) fprintf(stderr, "link: commit worker: %s\n", strerror(e));
    return e == 0 ? 0 : -1;
}

static void worker_stop(server *s, pthread_t t)
{
    job_lock(&s->job);
    s->job.quit = 1;
    (void)pthread_cond_signal(&s->job.wake);
    job_unlock(&s->job);
    int e = pthread_join(t, NULL);
    if (e != 0) fprintf(stderr, "link: commit worker join: %s\n", strerror(e));
    (void)pthread_cond_destroy(&s->job.wake);
    (void)pthread_mutex_destroy(&s->job.lock);
}

int link_server_run(const char *serial_device, struct fw_mailbox *mb, const char *traj_path)
{
    server s;
    memset(&s, 0, sizeof s);
    s.mb = mb;
    link_session_init(&s.sess);
    link_decoder_init(&s.dec);
    store_status ss = store_init(&s.st, traj_path, TRAJ_MAX_BYTES);
    if (ss != STORE_OK) {
        fprintf(stderr, "link: storage %s: %s%s%s\n", traj_path, store_status_str(ss), ss == STORE_E_IO ? ": " : "",
                ss == STORE_E_IO ? strerror(s.st.err) : "");
        return -1;
    }
    char meta_path[STORE_PATH_MAX];
    ss = trajmeta_path(traj_path, meta_path, sizeof meta_path) != 0
             ? STORE_E_PATH
             : store_init(&s.meta_st, meta_path, TRAJMETA_FILE_BYTES);
    if (ss != STORE_OK) {
        fprintf(stderr, "link: storage %s.meta: %s\n", traj_path, store_status_str(ss));
        return -1;
    }
    (void)trajmeta_load(meta_path, &s.meta); /* missing or damaged: no provenance known */
    s.fd = fw_seam_serial_open(serial_device, 0);
    if (s.fd < 0) return -1;
    pthread_t worker;
    if (worker_start(&s, &worker) != 0) {
        close(s.fd);
        return -1;
    }
    fprintf(stderr, "link: serving %s\n", serial_device); /* stored trajectory checked, line open */
    uint8_t rx[RX_BUF];
    const struct timespec backoff = {0, POLL_MS * 1000000L};
    while (!fw_mailbox_exit_requested(mb)) {
        if (s.commit_pending) commit_collect(&s);
        if (s.cmd_pending) command_collect(&s);
        if (s.fd < 0) { /* hung up: try the device again every POLL_MS (USB re-plugged, gadget reconnected) */
            nanosleep(&backoff, NULL);
            s.fd = fw_seam_serial_open(serial_device, 1);
            if (s.fd >= 0) link_decoder_init(&s.dec); /* a frame cut by the hang-up is not continued */
            continue;
        }
        long k = fw_seam_serial_read(s.fd, rx, sizeof rx, job_pending(&s) ? JOB_POLL_MS : POLL_MS);
        if (s.up_active && now_ms() - s.last_rx_ms > UPLOAD_IDLE_MS)
            upload_drop(&s); /* host vanished mid-upload: the stored trajectory was never touched */
        if (k == FW_SERIAL_HANGUP) {
            fprintf(stderr, "link: %s hung up; reopening it every %d ms\n", serial_device, POLL_MS);
            close(s.fd);
            s.fd = -1;
            continue;
        }
        size_t off = 0;
        while (off < (size_t)k) {
            size_t used = 0;
            int st = link_decoder_feed(&s.dec, rx + off, (size_t)k - off, &used, &s.frame);
            off += used;
            if (st == LINK_DEC_FRAME) on_frame(&s);
        }
    }
    worker_stop(&s, worker); /* a commit under way is finished first: the storage is never left half done */
    if (s.up_active) upload_drop(&s);
    if (s.fd >= 0) close(s.fd);
    return 0;
}
