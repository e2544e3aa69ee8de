/* IWGP wire format: fixed-size little-endian datagrams, header | payload | HMAC-SHA256 tag.
 * Byte offsets are from docs/gateway-protocol.md (the normative spec); nothing here is
 * taken from the Python code. No allocation, no OS calls. */
#ifndef IWIP_WIRE_H
#define IWIP_WIRE_H

#include <stddef.h>
#include <stdint.h>
#include <string.h>

#define IWGP_VERSION 3
#define IWGP_HEADER 16
#define IWGP_TAG 32
#define IWGP_NONCE 16

enum iwgp_type {
    IWGP_HELLO = 1,
    IWGP_HELLO_ACK = 2,
    IWGP_COMMAND = 3,
    IWGP_REPLY = 4,
    IWGP_HEARTBEAT = 5,
    IWGP_BYE = 6,
    IWGP_ERROR = 7,
    IWGP_COOKIE = 8
};

enum iwgp_mode { IWGP_LOCKSTEP = 0, IWGP_REALTIME = 1 };

enum iwgp_status {
    IWGP_ST_WATCHDOG = 1u << 0,
    IWGP_ST_CLAMPED = 1u << 1,
    IWGP_ST_FAULT = 1u << 2,
    IWGP_ST_STALE = 1u << 3, /* gateway side only */
    IWGP_ST_STOPPED = 1u << 4
};

enum iwgp_error_code { IWGP_ERR_AUTH = 1, IWGP_ERR_CONFIG = 2, IWGP_ERR_MODE = 3, IWGP_ERR_SESSION = 4 };

/* datagram sizes per type (header + payload + tag); 0 = unknown type */
#define IWGP_SIZE_HELLO 236
#define IWGP_SIZE_HELLO_ACK 148
#define IWGP_SIZE_COMMAND 96
#define IWGP_SIZE_REPLY 112
#define IWGP_SIZE_HEARTBEAT 64
#define IWGP_SIZE_BYE 56
#define IWGP_SIZE_ERROR 120
#define IWGP_SIZE_COOKIE 88
#define IWGP_MAX_SIZE 236

size_t iwgp_size(unsigned type);

/* header fields */
#define IWGP_OFF_MAGIC 0
#define IWGP_OFF_VERSION 4
#define IWGP_OFF_TYPE 5
#define IWGP_OFF_FLAGS 6
#define IWGP_OFF_SESSION 8
#define IWGP_OFF_SEQ 12

/* little-endian accessors, independent of the host's byte order and alignment */
static inline uint16_t iwgp_get_u16(const uint8_t *p) { return (uint16_t)(p[0] | p[1] << 8); }
static inline uint32_t iwgp_get_u32(const uint8_t *p)
{
    return (uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 | (uint32_t)p[3] << 24;
}
static inline void iwgp_put_u16(uint8_t *p, uint16_t v)
{
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
}
static inline void iwgp_put_u32(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
    p[2] = (uint8_t)(v >> 16);
    p[3] = (uint8_t)(v >> 24);
}
static inline uint64_t iwgp_get_u64(const uint8_t *p)
{
    return (uint64_t)iwgp_get_u32(p) | (uint64_t)iwgp_get_u32(p + 4) << 32;
}
static inline void iwgp_put_u64(uint8_t *p, uint64_t v)
{
    iwgp_put_u32(p, (uint32_t)v);
    iwgp_put_u32(p + 4, (uint32_t)(v >> 32));
}
/* binary64 <-> its bit pattern (memcpy: no aliasing issue; IEEE-754 doubles assumed) */
static inline double iwgp_get_f64(const uint8_t *p)
{
    uint64_t u = iwgp_get_u64(p);
    double d;
    memcpy(&d, &u, sizeof d);
    return d;
}
static inline void iwgp_put_f64(uint8_t *p, double d)
{
    uint64_t u;
    memcpy(&u, &d, sizeof u);
    iwgp_put_u64(p, u);
}

/* Write a header; flags are always 0 (reserved). */
void iwgp_put_header(uint8_t *d, unsigned type, uint32_t session, uint32_t seq);

#endif
