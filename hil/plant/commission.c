/* commission.c - the plant's drives commissioned and scaled as a firmware configuration describes the bus. */
#include "commission.h"

#include <stdio.h>

void hilp_scale_from_fw(hilp_config *c, const struct fw_config *cfg)
{
    for (int j = 0; j < FW_NJ; j++) {
        const struct fw_joint_config *jc = &cfg->joint[j];
        c->drive[j] = (hilp_drive){.gear_ratio = jc->gear_ratio,
                                   .rated_torque_mNm = jc->rated_torque_mNm,
                                   .direction = (int)jc->direction,
                                   .counts_per_rev = jc->encoder_counts_per_rev,
                                   .offset_counts = jc->encoder_offset_counts,
                                   .velocity_lsb_rpm = jc->velocity_lsb_rpm};
    }
}

static int configure(hilp_drive_emu *d, uint16_t index, uint8_t sub, int64_t value, char *err, size_t err_cap)
{
    uint32_t abort_code = hilp_drive_configure(d, index, sub, value);
    if (abort_code == 0) return 0;
    snprintf(err, err_cap, "drive %d: 0x%04X sub %u = 0x%llx refused (SDO abort 0x%08X)", d->node_id, (unsigned)index,
             (unsigned)sub, (long long)value, (unsigned)abort_code);
    return -1;
}

int hilp_commission_from_fw(hilp_bus *b, const struct fw_config *cfg, const char *eds_text, char *err, size_t err_cap)
{
    hilp_bus_default(b);
    for (int j = 0; j < FW_NJ; j++) {
        const struct fw_joint_config *jc = &cfg->joint[j];
        hilp_drive_emu *d = &b->drive[j];
        hilp_drive_init(d, (int)jc->node_id);
        char why[160];
        if (eds_text && hilp_drive_load_dcf(d, eds_text, 1, why, sizeof why) < 0) {
            snprintf(err, err_cap, "drive %d: EDS: %s", d->node_id, why);
            return -1;
        }
        /* The consumer time is the drive's own parameter (its object dictionary or EDS, 300 ms for
         * drives/ovf-drive.eds and the built-in one): CiA 301 makes the consumer decide how long it
         * tolerates a silent producer, so the configuration only names the producer, the master. */
        int64_t consumer = d->od[hilp_od_slot(0x1016, 1)] & 0xFFFF;
        if (configure(d, 0x1005, 0, cfg->sync_cob_id, err, err_cap) ||
            configure(d, 0x1019, 0, cfg->sync_counter_overflow, err, err_cap) ||
            configure(d, 0x1400, 1, jc->rpdo_cob_id, err, err_cap) ||
            configure(d, 0x1800, 1, jc->tpdo_cob_id, err, err_cap) ||
            configure(d, 0x1801, 1, jc->tpdo2_cob_id, err, err_cap) ||
            configure(d, 0x1016, 1, (int64_t)cfg->master_node_id << 16 | consumer, err, err_cap))
            return -1;
    }
    return 0;
}
