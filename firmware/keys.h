/* keys.h - typed key tables: a key names one field of a struct (kind, offset); one parser of its values. */
#ifndef FW_KEYS_H
#define FW_KEYS_H

#include <stddef.h>

enum fw_key_kind { FW_KEY_U32, FW_KEY_I32, FW_KEY_F64, FW_KEY_STR };

struct fw_key {
    const char *name;
    enum fw_key_kind kind;
    size_t offset; /* of the field in the struct the table describes */
    size_t size;   /* FW_KEY_STR: capacity of the field, terminating NUL included */
};

/* The key called name in table[0..n-1], or NULL. */
const struct fw_key *fw_key_find(const struct fw_key *table, size_t n, const char *name);

/* Parse val into k's field of the struct at base: 0; -1 if val is no valid value of k's kind
 * (integers decimal, leading zeros too, or 0x-hex, no sign on FW_KEY_U32, no blanks or suffix;
 * reals finite); -2 for a string longer than the field holds. The field is set only on success. */
int fw_key_set(const struct fw_key *k, void *base, const char *val);

/* k's field of the struct at base as text that parses back to the same value (integers decimal,
 * reals in the fewest of 15..17 digits that read back exactly): 0, or -1 if cap is too small. */
int fw_key_format(const struct fw_key *k, const void *base, char *out, size_t cap);

/* What a value of kind looks like, for messages ("finite number", ...). */
const char *fw_key_kind_text(enum fw_key_kind kind);

#endif /* FW_KEYS_H */
