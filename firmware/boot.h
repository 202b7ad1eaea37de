/* boot.h - CiA 302-style boot-up of one drive: NMT Reset communication, boot-up, identity, SDO configuration from a DCF, read-back of the scaling objects. */
#ifndef FW_BOOT_H
#define FW_BOOT_H

#include <stddef.h>
#include <stdint.h>

#include "canopen.h"
#include "config.h"
#include "dcf.h"
#include "sdo_client.h"

/*
 * Per drive, in this order (docs/can.md section 6, "Boot-up"):
 *  1. NMT Reset communication (config nmt_reset_communication), then wait for the drive's boot-up
 *     message (0x700 + n, 0x00) up to boot_timeout_ms (nominal time);
 *  2. identity: SDO upload of 0x1000, 0x1018 sub 1, 0x1018 sub 2, each compared with the configured
 *     jointN_device_type / _vendor_id / _product_code (0: not checked);
 *  3. with a DCF (jointN_dcf): SDO download of its configured objects (dcf.h): 0x1016, 0x1017, 0x6007,
 *     0x605A, then every PDO it lists by the CiA 301 procedure (COB-ID with bit 31 set, the other
 *     communication sub-indices, mapping count 0, the entries, the count, the COB-ID as given);
 *     without one: SDO upload of the firmware's PDOs (COB-IDs, TPDO transmission types, mappings)
 *     compared with what the firmware packs and unpacks (co_pdo_layout);
 *  4. 0x6060 modes of operation = 10 (CST);
 *  5. read-back of what the torque and position scaling depend on: 0x6076 motor rated torque,
 *     0x6091 gear ratio and 0x608F position encoder resolution (both skipped when the drive has no
 *     such object), compared with the firmware configuration.
 * The first difference, SDO abort or timeout ends the boot-up of that drive (CO_BOOT_FAILED) with
 * the object, the expected and the actual value (or the abort code). One SDO transfer at a time
 * per drive; each times out after CO_BOOT_SDO_TIMEOUT_MS of nominal time and is tried
 * CO_BOOT_SDO_TRIES times before the timeout ends the boot-up (a lost frame is not a failure). The
 * wait after NMT Reset communication ends with the boot-up message or, if that was lost, the
 * drive's first pre-operational heartbeat. No allocation.
 */
enum { CO_BOOT_MAX_STEPS = 224, CO_BOOT_SDO_TIMEOUT_MS = 100, CO_BOOT_SDO_TRIES = 3 };

enum co_boot_op { CO_BOOT_WRITE = 0, CO_BOOT_EXPECT = 1, CO_BOOT_READ = 2 };
/* What a failed step means (fw_fault bit chosen by the core). */
enum co_boot_failure {
    CO_BOOT_F_NONE = 0,
    CO_BOOT_F_NO_BOOTUP = 1, /* no boot-up message after NMT Reset communication */
    CO_BOOT_F_IDENTITY = 2,  /* 0x1000 / 0x1018 differ from the configured identity */
    CO_BOOT_F_CONFIG = 3     /* a configuration write refused, a PDO layout or a scaling object differs */
};
/* Read-back slots. */
enum { CO_RB_RATED_TORQUE = 0, CO_RB_GEAR_MOTOR, CO_RB_GEAR_SHAFT, CO_RB_ENC_INC, CO_RB_ENC_REV, CO_RB_N };

struct co_boot_step {
    uint16_t index;
    uint8_t sub;
    uint8_t op;       /* enum co_boot_op */
    uint8_t size;     /* download size in bytes */
    uint8_t what;     /* EXPECT: enum co_boot_failure of a difference; READ: CO_RB_* slot */
    uint8_t optional; /* READ: "object does not exist" skips it */
    uint32_t value;   /* WRITE / EXPECT: the value */
    uint32_t mask;    /* EXPECT: bits compared */
};

struct co_boot_plan {
    uint32_t n;
    struct co_boot_step s[CO_BOOT_MAX_STEPS];
    /* the firmware configuration the read-back is compared with */
    double rated_torque_mNm, gear_ratio, counts_per_rev;
};

enum co_boot_phase { CO_BOOT_RESET = 0, CO_BOOT_WAIT_BOOTUP, CO_BOOT_SDO, CO_BOOT_DONE, CO_BOOT_FAILED };
enum co_boot_event { CO_BOOT_BUSY = 0, CO_BOOT_FINISHED = 1, CO_BOOT_FAILED_NOW = -1 };

struct co_boot {
    int phase; /* enum co_boot_phase */
    uint8_t node;
    uint32_t step;
    uint64_t since_ns; /* start of the current phase */
    int started;       /* the current step's transfer is under way */
    int tries;         /* transfers of the current step that timed out */
    struct co_sdo_client sdo;
    uint8_t buf[4];
    uint32_t rb[CO_RB_N];
    uint8_t rb_have[CO_RB_N];
    /* after CO_BOOT_FAILED */
    int failure; /* enum co_boot_failure */
    uint16_t fail_index;
    uint8_t fail_sub;
    uint32_t fail_expected, fail_actual, fail_abort; /* fail_abort: SDO abort code (0: a value differed) */
};

/* Whether dcf configures the firmware's PDOs as it packs and unpacks them (COB-IDs of the
 * configuration, mappings of co_pdo_layout, TPDOs sent on every SYNC), and
 * the heartbeat objects fit the firmware's (0x1016 guards master_node_id longer than
 * master_heartbeat_ms; 0x1017 within 1..heartbeat_timeout_ms - 1). 0 or -1 with a message. */
int co_boot_check_dcf(const struct co_dcf *dcf, const struct fw_config *cfg, int joint, char *err, size_t cap);
/* The steps for joint of cfg, configured from dcf (NULL: check the firmware's PDOs instead).
 * 0, or -1 if they do not fit (a DCF with too many objects, or a mapping entry missing). */
int co_boot_plan_build(struct co_boot_plan *p, const struct fw_config *cfg, int joint, const struct co_dcf *dcf,
                       char *err, size_t cap);

/* Begin (again) at NMT Reset communication (reset != 0) or at the SDO steps. */
void co_boot_restart(struct co_boot *b, uint8_t node, int reset, uint64_t now);
/* The drive's heartbeat or boot-up message with NMT state `state` (CO_HB_*): the wait ends on a
 * boot-up message or a pre-operational heartbeat; a drive that had finished and sends a boot-up
 * message (it reset itself) is configured again. */
void co_boot_heartbeat(struct co_boot *b, int state, uint64_t now);
/* A frame from the drive's SDO server. *tx: the next request when *have_tx. */
enum co_boot_event co_boot_rx(struct co_boot *b, const struct co_boot_plan *p, const struct fw_can_frame *f,
                              uint64_t now, struct fw_can_frame *tx, int *have_tx);
/* Time passing: sends NMT Reset communication, starts the next SDO step, times out. */
enum co_boot_event co_boot_poll(struct co_boot *b, const struct co_boot_plan *p, uint64_t now,
                                uint64_t bootup_timeout_ns, struct fw_can_frame *tx, int *have_tx);
int co_boot_done(const struct co_boot *b);

#endif /* FW_BOOT_H */
