/* store.h - atomic replacement of the stored trajectory file: temp file, fsync, rename, fsync of the folder. */
#ifndef FW_STORE_H
#define FW_STORE_H

#include <stddef.h>
#include <stdint.h>

/*
 * A new trajectory is written to "<path>.tmp" (never to <path> itself),
 * flushed with fsync, checked by the caller, then renamed over <path> and
 * the folder is fsync'ed. rename(2) is atomic, so whatever moment the
 * process or the power dies, <path> names either the complete old file or
 * the complete new one. A leftover "<path>.tmp" is only ever a candidate
 * and is deleted by store_init (start-up) and by every new upload.
 * No heap: the caller owns the store struct. See docs/link.md.
 */

enum { STORE_PATH_MAX = 256 };

typedef enum {
    STORE_OK = 0,
    STORE_E_PATH = 1,  /* path too long or without a file name */
    STORE_E_IO = 2,    /* a system call failed; errno kept in store.err */
    STORE_E_RANGE = 3, /* write beyond the announced size or the maximum */
    STORE_E_STATE = 4  /* no temp file open, or one already open */
} store_status;

/* The durability-relevant system calls, in the order they succeed (the
 * recording seam of the crash-consistency test, docs/link.md "Storage"). */
typedef enum {
    STORE_OP_UNLINK_TMP = 1, /* unlink(candidate) */
    STORE_OP_CREATE_TMP = 2, /* open(candidate, O_CREAT | O_EXCL) */
    STORE_OP_WRITE = 3,      /* pwrite(candidate, off, len) */
    STORE_OP_FSYNC_TMP = 4,  /* fsync(candidate) */
    STORE_OP_RENAME = 5,     /* rename(candidate, path) */
    STORE_OP_FSYNC_DIR = 6   /* fsync(folder) */
} store_op;

typedef struct {
    char path[STORE_PATH_MAX];    /* the published file */
    char tmp[STORE_PATH_MAX + 8]; /* its candidate */
    char dir[STORE_PATH_MAX];     /* folder to fsync after the rename */
    int fd;                       /* candidate's descriptor while open, else -1 */
    uint32_t size;                /* announced size of the candidate */
    uint32_t max;                 /* hard limit (bytes) */
    int err;                      /* errno of the last STORE_E_IO */
    const char *what;             /* the failing call of the last STORE_E_IO */
    /* Recording seam (tests only; NULL in the firmware): called after each successful store_op. */
    void (*trace)(void *ctx, store_op op, uint32_t off, size_t len);
    void *trace_ctx;
} store;

/* Sets the paths and removes a stale candidate left by a crash. */
store_status store_init(store *s, const char *path, uint32_t max_bytes);
/* Opens a fresh, empty candidate of `size` bytes (size <= max). */
store_status store_begin(store *s, uint32_t size);
/* Writes len bytes at offset of the candidate (offset + len <= size). */
store_status store_write(store *s, uint32_t offset, const uint8_t *data, size_t len);
/* fsync + close of the candidate; it stays on disk under s->tmp for checking. */
store_status store_flush(store *s);
/* rename(candidate, path) + fsync(folder): the new file is published. */
store_status store_publish(store *s);
/* Drops the candidate (closes and unlinks it); the published file is untouched. */
void store_abort(store *s);
/* 1 while a candidate is open for writing. */
int store_busy(const store *s);
const char *store_status_str(store_status st);

#endif /* FW_STORE_H */
