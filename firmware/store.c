/* store.c - atomic trajectory storage (see store.h): the published file is only ever replaced by rename(2). */
#include "store.h"

#include <errno.h>
#include <fcntl.h>
#include <stdio.h>
#include <string.h>
#include <unistd.h>

static store_status io_error(store *s, const char *what)
{
    s->err = errno;
    s->what = what;
    return STORE_E_IO;
}

static void record(const store *s, store_op op, uint32_t off, size_t len)
{
    if (s->trace) s->trace(s->trace_ctx, op, off, len);
}

store_status store_init(store *s, const char *path, uint32_t max_bytes)
{
    memset(s, 0, sizeof *s);
    s->fd = -1;
    s->max = max_bytes;
    size_t n = strlen(path);
    if (n == 0 || n >= sizeof s->path || path[n - 1] == '/') return STORE_E_PATH;
    memcpy(s->path, path, n + 1);
    snprintf(s->tmp, sizeof s->tmp, "%s.tmp", path);
    const char *slash = strrchr(path, '/');
    if (slash == NULL) {
        strcpy(s->dir, ".");
    } else if (slash == path) {
        strcpy(s->dir, "/");
    } else {
        memcpy(s->dir, path, (size_t)(slash - path));
        s->dir[slash - path] = '\0';
    }
    if (unlink(s->tmp) != 0 && errno != ENOENT) return io_error(s, "unlink stale candidate");
    return STORE_OK;
}

store_status store_begin(store *s, uint32_t size)
{
    if (s->fd >= 0) return STORE_E_STATE;
    if (size > s->max) return STORE_E_RANGE;
    if (unlink(s->tmp) != 0 && errno != ENOENT) return io_error(s, "unlink old candidate");
    record(s, STORE_OP_UNLINK_TMP, 0, 0);
    s->fd = open(s->tmp, O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0644);
    if (s->fd < 0) return io_error(s, "open candidate");
    record(s, STORE_OP_CREATE_TMP, 0, 0);
    s->size = size;
    return STORE_OK;
}

store_status store_write(store *s, uint32_t offset, const uint8_t *data, size_t len)
{
    if (s->fd < 0) return STORE_E_STATE;
    if ((uint64_t)offset + len > s->size) return STORE_E_RANGE;
    while (len > 0) {
        ssize_t k = pwrite(s->fd, data, len, (off_t)offset);
        if (k < 0) {
            if (errno == EINTR) continue;
            return io_error(s, "write candidate");
        }
        record(s, STORE_OP_WRITE, offset, (size_t)k);
        data += k;
        len -= (size_t)k;
        offset += (uint32_t)k;
    }
    return STORE_OK;
}

store_status store_flush(store *s)
{
    if (s->fd < 0) return STORE_E_STATE;
    int fd = s->fd;
    s->fd = -1;
    if (fsync(fd) != 0) {
        store_status st = io_error(s, "fsync candidate");
        close(fd);
        return st;
    }
    record(s, STORE_OP_FSYNC_TMP, 0, 0);
    if (close(fd) != 0) return io_error(s, "close candidate");
    return STORE_OK;
}

store_status store_publish(store *s)
{
    if (s->fd >= 0) return STORE_E_STATE;
    if (rename(s->tmp, s->path) != 0) return io_error(s, "rename candidate");
    record(s, STORE_OP_RENAME, 0, 0);
    int dfd = open(s->dir, O_RDONLY | O_DIRECTORY | O_CLOEXEC);
    if (dfd < 0) return io_error(s, "open folder");
    int rc = fsync(dfd);
    int e = errno;
    close(dfd);
    if (rc != 0) {
        errno = e;
        return io_error(s, "fsync folder");
    }
    record(s, STORE_OP_FSYNC_DIR, 0, 0);
    return STORE_OK;
}

void store_abort(store *s)
{
    if (s->fd >= 0) {
        close(s->fd);
        s->fd = -1;
    }
    unlink(s->tmp);
}

int store_busy(const store *s)
{
    return s->fd >= 0;
}

const char *store_status_str(store_status st)
{
    switch (st) {
    case STORE_OK:
        return "ok";
    case STORE_E_PATH:
        return "bad storage path";
    case STORE_E_IO:
        return "storage I/O error";
    case STORE_E_RANGE:
        return "write outside the announced size";
    case STORE_E_STATE:
        return "storage not in the right state";
    }
    return "unknown storage status";
}
