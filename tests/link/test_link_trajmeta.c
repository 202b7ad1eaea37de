/* test_link_trajmeta.c - the stored trajectory's provenance: file format, crash combinations, run-log header. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "../../firmware/store.h"
#include "../../firmware/telemetry.h"
#include "../../firmware/trajmeta.h"
#include "ctest.h"

CTEST_STATE;

static traj_meta entry(int id)
{
    traj_meta m;
    memset(&m, 0, sizeof m);
    memset(m.traj_sha, 0x10 + id, 32);
    snprintf(m.scenario, sizeof m.scenario, "scenario %d", id);
    memset(m.scenario_sha, 0xA0 + id, 32);
    snprintf(m.planner, sizeof m.planner, "ovf-host 0.%d", id);
    return m;
}

static void test_format(void)
{
    traj_meta_set s = {2, {entry(1), entry(2)}}, t;
    uint8_t buf[TRAJMETA_FILE_BYTES];
    trajmeta_encode(&s, buf);
    CHECK(trajmeta_decode(buf, sizeof buf, &t) == 0 && t.count == 2 && memcmp(&t.e[1], &s.e[1], sizeof t.e[1]) == 0);
    CHECK(trajmeta_decode(buf, sizeof buf - 1, &t) != 0 && t.count == 0); /* torn */
    int caught = 0;
    for (size_t bit = 0; bit < 8 * sizeof buf; bit++) { /* every single-bit flip */
        buf[bit / 8] ^= (uint8_t)(1u << bit % 8);
        caught += trajmeta_decode(buf, sizeof buf, &t) != 0;
        buf[bit / 8] ^= (uint8_t)(1u << bit % 8);
    }
    CHECK(caught == 8 * (int)sizeof buf);
    traj_meta bad = entry(3);
    bad.scenario[2] = '\n'; /* would end a log header line */
    CHECK(!trajmeta_valid(&bad));
    traj_meta_set sb = {1, {bad}};
    trajmeta_encode(&sb, buf); /* intact, but not what the firmware accepts */
    CHECK(trajmeta_decode(buf, sizeof buf, &t) != 0);
    CHECK(trajmeta_find(&s, entry(2).traj_sha) == &s.e[1] && trajmeta_find(&s, entry(3).traj_sha) == NULL);
}

/*
 * Every order in which uploads can be cut: an upload publishes the metadata file, then the
 * trajectory (each atomically: test_store_crash.c), so a crash leaves it at phase 0 (nothing),
 * 1 (metadata only) or 2 (both). After every sequence of up to 6 uploads, each cut at any phase,
 * the trajectory on disk must have exactly its own entry in the metadata file on disk.
 */
static void test_crash_combinations(void)
{
    enum { STEPS = 6 };
    int sequences = 0, bad = 0;
    int total = 1;
    for (int i = 0; i < STEPS; i++)
        total *= 3;
    for (int code = 0; code < total; code++) {
        traj_meta_set file;
        memset(&file, 0, sizeof file);
        file.e[0] = entry(0);
        file.count = 1;
        int disk = 0; /* id of the trajectory on disk */
        for (int step = 0, c = code; step < STEPS; step++, c /= 3) {
            int phase = c % 3, id = step + 1;
            traj_meta fresh = entry(id);
            traj_meta_set next;
            traj_meta d = entry(disk);
            trajmeta_next(&file, d.traj_sha, &fresh, &next);
            if (phase >= 1) file = next;
            if (phase >= 2) disk = id;
            d = entry(disk);
            const traj_meta *m = trajmeta_find(&file, d.traj_sha);
            bad += m == NULL || memcmp(m, &d, sizeof d) != 0;
        }
        sequences++;
    }
    CHECK(sequences == total && bad == 0);
    /* the rule must be "keep the disk's entry", not "keep the newest": that one fails here */
    traj_meta_set file = {2, {entry(2), entry(1)}}, next; /* upload 2 was cut after its metadata */
    traj_meta d1 = entry(1), f3 = entry(3);
    trajmeta_next(&file, d1.traj_sha, &f3, &next);
    CHECK(next.count == 2 && trajmeta_find(&next, d1.traj_sha) != NULL);
}

static void test_files(const char *dir)
{
    char traj[256], meta[300];
    snprintf(traj, sizeof traj, "%s/traj.bin", dir);
    CHECK(trajmeta_path(traj, meta, sizeof meta) == 0 && strstr(meta, "traj.bin.meta") != NULL);
    char small[8];
    CHECK(trajmeta_path(traj, small, sizeof small) != 0);
    traj_meta_set s = {1, {entry(4)}}, t;
    CHECK(trajmeta_load(meta, &t) != 0 && t.count == 0); /* none yet */
    uint8_t buf[TRAJMETA_FILE_BYTES];
    trajmeta_encode(&s, buf);
    store st;
    CHECK(store_init(&st, meta, TRAJMETA_FILE_BYTES) == STORE_OK);
    CHECK(store_begin(&st, sizeof buf) == STORE_OK && store_write(&st, 0, buf, sizeof buf) == STORE_OK);
    CHECK(store_flush(&st) == STORE_OK && store_publish(&st) == STORE_OK);
    CHECK(trajmeta_load(meta, &t) == 0 && t.count == 1 && memcmp(&t.e[0], &s.e[0], sizeof t.e[0]) == 0);
}

static void test_log_header(const char *dir)
{
    char buf[1024], hex[65];
    traj_meta m = entry(5);
    traj_hash_hex(m.traj_sha, hex);
    int n = trajmeta_format_log(m.traj_sha, &m, buf, sizeof buf);
    char want[1024];
    char sc_hex[65];
    traj_hash_hex(m.scenario_sha, sc_hex);
    snprintf(want, sizeof want, "# traj_sha: %s\n# scenario: scenario 5\n# scenario_sha: %s\n# planner: ovf-host 0.5\n",
             hex, sc_hex);
    CHECK(n == (int)strlen(want) && strcmp(buf, want) == 0);
    n = trajmeta_format_log(m.traj_sha, NULL, buf, sizeof buf);
    snprintf(want, sizeof want, "# traj_sha: %s\n# scenario: \n# scenario_sha: \n# planner: \n", hex);
    CHECK(n == (int)strlen(want) && strcmp(buf, want) == 0);
    CHECK(trajmeta_format_log(m.traj_sha, &m, buf, 40) == -1);

    /* the daemon's run-log writer: the column line, then the flown trajectory's provenance */
    static struct fw_mailbox mb;
    static struct fw_tlm_ring ring;
    static struct fw_tlm_writer w;
    CHECK(fw_mailbox_init(&mb, 500) == 0);
    struct fw_status st;
    memset(&st, 0, sizeof st);
    st.has_traj = 1;
    memcpy(st.traj_sha, m.traj_sha, 32);
    CHECK(fw_mailbox_rt_publish(&mb, &st) == 1);
    char traj[256], meta[300];
    snprintf(traj, sizeof traj, "%s/traj.bin", dir);
    CHECK(trajmeta_path(traj, meta, sizeof meta) == 0);
    traj_meta_set s = {2, {entry(6), m}};
    uint8_t file[TRAJMETA_FILE_BYTES];
    trajmeta_encode(&s, file);
    FILE *f = fopen(meta, "wb");
    CHECK(f != NULL && fwrite(file, 1, sizeof file, f) == sizeof file && fclose(f) == 0);
    fw_tlm_init(&ring);
    fw_tlm_writer_init(&w, &ring, &mb, dir);
    fw_tlm_writer_set_meta(&w, meta);
    struct fw_telemetry rec;
    memset(&rec, 0, sizeof rec);
    rec.run_id = 7;
    CHECK(fw_tlm_push(&ring, &rec, FW_TLM_START) == 0 && fw_tlm_push(&ring, &rec, FW_TLM_END) == 0);
    CHECK(fw_tlm_writer_drain(&w) == 2 && !w.failed);
    char path[400], text[4096];
    snprintf(path, sizeof path, "%s/run-000007.csv", dir);
    f = fopen(path, "r");
    size_t got = f ? fread(text, 1, sizeof text - 1, f) : 0;
    if (f) fclose(f);
    text[got] = '\0';
    char head[512];
    CHECK(fw_tlm_format_header(head, sizeof head) > 0);
    n = trajmeta_format_log(m.traj_sha, &m, buf, sizeof buf);
    CHECK(n > 0 && strncmp(text, head, strlen(head)) == 0 && strncmp(text + strlen(head), buf, (size_t)n) == 0);
    fw_mailbox_destroy(&mb);
}

int main(void)
{
    char dir[] = "/tmp/test_trajmeta_XXXXXX";
    if (!mkdtemp(dir)) return 1;
    test_format();
    test_crash_combinations();
    test_files(dir);
    test_log_header(dir);
    char cmd[128];
    snprintf(cmd, sizeof cmd, "rm -rf %s", dir);
    if (system(cmd) != 0) fprintf(stderr, "could not remove %s\n", dir);
    return CTEST_END("test_link_trajmeta");
}
