/* emcy_consumer.h - CiA 301 EMCY consumer: the last emergency error code and error register of each drive. */
#ifndef FW_EMCY_CONSUMER_H
#define FW_EMCY_CONSUMER_H

#include <stdint.h>

#include "canopen.h"

struct co_emcy_consumer {
    uint16_t code;          /* last emergency error code (0x0000: error reset / no error) */
    uint8_t error_register; /* object 0x1001 as sent in the EMCY */
    uint32_t count;         /* EMCY frames received */
};

enum { CO_EMCY_CODE_UNREADABLE = 0xFFFF }; /* frame too short to carry an error code */

/* An EMCY frame (COB-ID 0x080 + node) of this consumer's node: bytes 0-1
 * error code, byte 2 error register, 3-7 manufacturer specific. Returns the
 * error code (CO_EMCY_CODE_UNREADABLE for a frame shorter than 3 bytes). */
uint16_t co_emcy_consumer_rx(struct co_emcy_consumer *e, const struct fw_can_frame *f);

#endif /* FW_EMCY_CONSUMER_H */
