/* telemetry.c - SPSC telemetry ring (acquire/release atomics) and CSV formatting of run logs. */
#include "telemetry.h"

#include "trajmeta.h"

#include <dirent.h>
#include <errno.h>
#include <fcntl.h>
#include <stddef.h>
#include <stdio.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

void fw_tlm_init(struct fw_tlm_ring *r)
{
    atomic_init(&r->head, 0u);
    atomic_init(&r->tail, 0u);
    atomic_init(&r->dropped, 0u);
}

int fw_tlm_push(struct fw_tlm_ring *r, const struct fw_telemetry *rec, uint32_t flags)
{
    unsigned h = atomic_load_explicit(&r->head, memory_order_relaxed);
    unsigned t = atomic_load_explicit(&r->tail, memory_order_acquire);
    if (h - t >= FW_TLM_RING) {
        atomic_fetch_add_explicit(&r->dropped, 1u, memory_order_relaxed);
        return -1;
    }
    struct fw_tlm_entry *e = &r->e[h & (FW_TLM_RING - 1)];
    e->flags = flags;
    e->rec = *rec;
    atomic_store_explicit(&r->head, h + 1u, memory_order_release);
    return 0;
}

int fw_tlm_pop(struct fw_tlm_ring *r, struct fw_tlm_entry *out)
{
    unsigned t = atomic_load_explicit(&r->tail, memory_order_relaxed);
    unsigned h = atomic_load_explicit(&r->head, memory_order_acquire);
    if (t == h) return 0;
    *out = r->e[t & (FW_TLM_RING - 1)];
    atomic_store_explicit(&r->tail, t + 1u, memory_order_release);
    return 1;
}

int fw_tlm_format_header(char *buf, size_t cap)
{
    int n = snprintf(buf, cap,
                     "cycle,t,run_id,state,sample,x_ref,y_ref,psi_ref,x_g,y_g,psi_g,vision_age_ms,"
                     "x_ch,y_ch,psi_ch,theta1,theta2,theta3,dtheta1,dtheta2,dtheta3,"
                     "theta1_set,theta2_set,theta3_set,dtheta1_cmd,dtheta2_cmd,dtheta3_cmd,"
                     "tau1,tau2,tau3,cond_jd,faults,overruns\n");
    return n < 0 || (size_t)n >= cap ? -1 : n;
}

int fw_tlm_format_record(char *buf, size_t cap, const struct fw_telemetry *t)
{
    int n = snprintf(buf, cap,
                     "%llu,%.6f,%u,%u,%u,%.7g,%.7g,%.7g,%.7g,%.7g,%.7g,%u,%.7g,%.7g,%.7g,%.7g,%.7g,%.7g,%.6g,%.6g,%.6g,"
                     "%.7g,%.7g,%.7g,%.6g,%.6g,%.6g,%.5g,%.5g,%.5g,%.5g,0x%04x,%llu\n",
                     (unsigned long long)t->cycle, t->t_s, t->run_id, t->state, t->sample_index, t->ref[0], t->ref[1],
                     t->ref[2], t->pose[0], t->pose[1], t->pose[2], t->vision_age_ms, t->chaser[0], t->chaser[1],
                     t->chaser[2], t->theta[0], t->theta[1], t->theta[2], t->dtheta[0], t->dtheta[1], t->dtheta[2],
                     t->theta_set[0], t->theta_set[1], t->theta_set[2], t->dtheta_cmd[0], t->dtheta_cmd[1],
                     t->dtheta_cmd[2], t->torque_Nm[0], t->torque_Nm[1], t->torque_Nm[2], t->cond_jd, t->faults,
                     (unsigned long long)t->overruns);
    return n < 0 || (size_t)n >= cap ? -1 : n;
}

void fw_tlm_writer_init(struct fw_tlm_writer *w, struct fw_tlm_ring *ring, struct fw_mailbox *mb, const char *dir)
{
    memset(w, 0, offsetof(struct fw_tlm_writer, buf));
    w->ring = ring;
    w->mb = mb;
    w->dir = dir;
    w->fd = -1;
    atomic_init(&w->quit, 0);
}

/* Write the buffered lines; on an error the run's log is abandoned (perror'd). */
static void writer_flush(struct fw_tlm_writer *w)
{
    size_t off = 0;
    while (w->fd >= 0 && off < w->used) {
        ssize_t r = write(w->fd, w->buf + off, w->used - off);
        if (r < 0 && errno == EINTR) continue;
        if (r <= 0) {
            perror("ovf-fw: telemetry write");
            w->failed = 1;
            (void)close(w->fd);
            w->fd = -1;
            break;
        }
        off += (size_t)r;
    }
    w->used = 0;
}

static void writer_append(struct fw_tlm_writer *w, const struct fw_telemetry *t, int header)
{
    if (w->fd < 0) return;
    for (int attempt = 0; attempt < 2; attempt++) {
        char *p = w->buf + w->used;
        size_t cap = sizeof w->buf - w->used;
        int n = header ? fw_tlm_format_header(p, cap) : fw_tlm_format_record(p, cap, t);
        if (n >= 0) {
            w->used += (size_t)n;
            return;
        }
        writer_flush(w);
    }
}

void fw_tlm_writer_set_meta(struct fw_tlm_writer *w, const char *meta_path)
{
    w->meta_path = meta_path;
}

/* The provenance lines after the column line: the flown trajectory (the loop's snapshot at the
 * run's start: replacing it is refused while it runs) and its entry in the provenance file. */
static void writer_append_meta(struct fw_tlm_writer *w)
{
    if (w->fd < 0 || w->mb == NULL) return;
    struct fw_status st;
    fw_mailbox_status(w->mb, &st);
    traj_meta_set set;
    const traj_meta *m = NULL;
    if (w->meta_path != NULL && trajmeta_load(w->meta_path, &set) == 0) m = trajmeta_find(&set, st.traj_sha);
    for (int attempt = 0; attempt < 2; attempt++) {
        int n = trajmeta_format_log(st.traj_sha, m, w->buf + w->used, sizeof w->buf - w->used);
        if (n >= 0) {
            w->used += (size_t)n;
            return;
        }
        writer_flush(w);
    }
}

static void writer_close(struct fw_tlm_writer *w)
{
    if (w->fd < 0) return;
    writer_flush(w);
    if (w->fd >= 0 && fsync(w->fd) != 0) {
        perror("ovf-fw: telemetry fsync");
        w->failed = 1;
    }
    if (w->fd >= 0 && close(w->fd) != 0) {
        perror("ovf-fw: telemetry close");
        w->failed = 1;
    }
    w->fd = -1;
    if (w->mb) fw_mailbox_set_log(w->mb, w->path, w->run, 1);
}

int fw_tlm_writer_drain(struct fw_tlm_writer *w)
{
    struct fw_tlm_entry e;
    int n = 0;
    while (fw_tlm_pop(w->ring, &e)) {
        n++;
        if (e.flags & FW_TLM_START) {
            writer_close(w);
            w->run = e.rec.run_id;
            (void)snprintf(w->path, sizeof w->path, "%s/run-%06u.csv", w->dir, w->run);
            w->fd = open(w->path, O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0644); /* never over an older log */
            if (w->fd < 0) {
                fprintf(stderr, "ovf-fw: telemetry %s: %s\n", w->path, strerror(errno));
                w->failed = 1;
            }
            w->used = 0;
            writer_append(w, NULL, 1);
            writer_append_meta(w);
            if (w->mb) fw_mailbox_set_log(w->mb, w->path, w->run, 0);
        }
        if (e.rec.run_id == w->run) writer_append(w, &e.rec, 0);
        if (e.flags & FW_TLM_END) writer_close(w);
    }
    writer_flush(w);
    return n;
}

uint32_t fw_tlm_last_run(const char *dir)
{
    DIR *d = opendir(dir);
    if (!d) return 0;
    uint32_t last = 0;
    const struct dirent *e;
    while ((e = readdir(d)) != NULL) {
        unsigned run;
        char tail[8];
        /* exactly run-<6 digits>.csv, as the writer names them */
        if (strlen(e->d_name) == 14 && sscanf(e->d_name, "run-%6u.%3s", &run, tail) == 2 && !strcmp(tail, "csv") &&
            run > last)
            last = run;
    }
    (void)closedir(d);
    return last;
}

void *fw_tlm_writer_main(void *arg)
{
    struct fw_tlm_writer *w = arg;
    const struct timespec pause = {0, 20000000L};
    for (;;) {
        int quit = atomic_load(&w->quit);
        if (fw_tlm_writer_drain(w) == 0) {
            if (quit) break;
            (void)nanosleep(&pause, NULL);
        }
    }
    writer_close(w);
    return NULL;
}
