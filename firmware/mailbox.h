/* mailbox.h - thread-safe interface between the real-time control loop and the non-real-time link (serial) thread. */
#ifndef FW_MAILBOX_H
#define FW_MAILBOX_H

#include <pthread.h>
#include <stdatomic.h>
#include <stddef.h>
#include <stdint.h>

#include "../shared/link/link.h"
#include "faults.h"
#include "traj.h"

/*
 * Threads and rules
 * -----------------
 *  - RT thread (the daemon's control loop): calls only the fw_mailbox_rt_*
 *    functions. They never block: commands are one atomic word, the status
 *    snapshot is published with pthread_mutex_trylock (skipped for one cycle
 *    when the link thread holds the lock), the trajectory double buffer is
 *    switched with atomics.
 *  - Link thread (firmware/link_server.c): calls every other
 *    function; these may block briefly (mutex, 1 ms polling sleeps).
 *  - Exactly one link thread posts commands (start/stop/reset) and replaces
 *    trajectories. A trajectory is never replaced while executing:
 *    fw_mailbox_traj_spare() returns NULL (errno EBUSY) unless the RT loop is
 *    idle or faulted, and the RT loop only takes a new image over while idle.
 *  - The link thread returns from link_server_run() soon (< 200 ms) after
 *    fw_mailbox_exit_requested() becomes 1, except that a commit already being
 *    stored is finished first (a trajectory is never left half written).
 */

#define FW_VERSION "ovf-fw 0.1.0"

/* Commands from the link thread. */
enum fw_cmd {
    FW_CMD_NONE = 0,
    FW_CMD_START = 1,       /* enable drives and execute the stored trajectory */
    FW_CMD_STOP = 2,        /* abort: quick stop, disable, IDLE (not a fault) */
    FW_CMD_RESET_FAULTS = 3 /* clear latched faults (FAULT -> IDLE); drives get a CiA 402 fault reset */
};

/* Result of a processed command (fw_status.cmd_result). */
enum fw_cmd_result {
    FW_CMD_OK = 0,
    FW_CMD_E_STATE = 1,      /* not allowed in the current state (e.g. START while RUNNING) */
    FW_CMD_E_NO_TRAJ = 2,    /* no valid trajectory stored */
    FW_CMD_E_FAULTS = 3,     /* faults latched: reset first */
    FW_CMD_E_START_POSE = 4, /* measured gripper pose too far from the trajectory's first sample */
    FW_CMD_E_VISION = 5,     /* no fresh vision data */
    FW_CMD_E_UNKNOWN = 6     /* unknown command code */
};

/* Status snapshot, published by the RT loop every status_period cycles: the
 * fields of the link's STATUS (LINK_F_STATUS, shared/link/link.h: one
 * declaration, names and types) and what only the firmware keeps. The RT
 * loop leaves upload_active / upload_received at 0: the link thread knows them. */
struct fw_status {
    LINK_F_STATUS(LINK_MEMBER_, LINK_ARRAY_, ~)
    char version[24];      /* FW_VERSION */
    uint64_t fault_cycle;  /* cycle number at which first_fault latched */
    uint32_t cmd_seq_done; /* sequence number of the last processed command */
    uint32_t vision_bad;   /* datagrams rejected (checksum, format, sequence) since start-up */
};

/* Allocated by the daemon's main; treat the members as private. */
struct fw_mailbox {
    atomic_uint cmd_word;        /* (seq << 4) | cmd, written by the link, read by RT */
    unsigned cmd_seq;            /* link side only */
    pthread_mutex_t cmd_lock;    /* link side only: serialises posters */
    pthread_mutex_t status_lock; /* RT: trylock only */
    struct fw_status status;
    atomic_uint rt_state; /* enum fw_state, lock-free mirror */
    uint8_t *traj_buf[2]; /* two images of TRAJ_MAX_BYTES, allocated by fw_mailbox_init */
    size_t traj_len[2];
    atomic_int traj_active;  /* index used by the RT loop */
    atomic_int traj_pending; /* 1: the spare holds a new image for the RT loop to take over */
    uint32_t rate_hz;
    double joint_min[3], joint_max[3], joint_vmax[3]; /* configured limits (rad, rad/s); NaN: not given */
    traj_limits limits; /* what a stored trajectory must mean; set before the threads start */
    int limits_set;
    atomic_int exit_requested;
    pthread_mutex_t log_lock;
    char log_path[256]; /* telemetry CSV of the current/last run */
    uint32_t log_run_id;
    int log_complete; /* 1 once the run ended and the file is closed */
};

/* ---- daemon main (start-up / shutdown, not real time) ---- */
/* Allocates the trajectory buffers (the only heap use, at start-up). 0 or -1 with errno. */
int fw_mailbox_init(struct fw_mailbox *mb, uint32_t rate_hz);
void fw_mailbox_destroy(struct fw_mailbox *mb);
/* Load the stored trajectory at start-up into the active buffer. */
traj_status fw_mailbox_load_initial(struct fw_mailbox *mb, const char *traj_path);
void fw_mailbox_request_exit(struct fw_mailbox *mb);
/* The configured joint limits (position rad, rate rad/s) the link reports in
 * HELLO; set before the link thread starts (NaN until then: "unknown"). */
void fw_mailbox_set_joint_limits(struct fw_mailbox *mb, const double min[3], const double max[3], const double vmax[3]);
/* The limits a new trajectory is checked against at COMMIT (traj_check_meaning);
 * set once before the link thread starts, then read-only. */
void fw_mailbox_set_limits(struct fw_mailbox *mb, const traj_limits *lim);
/* NULL until set: a COMMIT is then refused. */
const traj_limits *fw_mailbox_limits(const struct fw_mailbox *mb);
/* Telemetry writer: the CSV of run run_id is at path (complete = 1 once closed). */
void fw_mailbox_set_log(struct fw_mailbox *mb, const char *path, uint32_t run_id, int complete);

/* ---- RT loop (never blocks) ---- */
/* A command newer than done_seq (the last one the RT loop processed), with
 * its sequence number in *seq; FW_CMD_NONE if there is none. The RT loop
 * reports done_seq back in fw_status.cmd_seq_done. */
enum fw_cmd fw_mailbox_rt_take_command(struct fw_mailbox *mb, uint32_t done_seq, uint32_t *seq);
/* Publish a snapshot; returns 0 if the lock was busy (try again next cycle). */
int fw_mailbox_rt_publish(struct fw_mailbox *mb, const struct fw_status *s);
/* The image the RT loop executes (NULL if none); while idle it first takes
 * over a committed replacement (*replaced = 1 then). idle = RT state allows it. */
const uint8_t *fw_mailbox_rt_traj(struct fw_mailbox *mb, int idle, size_t *len, int *replaced);
void fw_mailbox_rt_set_state(struct fw_mailbox *mb, enum fw_state st);

/* ---- link thread ---- */
/* Post a command; returns its sequence number (a later post overwrites an unprocessed one). */
uint32_t fw_mailbox_post(struct fw_mailbox *mb, enum fw_cmd cmd);
/* Wait up to timeout_ms for command seq to be processed. 0 and *result, or -1 (errno ETIMEDOUT). */
int fw_mailbox_wait(struct fw_mailbox *mb, uint32_t seq, int timeout_ms, int32_t *result);
/* Latest status snapshot. */
void fw_mailbox_status(struct fw_mailbox *mb, struct fw_status *out);
/* 1 if a trajectory may be replaced now (RT idle or faulted, no replacement pending). */
int fw_mailbox_may_replace(struct fw_mailbox *mb);
/* The spare buffer to receive a new image into (capacity TRAJ_MAX_BYTES), or
 * NULL with errno EBUSY when replacing is not allowed now. */
uint8_t *fw_mailbox_traj_spare(struct fw_mailbox *mb, size_t *capacity);
/* The spare buffer holds a complete image of len bytes, already stored
 * atomically at traj_path. Validates it (traj_validate with the control rate)
 * and hands it to the RT loop. Returns TRAJ_OK, a traj_status, or -1 (errno
 * EBUSY) if replacing is not allowed any more. */
int fw_mailbox_traj_commit(struct fw_mailbox *mb, size_t len);
/* Telemetry of the current/last run: path of its CSV (docs/firmware.md).
 * 0, or -1 (errno ENOENT) if no run has been logged yet. */
int fw_mailbox_log_info(struct fw_mailbox *mb, char *path, size_t cap, uint32_t *run_id, int *complete);
int fw_mailbox_exit_requested(struct fw_mailbox *mb);

/* ---- implemented in firmware/link_server.c ---- */
/* Serial protocol server on serial_device; runs in its own (non-RT) thread
 * started by the daemon when --serial / serial_device is given, uses only
 * this header and traj.h, stores uploads atomically at traj_path. Returns 0
 * after fw_mailbox_exit_requested(), or -1 on a fatal error (perror'd). */
int link_server_run(const char *serial_device, struct fw_mailbox *mb, const char *traj_path);

#endif /* FW_MAILBOX_H */
