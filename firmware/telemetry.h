/* telemetry.h - lock-free single-producer ring of per-cycle telemetry records and the CSV run-log writer. */
#ifndef FW_TELEMETRY_H
#define FW_TELEMETRY_H

#include <stdatomic.h>
#include <stdint.h>
#include <stddef.h>

#include "core.h"
#include "mailbox.h"

enum { FW_TLM_RING = 8192 }; /* records, power of two: 16 s at 500 Hz */
enum { FW_TLM_START = 1, FW_TLM_END = 2 };

struct fw_tlm_entry {
    uint32_t flags; /* FW_TLM_START: first record of a run, FW_TLM_END: last one */
    struct fw_telemetry rec;
};

/* Written only by the RT loop (head) and read only by the writer thread (tail). */
struct fw_tlm_ring {
    atomic_uint head;
    atomic_uint tail;
    atomic_uint dropped;
    struct fw_tlm_entry e[FW_TLM_RING];
};

void fw_tlm_init(struct fw_tlm_ring *r);
/* RT side, never blocks: 0, or -1 (record dropped and counted) when full. */
int fw_tlm_push(struct fw_tlm_ring *r, const struct fw_telemetry *rec, uint32_t flags);
/* Writer side: 1 and *out if a record was available, else 0. */
int fw_tlm_pop(struct fw_tlm_ring *r, struct fw_tlm_entry *out);

/* CSV header line (with '\n'; the run log's column names, then its provenance lines "# key: value",
 * trajmeta_format_log) and one record line into buf; the length, or -1 if cap is too
 * small. docs/firmware.md lists the columns. */
int fw_tlm_format_header(char *buf, size_t cap);
int fw_tlm_format_record(char *buf, size_t cap, const struct fw_telemetry *t);

/* Run-log writer (not real time, no heap: POSIX open/write from its own buffer): one CSV per
 * run, <dir>/run-NNNNNN.csv (the column line, then "# key: value" lines naming the flown
 * trajectory's hash and provenance, trajmeta.h), fsync'ed when the run ends; reports the current file to the link
 * thread through fw_mailbox_set_log. */
struct fw_tlm_writer {
    struct fw_tlm_ring *ring;
    struct fw_mailbox *mb;
    const char *dir;
    const char *meta_path; /* the stored trajectory's provenance file (trajmeta.h), NULL: none */
    atomic_int quit;       /* set to 1: drain what is left, close, return */
    int failed;            /* a file could not be created or written (perror'd) */
    int fd;                /* open run file, -1 if none */
    char path[320];
    uint32_t run;
    size_t used;
    char buf[65536]; /* lines not yet written */
};

void fw_tlm_writer_init(struct fw_tlm_writer *w, struct fw_tlm_ring *ring, struct fw_mailbox *mb, const char *dir);
/* The provenance file (trajmeta_path of the trajectory path) whose entry for the flown
 * trajectory each run log's header carries; set before the writer thread starts. */
void fw_tlm_writer_set_meta(struct fw_tlm_writer *w, const char *meta_path);
/* The highest NNNNNN of the dir/run-NNNNNN.csv files (0: none or dir unreadable): start-up reads it
 * so that a restarted daemon continues the run ids; the writer never replaces an existing log. */
uint32_t fw_tlm_last_run(const char *dir);
/* Write every record available now; returns how many. */
int fw_tlm_writer_drain(struct fw_tlm_writer *w);
/* Thread body: drain every 20 ms until quit, then close the open file. arg: struct fw_tlm_writer *. */
void *fw_tlm_writer_main(void *arg);

#endif /* FW_TELEMETRY_H */
