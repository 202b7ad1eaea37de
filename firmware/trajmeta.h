/* trajmeta.h - provenance of the stored trajectory (scenario, its hash, planner version) in a file beside it. */
#ifndef FW_TRAJMETA_H
#define FW_TRAJMETA_H

#include <stddef.h>
#include <stdint.h>

#include "../shared/link/link.h"

/*
 * The metadata an upload carries (LINK_F_META, shared/link/link.h) is kept in
 * "<traj_path>.meta", bound to a trajectory by that trajectory's embedded
 * SHA-256: the file holds at most TRAJMETA_ENTRIES entries, the newest first.
 * On COMMIT the link server publishes (firmware/store.c: temp file, fsync,
 * rename, fsync of the folder) a file with the new entry and the entry of the
 * trajectory on disk, and only then the trajectory. A crash at any point
 * leaves one complete metadata file (old or new) and one complete trajectory
 * (old or new); every combination that can survive (old/old, new/old,
 * new/new) holds an entry for the stored trajectory. A reader takes only the
 * entry whose hash matches, so metadata is never shown for another trajectory.
 *
 * File layout: "OVFM", u16 version, u16 count, TRAJMETA_ENTRIES entries of
 * TRAJMETA_ENTRY_BYTES (traj_sha[32], scenario[64], scenario_sha[32],
 * planner[32]; unused ones zero), SHA-256 of everything before it.
 */

enum {
    TRAJMETA_VERSION = 1,
    TRAJMETA_ENTRIES = 2,
    TRAJMETA_ENTRY_BYTES = 160,
    TRAJMETA_FILE_BYTES = 8 + TRAJMETA_ENTRIES * TRAJMETA_ENTRY_BYTES + 32
};

typedef struct {
    uint8_t traj_sha[32]; /* embedded hash of the trajectory it describes (traj.h) */
    LINK_F_META(LINK_MEMBER_, LINK_ARRAY_, ~)
} traj_meta;

typedef struct {
    int count;
    traj_meta e[TRAJMETA_ENTRIES];
} traj_meta_set;

/* 1 if the text fields are NUL-terminated within their size and hold no control characters. */
int trajmeta_valid(const traj_meta *m);
/* 1 if m carries no provenance (uploaded without). */
int trajmeta_empty(const traj_meta *m);
/* The file's bytes (TRAJMETA_FILE_BYTES) into out. */
void trajmeta_encode(const traj_meta_set *s, uint8_t out[TRAJMETA_FILE_BYTES]);
/* 0 and *s, or -1 if buf is not a complete, intact metadata file. */
int trajmeta_decode(const uint8_t *buf, size_t len, traj_meta_set *s);
/* The file at path decoded; a missing or damaged file is an empty set (returns -1, s->count = 0). */
int trajmeta_load(const char *path, traj_meta_set *s);
/* The entry for the trajectory with embedded hash sha, or NULL. */
const traj_meta *trajmeta_find(const traj_meta_set *s, const uint8_t sha[32]);
/* The set to publish for a new upload: fresh first, then the entry of the trajectory now on disk (if any). */
void trajmeta_next(const traj_meta_set *cur, const uint8_t *disk_sha, const traj_meta *fresh, traj_meta_set *out);
/* "<traj_path>.meta" into out; -1 if it does not fit. */
int trajmeta_path(const char *traj_path, char *out, size_t cap);
/* The run log's header lines ("# key: value\n", docs/link.md) for the trajectory with hash
 * traj_sha and its entry m (NULL: none); the length, or -1 if cap is too small. */
int trajmeta_format_log(const uint8_t traj_sha[32], const traj_meta *m, char *buf, size_t cap);

#endif /* FW_TRAJMETA_H */
