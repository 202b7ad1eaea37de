/* session.c - firmware-side sequencing: in-order processing, duplicate replies from cache, gap detection. */
#include <string.h>

#include "link.h"

void link_session_init(link_session *s)
{
    memset(s, 0, sizeof *s);
}

int link_session_classify(link_session *s, const link_msg *m)
{
    if (m->type == LINK_T_HELLO) {
        if (m->u.hello.version != LINK_PROTO_VERSION) {
            s->active = 0; /* nothing happens before a good HELLO */
            return LINK_SEQ_REFUSED;
        }
        if (s->active && m->u.hello.nonce == s->nonce && m->seq == s->hello_seq)
            return LINK_SEQ_REPEAT; /* retransmitted HELLO of the current session */
        s->active = 1;
        s->nonce = m->u.hello.nonce;
        s->hello_seq = m->seq;
        s->expected = m->seq;
        s->reply_len = 0;
        return LINK_SEQ_NEW;
    }
    if (!s->active) return LINK_SEQ_NO_SESSION;
    int16_t d = (int16_t)(uint16_t)(m->seq - s->expected);
    if (d == 0) return LINK_SEQ_NEW;
    if (d < 0) return s->reply_len > 0 ? LINK_SEQ_REPEAT : LINK_SEQ_GAP;
    return LINK_SEQ_GAP;
}

void link_session_store_reply(link_session *s, const uint8_t *frame, size_t len)
{
    s->expected = (uint16_t)(s->expected + 1);
    if (len > sizeof s->reply) len = 0;
    memcpy(s->reply, frame, len);
    s->reply_len = (uint16_t)len;
}
