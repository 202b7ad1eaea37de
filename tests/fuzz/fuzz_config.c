/* fuzz_config.c - libFuzzer target: the firmware configuration parser on arbitrary text. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "config.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

/* Any input is parsed or refused with a message; an accepted one passes the
 * checks and every value prints as text that parses back to the same config. */
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    static char text[70000];
    if (size >= sizeof text) return 0;
    memcpy(text, data, size);
    text[size] = '\0';
    struct fw_config c, d;
    char err[400];
    fw_config_defaults(&c);
    err[0] = '\0';
    if (fw_config_parse(&c, text, err, sizeof err) != 0) {
        if (err[0] == '\0') abort(); /* a refusal always says why */
        return 0;
    }
    if (fw_config_check(&c, err, sizeof err) != 0) abort();
    static char all[32768];
    size_t used = 0;
    for (size_t i = 0;; i++) {
        char key[64], val[300];
        if (fw_config_key(i, key, sizeof key) != 0) break;
        if (fw_config_value(&c, key, val, sizeof val) != 0) abort();
        used += (size_t)snprintf(all + used, sizeof all - used, "%s = %s\n", key, val);
        if (used >= sizeof all) abort();
    }
    fw_config_defaults(&d);
    if (fw_config_parse(&d, all, err, sizeof err) != 0) abort();
    if (memcmp(&c, &d, sizeof c) != 0) abort();
    return 0;
}
