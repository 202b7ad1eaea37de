/* test_fw_mailbox.c - RT/link mailbox (commands, trylock snapshot, trajectory double buffer) and the telemetry ring. */
#include <errno.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "ctest.h"
#include "mailbox.h"
#include "telemetry.h"

CTEST_STATE;

struct rt_args {
    struct fw_mailbox *mb;
    int cycles;
    int published;
    uint32_t done;
};

/* A fake RT loop: acknowledges commands and publishes every cycle (trylock). */
static void *rt_main(void *arg)
{
    struct rt_args *a = arg;
    struct fw_status st;
    memset(&st, 0, sizeof st);
    const struct timespec t = {0, 200000};
    for (int k = 0; k < a->cycles; k++) {
        uint32_t seq;
        enum fw_cmd c = fw_mailbox_rt_take_command(a->mb, a->done, &seq);
        if (c != FW_CMD_NONE) {
            a->done = seq;
            st.cmd_seq_done = seq;
            st.cmd_result = (int32_t)c * 10;
        }
        st.cycles = (uint64_t)k;
        a->published += fw_mailbox_rt_publish(a->mb, &st);
        (void)nanosleep(&t, NULL);
    }
    return NULL;
}

static uint8_t *image(uint32_t rate, uint32_t n, double x0, size_t *len)
{
    double *s = calloc((size_t)n * TRAJ_COLUMNS, sizeof(double));
    uint8_t *img = malloc(traj_image_size(n));
    for (uint32_t i = 0; i < n; i++) {
        s[i * TRAJ_COLUMNS] = (double)i / rate;
        s[i * TRAJ_COLUMNS + 1] = x0;
    }
    if (traj_encode(rate, n, s, img, traj_image_size(n), len) != TRAJ_OK) *len = 0;
    free(s);
    return img;
}

int main(void)
{
    static struct fw_mailbox mb;
    CHECK(fw_mailbox_init(&mb, 500) == 0);
    struct fw_status st;
    fw_mailbox_status(&mb, &st);
    CHECK(strcmp(st.version, FW_VERSION) == 0 && st.rate_hz == 500);

    /* commands round trip through a concurrently running RT thread */
    struct rt_args a = {&mb, 3000, 0, 0};
    pthread_t th;
    CHECK(pthread_create(&th, NULL, rt_main, &a) == 0);
    for (int k = 0; k < 20; k++) {
        enum fw_cmd c = (enum fw_cmd)(1 + k % 3);
        uint32_t seq = fw_mailbox_post(&mb, c);
        int32_t res = -1;
        CHECK(fw_mailbox_wait(&mb, seq, 1000, &res) == 0);
        CHECK(res == (int32_t)c * 10);
        fw_mailbox_status(&mb, &st); /* contends with the RT side's trylock */
    }
    CHECK(pthread_join(th, NULL) == 0);
    CHECK(a.published > 2000); /* trylock rarely skips */
    /* no RT loop any more: waiting times out */
    uint32_t seq = fw_mailbox_post(&mb, FW_CMD_STOP);
    errno = 0;
    CHECK(fw_mailbox_wait(&mb, seq, 5, NULL) == -1 && errno == ETIMEDOUT);
    uint32_t s2;
    CHECK(fw_mailbox_rt_take_command(&mb, a.done, &s2) == FW_CMD_STOP && s2 == seq);
    CHECK(fw_mailbox_rt_take_command(&mb, seq, &s2) == FW_CMD_NONE);

    /* trajectory double buffer */
    size_t len_a, len_b, len;
    int replaced;
    uint8_t *ia = image(500, 100, 1.0, &len_a), *ib = image(500, 200, 2.0, &len_b), *ic = image(250, 50, 3.0, &len);
    fw_mailbox_rt_set_state(&mb, FW_STATE_IDLE);
    CHECK(fw_mailbox_rt_traj(&mb, 1, &len, &replaced) == NULL && !replaced);
    size_t cap = 0;
    uint8_t *spare = fw_mailbox_traj_spare(&mb, &cap);
    CHECK(spare != NULL && cap == TRAJ_MAX_BYTES);
    memcpy(spare, ic, traj_image_size(50));
    CHECK(fw_mailbox_traj_commit(&mb, traj_image_size(50)) == TRAJ_E_RATE); /* validated again */
    memcpy(spare, ia, len_a);
    CHECK(fw_mailbox_traj_commit(&mb, len_a) == TRAJ_OK);
    CHECK(fw_mailbox_traj_spare(&mb, &cap) == NULL && errno == EBUSY); /* until the RT loop took it */
    CHECK(fw_mailbox_may_replace(&mb) == 0);
    const uint8_t *cur = fw_mailbox_rt_traj(&mb, 0, &len, &replaced); /* not idle: no swap */
    CHECK(cur == NULL && !replaced);
    cur = fw_mailbox_rt_traj(&mb, 1, &len, &replaced);
    CHECK(cur != NULL && replaced && len == len_a && traj_value(cur, 0, TRAJ_COL_X) == 1.0);
    /* while executing, no replacement at all */
    fw_mailbox_rt_set_state(&mb, FW_STATE_RUNNING);
    CHECK(fw_mailbox_traj_spare(&mb, &cap) == NULL && errno == EBUSY);
    CHECK(fw_mailbox_traj_commit(&mb, len_a) == -1 && errno == EBUSY);
    fw_mailbox_rt_set_state(&mb, FW_STATE_FAULT);
    spare = fw_mailbox_traj_spare(&mb, &cap);
    CHECK(spare != NULL && spare != cur); /* never the buffer the RT loop uses */
    memcpy(spare, ib, len_b);
    CHECK(fw_mailbox_traj_commit(&mb, len_b) == TRAJ_OK);
    CHECK(traj_value(cur, 0, TRAJ_COL_X) == 1.0); /* the executing image is untouched */
    cur = fw_mailbox_rt_traj(&mb, 1, &len, &replaced);
    CHECK(replaced && len == len_b && traj_value(cur, 0, TRAJ_COL_X) == 2.0);
    CHECK(fw_mailbox_may_replace(&mb) == 1);

    /* log info */
    char path[64];
    uint32_t run;
    int complete;
    CHECK(fw_mailbox_log_info(&mb, path, sizeof path, &run, &complete) == -1 && errno == ENOENT);
    fw_mailbox_set_log(&mb, "/var/lib/ovf-fw/runs/run-000007.csv", 7, 1);
    CHECK(fw_mailbox_log_info(&mb, path, sizeof path, &run, &complete) == 0);
    CHECK(strcmp(path, "/var/lib/ovf-fw/runs/run-000007.csv") == 0 && run == 7 && complete == 1);
    CHECK(fw_mailbox_exit_requested(&mb) == 0);
    fw_mailbox_request_exit(&mb);
    CHECK(fw_mailbox_exit_requested(&mb) == 1);
    free(ia);
    free(ib);
    free(ic);
    fw_mailbox_destroy(&mb);

    /* telemetry ring: FIFO order, full -> dropped (never blocks), CSV line */
    static struct fw_tlm_ring r;
    fw_tlm_init(&r);
    struct fw_telemetry t;
    memset(&t, 0, sizeof t);
    for (int k = 0; k < FW_TLM_RING + 5; k++) {
        t.cycle = (uint64_t)k;
        int rc = fw_tlm_push(&r, &t, k == 0 ? FW_TLM_START : 0);
        CHECK(rc == (k < FW_TLM_RING ? 0 : -1));
    }
    CHECK(atomic_load(&r.dropped) == 5);
    struct fw_tlm_entry e;
    int n = 0, order = 1;
    while (fw_tlm_pop(&r, &e)) {
        order &= e.rec.cycle == (uint64_t)n;
        n++;
    }
    CHECK(n == FW_TLM_RING && order);
    char line[1024];
    t.cycle = 42;
    t.ref[0] = 1.25;
    t.faults = 0x10;
    int hl = fw_tlm_format_header(line, sizeof line);
    CHECK(hl > 0 && fw_tlm_format_record(line + hl, sizeof line - (size_t)hl, &t) > 0);
    CHECK(fw_tlm_format_record(line, 20, &t) == -1); /* too small: refused, not truncated silently */
    CHECK(fw_tlm_format_header(line, sizeof line) == hl &&
          fw_tlm_format_record(line + hl, sizeof line - (size_t)hl, &t) > 0);
    CHECK(strncmp(line, "cycle,t,run_id,state,sample,x_ref", 33) == 0);
    char *rec = strchr(line, '\n') + 1;
    CHECK(strncmp(rec, "42,0.000000,0,0,0,1.25,", 23) == 0);
    int commas_h = 0, commas_r = 0;
    for (char *p = line; p < rec; p++)
        commas_h += *p == ',';
    for (char *p = rec; *p; p++)
        commas_r += *p == ',';
    CHECK(commas_h == 32 && commas_r == 32);
    CHECK(strstr(rec, ",0x0010,") != NULL);
    return CTEST_END("test_fw_mailbox");
}
