/* dcf.c - CiA 306 INI reader for the boot-up configuration of a drive (dcf.h): sections, DataType, AccessType, ParameterValue/DefaultValue. */
#include "dcf.h"

#include <ctype.h>
#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>

int co_dcf_configured(uint16_t index)
{
    return index == 0x1016 || index == 0x1017 || (index >= 0x1400 && index <= 0x1BFF) || index == 0x6007 ||
           index == 0x605A;
}

/* One section being read. */
struct section {
    int active; /* an object entry of a configured object */
    uint16_t index;
    uint8_t sub;
    int header; /* ObjectType 8/9 (ARRAY/RECORD): its entries are the [....subN] sections */
    long data_type;
    int writable, has_access;
    char def[64], param[64];
    int has_def, has_param;
    int line;
};

struct parser {
    struct co_dcf *d;
    uint8_t node;
    struct section s;
    int line;
    char *err;
    size_t cap;
};

static int fail(struct parser *p, int line, const char *what)
{
    if (p->cap) snprintf(p->err, p->cap, "line %d: %s", line, what);
    return -1;
}

static void trim(char *s)
{
    size_t n = strlen(s);
    while (n && isspace((unsigned char)s[n - 1]))
        s[--n] = 0;
    size_t i = 0;
    while (s[i] && isspace((unsigned char)s[i]))
        i++;
    memmove(s, s + i, n - i + 1);
}

/* A CiA 306 integer: decimal, 0x hex or leading-0 octal, a sign, terms joined by '+', $NODEID a term. */
static int parse_value(const char *text, uint8_t node, int64_t *out)
{
    int64_t sum = 0;
    int terms = 0;
    const char *p = text;
    while (*p) {
        while (isspace((unsigned char)*p))
            p++;
        if (!*p) break;
        if (strncasecmp(p, "$NODEID", 7) == 0) {
            sum += node;
            p += 7;
        } else {
            char *end;
            errno = 0;
            long long v = strtoll(p, &end, 0);
            if (end == p || errno) {
                unsigned long long u = strtoull(p, &end, 0); /* 0xFFFFFFFF... beyond LLONG_MAX */
                if (end == p || errno) return -1;
                v = (long long)u;
            }
            sum += v;
            p = end;
        }
        terms++;
        while (isspace((unsigned char)*p))
            p++;
        if (*p == '+')
            p++;
        else if (*p)
            return -1;
    }
    if (!terms) return -1;
    *out = sum;
    return 0;
}

static int type_size(long t)
{
    switch (t) {
    case 0x01: /* BOOLEAN */
    case 0x02: /* INTEGER8 */
    case 0x05: /* UNSIGNED8 */
        return 1;
    case 0x03: /* INTEGER16 */
    case 0x06: /* UNSIGNED16 */
        return 2;
    case 0x04: /* INTEGER32 */
    case 0x07: /* UNSIGNED32 */
        return 4;
    default:
        return 0;
    }
}

static int in_range(long t, int64_t v)
{
    switch (t) {
    case 0x01:
        return v == 0 || v == 1;
    case 0x02:
        return v >= -128 && v <= 127;
    case 0x03:
        return v >= -32768 && v <= 32767;
    case 0x04:
        return v >= -2147483648LL && v <= 2147483647LL;
    case 0x05:
        return v >= 0 && v <= 255;
    case 0x06:
        return v >= 0 && v <= 65535;
    default:
        return v >= 0 && v <= 4294967295LL;
    }
}

/* Insert (sorted) or replace an entry. */
static int put(struct parser *p, uint16_t index, uint8_t sub, int size, uint32_t value, int line)
{
    struct co_dcf *d = p->d;
    uint32_t key = (uint32_t)index << 8 | sub, i = 0;
    while (i < d->n && ((uint32_t)d->e[i].index << 8 | d->e[i].sub) < key)
        i++;
    if (i < d->n && d->e[i].index == index && d->e[i].sub == sub) return fail(p, line, "object given twice");
    if (d->n >= CO_DCF_MAX) return fail(p, line, "too many configured objects");
    memmove(&d->e[i + 1], &d->e[i], (d->n - i) * sizeof d->e[0]);
    d->e[i] = (struct co_dcf_entry){index, sub, (uint8_t)size, value};
    d->n++;
    return 0;
}

/* The section ends: keep its value if it is a writable entry of a configured object. */
static int finish(struct parser *p)
{
    struct section *s = &p->s;
    if (!s->active || s->header) return 0;
    if (!s->has_access || !s->writable) return 0;
    const char *text = s->has_param ? s->param : s->has_def ? s->def : NULL;
    if (!text || !*text) return 0; /* no value: the drive's own is kept */
    int size = type_size(s->data_type);
    char what[96];
    if (!size) {
        snprintf(what, sizeof what, "0x%04X sub %u: DataType 0x%lX is not an integer type of CiA 301", s->index, s->sub,
                 s->data_type);
        return fail(p, s->line, what);
    }
    int64_t v;
    if (parse_value(text, p->node, &v) != 0 || !in_range(s->data_type, v)) {
        snprintf(what, sizeof what, "0x%04X sub %u: value '%.40s' is not an integer of its type", s->index, s->sub,
                 text);
        return fail(p, s->line, what);
    }
    return put(p, s->index, s->sub, size, (uint32_t)(uint64_t)v, s->line);
}

/* [XXXX] or [XXXXsubY] (hex); 1 and index/sub, 0 for another section name. */
static int entry_section(const char *name, uint16_t *index, uint8_t *sub)
{
    size_t n = strlen(name);
    if (n < 6 || name[0] != '[' || name[n - 1] != ']') return 0;
    for (int i = 1; i <= 4; i++)
        if (!isxdigit((unsigned char)name[i])) return 0;
    char hex[5] = {name[1], name[2], name[3], name[4], 0};
    *index = (uint16_t)strtoul(hex, NULL, 16);
    *sub = 0;
    if (name[5] == ']') return n == 6;
    if (strncasecmp(name + 5, "sub", 3) != 0) return 0;
    char *end;
    unsigned long v = strtoul(name + 8, &end, 16);
    if (end == name + 8 || *end != ']' || end != name + n - 1 || v > 255) return 0;
    *sub = (uint8_t)v;
    return 1;
}

static int line_of(struct parser *p, char *buf)
{
    p->line++;
    char *semi = strchr(buf, ';'); /* CiA 306 comments */
    if (semi) *semi = 0;
    trim(buf);
    if (!buf[0]) return 0;
    struct section *s = &p->s;
    if (buf[0] == '[') {
        if (finish(p) != 0) return -1;
        memset(s, 0, sizeof *s);
        s->line = p->line;
        uint16_t index;
        uint8_t sub;
        if (entry_section(buf, &index, &sub) && co_dcf_configured(index)) {
            s->active = 1;
            s->index = index;
            s->sub = sub;
        }
        return 0;
    }
    if (!s->active) return 0;
    char *eq = strchr(buf, '=');
    if (!eq) return 0;
    *eq = 0;
    char *key = buf, *val = eq + 1;
    trim(key);
    trim(val);
    if (strcasecmp(key, "DataType") == 0) {
        int64_t t;
        if (parse_value(val, 0, &t) != 0) return fail(p, p->line, "DataType is not a number");
        s->data_type = (long)t;
    } else if (strcasecmp(key, "AccessType") == 0) {
        s->has_access = 1;
        s->writable = strcasecmp(val, "rw") == 0 || strcasecmp(val, "rww") == 0 || strcasecmp(val, "rwr") == 0 ||
                      strcasecmp(val, "wo") == 0;
    } else if (strcasecmp(key, "ObjectType") == 0) {
        int64_t t;
        if (parse_value(val, 0, &t) == 0 && (t == 8 || t == 9)) s->header = 1;
    } else if (strcasecmp(key, "DefaultValue") == 0) {
        snprintf(s->def, sizeof s->def, "%s", val);
        s->has_def = 1;
    } else if (strcasecmp(key, "ParameterValue") == 0) {
        snprintf(s->param, sizeof s->param, "%s", val);
        s->has_param = 1;
    }
    return 0;
}

static void begin(struct parser *p, struct co_dcf *d, uint8_t node, char *err, size_t cap)
{
    memset(p, 0, sizeof *p);
    memset(d, 0, sizeof *d);
    p->d = d;
    p->node = node;
    p->err = err;
    p->cap = cap;
}

int co_dcf_parse(struct co_dcf *d, const char *text, uint8_t node, char *err, size_t cap)
{
    struct parser p;
    begin(&p, d, node, err, cap);
    while (*text) {
        char buf[256];
        size_t n = 0;
        while (*text && *text != '\n') {
            if (n + 1 < sizeof buf) buf[n++] = *text;
            text++;
        }
        if (*text) text++;
        buf[n] = 0;
        if (line_of(&p, buf) != 0) return -1;
    }
    return finish(&p);
}

int co_dcf_load(struct co_dcf *d, const char *path, uint8_t node, char *err, size_t cap)
{
    struct parser p;
    char msg[160];
    begin(&p, d, node, msg, sizeof msg);
    FILE *f = fopen(path, "r");
    if (!f) {
        if (cap) snprintf(err, cap, "%s: %s", path, strerror(errno));
        return -1;
    }
    char buf[256];
    int rc = 0;
    while (rc == 0 && fgets(buf, sizeof buf, f)) {
        if (!strchr(buf, '\n') && !feof(f)) {
            snprintf(msg, sizeof msg, "line %d: longer than 255 characters", p.line + 1);
            rc = -1;
            break;
        }
        rc = line_of(&p, buf);
    }
    if (rc == 0 && ferror(f)) {
        snprintf(msg, sizeof msg, "read error");
        rc = -1;
    }
    fclose(f);
    if (rc == 0) rc = finish(&p);
    if (rc != 0 && cap) snprintf(err, cap, "%s: %s", path, msg);
    return rc;
}

const struct co_dcf_entry *co_dcf_find(const struct co_dcf *d, uint16_t index, uint8_t sub)
{
    for (uint32_t i = 0; i < d->n; i++)
        if (d->e[i].index == index && d->e[i].sub == sub) return &d->e[i];
    return NULL;
}
