/* emcy_consumer.c - CiA 301 EMCY consumer: decodes emergency messages of a drive. */
#include "emcy_consumer.h"

uint16_t co_emcy_consumer_rx(struct co_emcy_consumer *e, const struct fw_can_frame *f)
{
    e->count++;
    if (f->len < 3) {
        e->code = CO_EMCY_CODE_UNREADABLE;
        return e->code;
    }
    e->code = (uint16_t)(f->data[0] | (f->data[1] << 8));
    e->error_register = f->data[2];
    return e->code;
}
