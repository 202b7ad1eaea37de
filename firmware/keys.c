/* keys.c - typed key tables: finding a key, parsing and formatting the value of the field it names. */
#include "keys.h"

#include <errno.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

const struct fw_key *fw_key_find(const struct fw_key *table, size_t n, const char *name)
{
    for (size_t i = 0; i < n; i++)
        if (strcmp(table[i].name, name) == 0) return &table[i];
    return NULL;
}

/* Integers are decimal ("0500" is 500, never octal) or 0x-hex; nothing else
 * (no sign unless allow_minus, no blanks, no suffix), at most 32 bits of magnitude. */
static int parse_int(const char *val, int allow_minus, long long *out)
{
    const char *d = val;
    int neg = 0, base = 10;
    if (allow_minus && *d == '-') {
        neg = 1;
        d++;
    }
    if (d[0] == '0' && (d[1] == 'x' || d[1] == 'X')) {
        base = 16;
        d += 2;
    }
    if (!*d) return -1;
    unsigned long long v = 0;
    for (; *d; d++) {
        int digit = (*d >= '0' && *d <= '9')               ? *d - '0'
                    : base == 16 && *d >= 'a' && *d <= 'f' ? *d - 'a' + 10
                    : base == 16 && *d >= 'A' && *d <= 'F' ? *d - 'A' + 10
                                                           : -1;
        if (digit < 0) return -1;
        v = v * (unsigned)base + (unsigned)digit;
        if (v > 0xFFFFFFFFull) return -1;
    }
    *out = neg ? -(long long)v : (long long)v;
    return 0;
}

int fw_key_set(const struct fw_key *k, void *base, const char *val)
{
    char *field = (char *)base + k->offset, *end = NULL;
    long long iv = 0;
    switch (k->kind) {
    case FW_KEY_U32:
        if (parse_int(val, 0, &iv) != 0) return -1;
        *(uint32_t *)(void *)field = (uint32_t)iv;
        return 0;
    case FW_KEY_I32:
        if (parse_int(val, 1, &iv) != 0 || iv < -2147483647LL || iv > 2147483647LL) return -1;
        *(int32_t *)(void *)field = (int32_t)iv;
        return 0;
    case FW_KEY_F64: {
        errno = 0;
        double v = strtod(val, &end);
        if (errno || end == val || *end || !isfinite(v)) return -1;
        *(double *)(void *)field = v;
        return 0;
    }
    case FW_KEY_STR: {
        size_t n = strlen(val);
        if (n >= k->size) return -2;
        memcpy(field, val, n + 1);
        return 0;
    }
    }
    return -1;
}

int fw_key_format(const struct fw_key *k, const void *base, char *out, size_t cap)
{
    const char *field = (const char *)base + k->offset;
    int n = -1;
    if (cap == 0) return -1;
    switch (k->kind) {
    case FW_KEY_U32:
        n = snprintf(out, cap, "%u", (unsigned)*(const uint32_t *)(const void *)field);
        break;
    case FW_KEY_I32:
        n = snprintf(out, cap, "%d", (int)*(const int32_t *)(const void *)field);
        break;
    case FW_KEY_F64: {
        /* the shortest of 15..17 significant digits that reads back exactly */
        double v = *(const double *)(const void *)field;
        for (int digits = 15; digits <= 17; digits++) {
            n = snprintf(out, cap, "%.*g", digits, v);
            if (n < 0 || (size_t)n >= cap || strtod(out, NULL) == v) break;
        }
        break;
    }
    case FW_KEY_STR:
        n = snprintf(out, cap, "%s", field);
        break;
    }
    return n >= 0 && (size_t)n < cap ? 0 : -1;
}

const char *fw_key_kind_text(enum fw_key_kind kind)
{
    return kind == FW_KEY_U32   ? "unsigned integer (decimal or 0x-hex)"
           : kind == FW_KEY_I32 ? "integer (decimal or 0x-hex)"
           : kind == FW_KEY_F64 ? "finite number"
                                : "string";
}
