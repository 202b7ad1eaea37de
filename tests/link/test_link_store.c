/* test_link_store.c - atomic trajectory storage: publish/abort/limits, stale candidates, SIGKILL at random points. */
#include <errno.h>
#include <fcntl.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include "../../firmware/store.h"
#include "ctest.h"

CTEST_STATE;

enum { SIZE = 64 * 1024 };

static long file_size(const char *p)
{
    struct stat sb;
    return stat(p, &sb) == 0 ? (long)sb.st_size : -1;
}

/* 1 if path holds exactly SIZE bytes all equal to v (a complete version v). */
static int is_version(const char *path, uint8_t *v)
{
    static uint8_t buf[SIZE + 1];
    int fd = open(path, O_RDONLY);
    if (fd < 0) return 0;
    ssize_t n = read(fd, buf, sizeof buf);
    close(fd);
    if (n != SIZE) return 0;
    for (long i = 1; i < SIZE; i++)
        if (buf[i] != buf[0]) return 0;
    *v = buf[0];
    return 1;
}

static int write_version(store *s, uint8_t v)
{
    static uint8_t buf[SIZE];
    memset(buf, v, sizeof buf);
    if (store_begin(s, SIZE) != STORE_OK) return -1;
    for (uint32_t off = 0; off < SIZE; off += 4096) /* many writes: more points to be killed at */
        if (store_write(s, off, buf + off, 4096) != STORE_OK) return -1;
    if (store_flush(s) != STORE_OK) return -1;
    return store_publish(s) == STORE_OK ? 0 : -1;
}

int main(void)
{
    char dir[] = "/tmp/test_link_store.XXXXXX";
    CHECK(mkdtemp(dir) != NULL);
    char path[256];
    snprintf(path, sizeof path, "%s/traj.bin", dir);
    store s;
    CHECK(store_init(&s, path, SIZE) == STORE_OK);
    CHECK(strcmp(s.dir, dir) == 0);
    CHECK(write_version(&s, 1) == 0);
    uint8_t v = 0;
    CHECK(is_version(path, &v) && v == 1);
    CHECK(file_size(s.tmp) == -1);
    /* limits and states */
    CHECK(store_begin(&s, SIZE + 1) == STORE_E_RANGE);
    CHECK(store_write(&s, 0, (const uint8_t *)"x", 1) == STORE_E_STATE);
    CHECK(store_begin(&s, 10) == STORE_OK);
    CHECK(store_begin(&s, 10) == STORE_E_STATE);
    CHECK(store_write(&s, 8, (const uint8_t *)"abc", 3) == STORE_E_RANGE);
    CHECK(store_busy(&s));
    store_abort(&s);
    CHECK(!store_busy(&s) && file_size(s.tmp) == -1);
    CHECK(is_version(path, &v) && v == 1); /* an aborted candidate never touches the published file */
    /* a stale candidate (crash before rename) is removed at start-up */
    int fd = open(s.tmp, O_WRONLY | O_CREAT, 0644);
    CHECK(fd >= 0 && write(fd, "half", 4) == 4);
    close(fd);
    CHECK(store_init(&s, path, SIZE) == STORE_OK);
    CHECK(file_size(s.tmp) == -1);
    CHECK(store_init(&s, "", SIZE) == STORE_E_PATH);
    CHECK(store_init(&s, "/tmp/", SIZE) == STORE_E_PATH);
    store_init(&s, "/nonexistent-dir/traj.bin", SIZE);
    CHECK(store_begin(&s, 10) == STORE_E_IO && s.err == ENOENT);

    /* Power loss: a child rewrites the file with alternating versions; SIGKILL at random moments.
     * Trial t first waits for t % 3 versions the child reports published (a byte on a pipe each),
     * then 0..8 ms: some kills land after renames however slowly the machine runs. */
    int trials = getenv("STORE_KILL_TRIALS") ? atoi(getenv("STORE_KILL_TRIALS")) : 200;
    int bad = 0, seen[256] = {0};
    unsigned seed = 12345;
    for (int t = 0; t < trials; t++) {
        int pfd[2];
        if (pipe(pfd) != 0) {
            bad++;
            continue;
        }
        pid_t pid = fork();
        if (pid == 0) {
            close(pfd[0]);
            store c;
            if (store_init(&c, path, SIZE) != STORE_OK) _exit(3);
            for (uint8_t k = 2;; k = (uint8_t)(k == 250 ? 2 : k + 1))
                if (write_version(&c, k) != 0 || write(pfd[1], &k, 1) != 1) _exit(4);
        }
        close(pfd[1]);
        uint8_t done;
        for (int k = 0; k < t % 3; k++)
            if (read(pfd[0], &done, 1) != 1) break; /* the child died on its own: counted below */
        seed = seed * 1103515245u + 12345u;
        struct timespec ts = {0, (long)(seed >> 8) % 8000000L}; /* 0..8 ms */
        nanosleep(&ts, NULL);
        kill(pid, SIGKILL);
        int status = 0;
        waitpid(pid, &status, 0);
        close(pfd[0]);
        if (!(WIFSIGNALED(status) && WTERMSIG(status) == SIGKILL)) bad++; /* the child failed on its own */
        if (!is_version(path, &v))
            bad++; /* a mix, a partial file or nothing */
        else
            seen[v] = 1;
    }
    int versions = 0;
    for (int i = 0; i < 256; i++)
        versions += seen[i];
    CHECK(bad == 0);
    CHECK(versions > 1); /* kills landed at different points, some after renames */
    printf("store power loss: %d SIGKILLs, %d distinct complete versions seen, %d bad\n", trials, versions, bad);
    CHECK(store_init(&s, path, SIZE) == STORE_OK && file_size(s.tmp) == -1);
    unlink(path);
    rmdir(dir);
    return CTEST_END("test_link_store");
}
