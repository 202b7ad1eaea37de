/* commission.h - the plant's drives commissioned and scaled as a firmware configuration (firmware/config.h) describes the bus. */
#ifndef HILP_COMMISSION_H
#define HILP_COMMISSION_H

#include <stddef.h>

#include "config.h"
#include "plant.h"

/* cffi:begin */
/* The drive scaling of cfg's joints (gear ratio, rated torque, direction, encoder counts per
 * revolution and offset, velocity unit) into c->drive; the rest of c is left as it is. */
void hilp_scale_from_fw(hilp_config *c, const struct fw_config *cfg);

/* Resets b (hilp_bus_default) and commissions drive j as cfg's joint j: node id, then the EDS/DCF
 * text eds_text (NULL: the built-in object dictionary), then the SYNC COB-id (0x1005) and counter
 * overflow (0x1019), RPDO1/TPDO1/TPDO2 COB-ids (0x1400/0x1800/0x1801 sub 1) and the heartbeat
 * consumer (0x1016 sub 1) of the master node. 0, or -1 with the refusal in err. */
int hilp_commission_from_fw(hilp_bus *b, const struct fw_config *cfg, const char *eds_text, char *err, size_t err_cap);
/* cffi:end */

#endif
