/* trajmeta.c - the stored trajectory's provenance file (see trajmeta.h): encode, decode, load, log header. */
#include "trajmeta.h"

#include <errno.h>
#include <fcntl.h>
#include <stdio.h>
#include <string.h>
#include <unistd.h>

#include "traj.h"

_Static_assert(sizeof(traj_meta) == TRAJMETA_ENTRY_BYTES, "entry layout is the file's");

static int text_ok(const char *s, size_t n)
{
    size_t len = strnlen(s, n);
    if (len == n) return 0;
    for (size_t i = 0; i < len; i++) {
        unsigned char c = (unsigned char)s[i];
        if (c < 0x20 || c == 0x7f) return 0;
    }
    return 1;
}

int trajmeta_valid(const traj_meta *m)
{
    return text_ok(m->scenario, sizeof m->scenario) && text_ok(m->planner, sizeof m->planner);
}

int trajmeta_empty(const traj_meta *m)
{
    static const uint8_t zero[32];
    return m->scenario[0] == '\0' && m->planner[0] == '\0' && memcmp(m->scenario_sha, zero, 32) == 0;
}

static void put_entry(uint8_t *p, const traj_meta *m)
{
    memcpy(p, m->traj_sha, 32);
    memcpy(p + 32, m->scenario, 64);
    memcpy(p + 96, m->scenario_sha, 32);
    memcpy(p + 128, m->planner, 32);
}

static void get_entry(const uint8_t *p, traj_meta *m)
{
    memcpy(m->traj_sha, p, 32);
    memcpy(m->scenario, p + 32, 64);
    memcpy(m->scenario_sha, p + 96, 32);
    memcpy(m->planner, p + 128, 32);
}

void trajmeta_encode(const traj_meta_set *s, uint8_t out[TRAJMETA_FILE_BYTES])
{
    memset(out, 0, TRAJMETA_FILE_BYTES);
    memcpy(out, "OVFM", 4);
    out[4] = (uint8_t)(TRAJMETA_VERSION & 0xff);
    out[5] = (uint8_t)(TRAJMETA_VERSION >> 8);
    int n = s->count < 0 ? 0 : s->count > TRAJMETA_ENTRIES ? TRAJMETA_ENTRIES : s->count;
    out[6] = (uint8_t)n;
    for (int i = 0; i < n; i++)
        put_entry(out + 8 + i * TRAJMETA_ENTRY_BYTES, &s->e[i]);
    traj_sha256(out, TRAJMETA_FILE_BYTES - 32, out + TRAJMETA_FILE_BYTES - 32);
}

int trajmeta_decode(const uint8_t *buf, size_t len, traj_meta_set *s)
{
    memset(s, 0, sizeof *s);
    if (len != TRAJMETA_FILE_BYTES || memcmp(buf, "OVFM", 4) != 0) return -1;
    if ((buf[4] | buf[5] << 8) != TRAJMETA_VERSION || buf[7] != 0 || buf[6] > TRAJMETA_ENTRIES) return -1;
    uint8_t h[32];
    traj_sha256(buf, TRAJMETA_FILE_BYTES - 32, h);
    if (memcmp(h, buf + TRAJMETA_FILE_BYTES - 32, 32) != 0) return -1;
    traj_meta_set t;
    memset(&t, 0, sizeof t);
    t.count = buf[6];
    for (int i = 0; i < t.count; i++) {
        get_entry(buf + 8 + i * TRAJMETA_ENTRY_BYTES, &t.e[i]);
        if (!trajmeta_valid(&t.e[i])) return -1;
    }
    *s = t;
    return 0;
}

int trajmeta_load(const char *path, traj_meta_set *s)
{
    memset(s, 0, sizeof *s);
    int fd = open(path, O_RDONLY | O_CLOEXEC);
    if (fd < 0) return -1;
    uint8_t buf[TRAJMETA_FILE_BYTES + 1];
    size_t got = 0;
    while (got < sizeof buf) {
        ssize_t k = read(fd, buf + got, sizeof buf - got);
        if (k < 0 && errno == EINTR) continue;
        if (k <= 0) break;
        got += (size_t)k;
    }
    (void)close(fd);
    return trajmeta_decode(buf, got, s);
}

const traj_meta *trajmeta_find(const traj_meta_set *s, const uint8_t sha[32])
{
    for (int i = 0; i < s->count && i < TRAJMETA_ENTRIES; i++)
        if (memcmp(s->e[i].traj_sha, sha, 32) == 0) return &s->e[i];
    return NULL;
}

void trajmeta_next(const traj_meta_set *cur, const uint8_t *disk_sha, const traj_meta *fresh, traj_meta_set *out)
{
    memset(out, 0, sizeof *out);
    out->e[0] = *fresh;
    out->count = 1;
    const traj_meta *keep = disk_sha ? trajmeta_find(cur, disk_sha) : NULL;
    if (keep && memcmp(keep->traj_sha, fresh->traj_sha, 32) != 0) out->e[out->count++] = *keep;
}

int trajmeta_path(const char *traj_path, char *out, size_t cap)
{
    int n = snprintf(out, cap, "%s.meta", traj_path);
    return n < 0 || (size_t)n >= cap ? -1 : 0;
}

static int put_hex(char *buf, size_t cap, size_t *used, const char *key, const uint8_t *b, int known)
{
    char hex[65];
    traj_hash_hex(b, hex);
    int n = snprintf(buf + *used, cap - *used, "# %s: %s\n", key, known ? hex : "");
    if (n < 0 || (size_t)n >= cap - *used) return -1;
    *used += (size_t)n;
    return 0;
}

static int put_text(char *buf, size_t cap, size_t *used, const char *key, const char *v)
{
    int n = snprintf(buf + *used, cap - *used, "# %s: %s\n", key, v);
    if (n < 0 || (size_t)n >= cap - *used) return -1;
    *used += (size_t)n;
    return 0;
}

int trajmeta_format_log(const uint8_t traj_sha[32], const traj_meta *m, char *buf, size_t cap)
{
    static const traj_meta none;
    const traj_meta *e = m ? m : &none;
    int known = m != NULL && !trajmeta_empty(m);
    size_t used = 0;
    int rc = put_hex(buf, cap, &used, "traj_sha", traj_sha, 1);
    /* The keys are the link's field names (LINK_F_META): one declaration for the wire and the log. */
#define META_LINE_(x, kind, name, n)                                                                          \
    if (rc == 0)                                                                                              \
        rc = LINK_K_##kind == LINK_K_BYTES ? put_hex(buf, cap, &used, #name, (const uint8_t *)e->name, known) \
                                           : put_text(buf, cap, &used, #name, (const char *)e->name);
    LINK_F_META(~, META_LINE_, ~)
#undef META_LINE_
    return rc == 0 ? (int)used : -1;
}
