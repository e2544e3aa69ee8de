/* IWGP wire helpers. */
#include "iwip/wire.h"

size_t iwgp_size(unsigned type)
{
    switch (type) {
    case IWGP_HELLO: return IWGP_SIZE_HELLO;
    case IWGP_HELLO_ACK: return IWGP_SIZE_HELLO_ACK;
    case IWGP_COMMAND: return IWGP_SIZE_COMMAND;
    case IWGP_REPLY: return IWGP_SIZE_REPLY;
    case IWGP_HEARTBEAT: return IWGP_SIZE_HEARTBEAT;
    case IWGP_BYE: return IWGP_SIZE_BYE;
    case IWGP_ERROR: return IWGP_SIZE_ERROR;
    case IWGP_COOKIE: return IWGP_SIZE_COOKIE;
    default: return 0;
    }
}

void iwgp_put_header(uint8_t *d, unsigned type, uint32_t session, uint32_t seq)
{
    d[0] = 'I';
    d[1] = 'W';
    d[2] = 'G';
    d[3] = 'P';
    d[IWGP_OFF_VERSION] = IWGP_VERSION;
    d[IWGP_OFF_TYPE] = (uint8_t)type;
    iwgp_put_u16(d + IWGP_OFF_FLAGS, 0);
    iwgp_put_u32(d + IWGP_OFF_SESSION, session);
    iwgp_put_u32(d + IWGP_OFF_SEQ, seq);
}
