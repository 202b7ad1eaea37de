/* test_store_crash.c - crash consistency of firmware/store.c beyond SIGKILL: every crash state POSIX permits. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "ctest.h"
#include "store.h"

CTEST_STATE;

/*
 * Method (after ALICE, Pillai et al., OSDI 2014): record the store's
 * durability-relevant calls through its seam while it really replaces a
 * file, then, for a crash after every prefix of that sequence, enumerate
 * what the disk may hold under POSIX: file data written since the file's
 * last fsync may be lost in any subset (lost, partly kept, reordered);
 * directory operations (create, unlink, rename) since the folder's last
 * fsync persist only as a prefix (metadata is journaled in order, but a
 * rename is not durable before fsync of the folder). Every state must name
 * exactly one complete version at the path, and once store_publish returned
 * (after fsync of the folder) only the new one.
 */

enum { SIZE = 3000, CHUNK = 250, MAX_OPS = 32 };

struct trace {
    int n;
    store_op op[MAX_OPS];
    uint32_t off[MAX_OPS];
    size_t len[MAX_OPS];
};

static void rec(void *ctx, store_op op, uint32_t off, size_t len)
{
    struct trace *t = ctx;
    if (t->n < MAX_OPS) {
        t->op[t->n] = op;
        t->off[t->n] = off;
        t->len[t->n] = len;
        t->n++;
    }
}

static uint8_t old_v[SIZE], new_v[SIZE];

/* One crash state: dir ops applied = the first `dirs` pending ones, writes kept = mask. 1 if old, 2 if new, 0 bad. */
static int state(const struct trace *t, int k, int dirs, unsigned mask, int *pending_dirs, int *pending_writes)
{
    /* durable: everything before the last fsync of its kind within the prefix */
    int last_dir_sync = -1, last_tmp_sync = -1;
    for (int i = 0; i < k; i++) {
        if (t->op[i] == STORE_OP_FSYNC_DIR) last_dir_sync = i;
        if (t->op[i] == STORE_OP_FSYNC_TMP) last_tmp_sync = i;
    }
    int path_is_new = 0, tmp_exists = 0; /* names: path -> old (0) or new (1) inode; tmp -> new inode */
    int nd = 0, nw = 0;
    static uint8_t content[SIZE];
    size_t length = 0;
    memset(content, 0, sizeof content);
    for (int i = 0; i < k; i++) {
        store_op op = t->op[i];
        int is_dir = op == STORE_OP_UNLINK_TMP || op == STORE_OP_CREATE_TMP || op == STORE_OP_RENAME;
        if (is_dir) {
            int durable = i < last_dir_sync;
            if (!durable && nd++ >= dirs) continue; /* this and later pending dir ops lost */
            if (op == STORE_OP_UNLINK_TMP) tmp_exists = 0;
            if (op == STORE_OP_CREATE_TMP) tmp_exists = 1;
            if (op == STORE_OP_RENAME && tmp_exists) {
                path_is_new = 1;
                tmp_exists = 0;
            }
        } else if (op == STORE_OP_WRITE) {
            int durable = i < last_tmp_sync;
            if (!durable && !(mask >> nw++ & 1u)) continue; /* this write lost */
            memcpy(content + t->off[i], new_v + t->off[i], t->len[i]);
            if (t->off[i] + t->len[i] > length) length = t->off[i] + t->len[i];
        }
    }
    *pending_dirs = nd;
    *pending_writes = nw;
    if (!path_is_new) return 1; /* the old file, durable from the start */
    return length == SIZE && memcmp(content, new_v, SIZE) == 0 ? 2 : 0;
}

/* Enumerate every crash state of the trace; returns the number of bad ones, counts states in *states. */
static int check_trace(const struct trace *t, long *states, int *new_after_publish_ok)
{
    int bad = 0;
    *new_after_publish_ok = 1;
    int publish_done = -1;
    for (int i = 0; i < t->n; i++)
        if (t->op[i] == STORE_OP_FSYNC_DIR) publish_done = i;
    for (int k = 0; k <= t->n; k++) {
        int pd, pw;
        (void)state(t, k, 0, 0, &pd, &pw);
        for (int d = 0; d <= pd; d++)
            for (unsigned m = 0; m < (1u << pw); m++) {
                int dd, ww;
                int v = state(t, k, d, m, &dd, &ww);
                (*states)++;
                if (v == 0) bad++;
                if (publish_done >= 0 && k > publish_done && v != 2) *new_after_publish_ok = 0;
            }
    }
    return bad;
}

int main(void)
{
    char dir[] = "/tmp/ovf-store-crash-XXXXXX";
    CHECK(mkdtemp(dir) != NULL);
    char path[128];
    snprintf(path, sizeof path, "%s/trajectory.bin", dir);
    for (int i = 0; i < SIZE; i++) {
        old_v[i] = (uint8_t)(i * 7 + 1);
        new_v[i] = (uint8_t)(i * 13 + 5);
    }
    FILE *f = fopen(path, "wb");
    CHECK(f && fwrite(old_v, 1, SIZE, f) == SIZE && fclose(f) == 0);

    /* the real store replacing the file, recorded */
    store s;
    struct trace t = {0};
    CHECK(store_init(&s, path, SIZE) == STORE_OK);
    s.trace = rec;
    s.trace_ctx = &t;
    CHECK(store_begin(&s, SIZE) == STORE_OK);
    for (uint32_t off = 0; off < SIZE; off += CHUNK)
        CHECK(store_write(&s, off, new_v + off, CHUNK) == STORE_OK);
    CHECK(store_flush(&s) == STORE_OK);
    CHECK(store_publish(&s) == STORE_OK);
    CHECK(t.n == 2 + SIZE / CHUNK + 3);
    long states = 0;
    int after_ok = 0;
    int bad = check_trace(&t, &states, &after_ok);
    CHECK(bad == 0 && after_ok);
    printf(
        "store crash states: %d calls recorded, %ld crash states enumerated, %d without exactly one complete version\n",
        t.n, states, bad);

    /* the checker can fail: without the candidate's fsync, a state has the rename but not the data */
    struct trace m = {0};
    for (int i = 0; i < t.n; i++)
        if (t.op[i] != STORE_OP_FSYNC_TMP) rec(&m, t.op[i], t.off[i], t.len[i]);
    long states2 = 0;
    CHECK(check_trace(&m, &states2, &after_ok) > 0);
    unlink(path);
    rmdir(dir);
    return CTEST_END("test_store_crash");
}
