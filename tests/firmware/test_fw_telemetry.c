/* test_fw_telemetry.c - run logs: the core's records through the ring to one CSV per run, reported via the mailbox. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "ctest.h"
#include "fw_sim.h"
#include "mailbox.h"
#include "telemetry.h"

CTEST_STATE;

static struct sim s;
static struct fw_tlm_ring ring;
static struct fw_mailbox mb;

/* One sim step, and the record pushed as the daemon's loop does. */
static void step_and_log(void)
{
    sim_step(&s);
    if (s.out.rec_valid)
        (void)fw_tlm_push(&ring, &s.out.rec,
                          (s.out.run_started ? FW_TLM_START : 0u) | (s.out.run_ended ? FW_TLM_END : 0u));
}

static int g_provenance_lines; /* "# key: value" lines right after a column line, over every log read */

static int count_lines(const char *path, char *first, size_t cap, char *last, size_t lcap)
{
    FILE *f = fopen(path, "r");
    if (!f) return -1;
    char line[1024];
    int n = 0;
    while (fgets(line, sizeof line, f)) {
        if (line[0] == '#') { /* the provenance lines below the column line (trajmeta_format_log) */
            g_provenance_lines += n == 1;
            continue;
        }
        if (n == 1) snprintf(first, cap, "%s", line);
        snprintf(last, lcap, "%s", line);
        n++;
    }
    if (fclose(f) != 0) return -1;
    return n;
}

int main(void)
{
    char dir[] = "/tmp/test_fw_tlm_XXXXXX";
    CHECK(mkdtemp(dir) != NULL);
    fw_tlm_init(&ring);
    CHECK(fw_mailbox_init(&mb, 500) == 0);
    static struct fw_tlm_writer w;
    fw_tlm_writer_init(&w, &ring, &mb, dir);

    CHECK(sim_init(&s) == 0);
    const double d[3] = {0.02, 0.01, 0.0};
    CHECK(sim_make_traj(&s, 1.0, d) == 0);
    CHECK(sim_run_until(&s, FW_STATE_IDLE, 100) >= 0);
    /* nothing logged while idle */
    for (int k = 0; k < 50; k++)
        step_and_log();
    CHECK(fw_tlm_writer_drain(&w) == 0);
    char path[320];
    uint32_t run = 0;
    int complete = -1;
    CHECK(fw_mailbox_log_info(&mb, path, sizeof path, &run, &complete) == -1);

    /* run 1: start .. trajectory end .. hold .. stop .. IDLE */
    sim_command(&s, FW_CMD_START);
    int cycles = 0;
    do {
        step_and_log();
        cycles++;
        if (cycles % 100 == 0) (void)fw_tlm_writer_drain(&w); /* concurrent-ish draining */
    } while (s.core.state != FW_STATE_IDLE && cycles < 5000);
    CHECK(s.core.state == FW_STATE_IDLE && s.core.faults == 0);
    (void)fw_tlm_writer_drain(&w);
    CHECK(w.failed == 0 && w.fd == -1);
    CHECK(fw_mailbox_log_info(&mb, path, sizeof path, &run, &complete) == 0);
    CHECK(run == 1 && complete == 1);
    char expect[400];
    snprintf(expect, sizeof expect, "%s/run-000001.csv", dir);
    CHECK(strcmp(path, expect) == 0);
    char first[1024] = "", last[1024] = "";
    int lines = count_lines(path, first, sizeof first, last, sizeof last);
    CHECK(lines == cycles + 1);     /* header + one line per cycle of the run */
    CHECK(g_provenance_lines == 4); /* traj_sha, scenario, scenario_sha, planner */
    unsigned long long cyc;
    double t;
    unsigned rid, st, smp;
    CHECK(sscanf(first, "%llu,%lf,%u,%u,%u,", &cyc, &t, &rid, &st, &smp) == 5);
    CHECK(rid == 1 && st == FW_STATE_ENABLING && t == 0.0);
    CHECK(sscanf(last, "%llu,%lf,%u,%u,%u,", &cyc, &t, &rid, &st, &smp) == 5);
    CHECK(st == FW_STATE_IDLE && smp == s.traj_count - 1);
    CHECK_NEAR(t, (cycles - 1) * 0.002, 1e-9);

    /* run 2 ends in a fault: logged 250 cycles into the fault reaction, then closed */
    sim_command(&s, FW_CMD_START);
    for (int k = 0; k < 100; k++)
        step_and_log();
    s.d[1].tpdo_enabled = 0;
    for (int k = 0; k < 400; k++)
        step_and_log();
    CHECK(s.core.state == FW_STATE_FAULT);
    (void)fw_tlm_writer_drain(&w);
    CHECK(fw_mailbox_log_info(&mb, path, sizeof path, &run, &complete) == 0);
    CHECK(run == 2 && complete == 1);
    lines = count_lines(path, first, sizeof first, last, sizeof last);
    CHECK(sscanf(last, "%llu,%lf,%u,%u,%u,", &cyc, &t, &rid, &st, &smp) == 5);
    CHECK(rid == 2 && st == FW_STATE_FAULT);
    CHECK(strstr(last, ",0x0008,") != NULL); /* FW_FAULT_TPDO in the faults column */
    CHECK(lines > 250 && lines < 400);

    /* a restarted daemon continues after the newest log and never replaces one */
    CHECK(fw_tlm_last_run(dir) == 2);
    char other[400];
    snprintf(other, sizeof other, "touch '%s/run-000009.csv' '%s/run-000011.txt' '%s/run-12.csv' '%s/xrun-000013.csv'",
             dir, dir, dir, dir);
    CHECK(system(other) == 0);
    CHECK(fw_tlm_last_run(dir) == 9);
    CHECK(fw_tlm_last_run("/nonexistent/dir") == 0);
    snprintf(other, sizeof other, "%s/run-000003.csv", dir);
    FILE *keep = fopen(other, "w");
    CHECK(keep && fputs("kept\n", keep) >= 0 && fclose(keep) == 0);
    /* without continuing the numbering the next run is 3, whose log exists: it is not replaced */
    CHECK(s.core.run_id == 2 && s.core.state == FW_STATE_FAULT);
    s.d[1].tpdo_enabled = 1;
    sim_command(&s, FW_CMD_RESET_FAULTS);
    for (int k = 0; k < 10; k++)
        step_and_log();
    sim_command(&s, FW_CMD_START);
    for (int k = 0; k < 20; k++)
        step_and_log();
    CHECK(s.core.run_id == 3 && s.core.state == FW_STATE_RUNNING);
    (void)fw_tlm_writer_drain(&w);
    CHECK(w.failed == 1); /* refused, reported */
    lines = count_lines(other, first, sizeof first, last, sizeof last);
    CHECK(lines == 1 && strcmp(last, "kept\n") == 0);
    fw_core_continue_runs(&s.core, fw_tlm_last_run(dir));
    sim_command(&s, FW_CMD_STOP);
    CHECK(sim_run_until(&s, FW_STATE_IDLE, 200) >= 0);
    sim_command(&s, FW_CMD_START);
    for (int k = 0; k < 5; k++)
        step_and_log();
    CHECK(s.core.run_id == 10);

    /* thread body: quit drains and returns */
    atomic_store(&w.quit, 1);
    CHECK(fw_tlm_writer_main(&w) == NULL);
    snprintf(expect, sizeof expect, "rm -rf '%s'", dir);
    CHECK(system(expect) == 0);
    fw_mailbox_destroy(&mb);
    sim_free(&s);
    return CTEST_END("test_fw_telemetry");
}
