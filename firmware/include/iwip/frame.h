/* Datagrams over a byte stream (a UART, a USB CDC-ACM serial port): SLIP framing (RFC 1055)
 * with a CRC-32 and a length limit.
 *
 * On the wire a frame is  END  slip(payload || crc32le(payload))  END  with END = 0xC0,
 * ESC = 0xDB, ESC_END = 0xDC, ESC_ESC = 0xDD. The leading END flushes line noise; an empty frame
 * (END END) is ignored. The payload is
 *     kind (1 byte) || body
 * kind IWIP_FRAME_DATAGRAM: body = alen (1, <= IWIP_ADDR_MAX) || peer address || one datagram,
 *     in both directions (the host-side bridge puts the UDP source in, the board answers to it);
 * kind IWIP_FRAME_INFO / IWIP_FRAME_COUNTS (host -> board): empty body, the board answers with a
 *     IWIP_FRAME_LOG frame ("bench: ready ..." / "bench: counts {...}"); both are read-only;
 * kind IWIP_FRAME_LOG (board -> host): one line of text, no key material.
 * A frame is dropped and counted, never parsed, if it is longer than IWIP_FRAME_MAX decoded
 * bytes (overlong), has an ESC followed by anything but ESC_END/ESC_ESC (bad escape), is shorter
 * than kind + CRC (truncated), or its CRC does not match (corrupted, or truncated in the middle).
 * The framing never looks into a datagram: the bench core checks it (R5, R20, tags).
 * The same format is implemented by src/iwip_fmu/gateway/serial_bridge.py.
 */
#ifndef IWIP_FRAME_H
#define IWIP_FRAME_H

#include <stddef.h>
#include <stdint.h>

#define IWIP_FRAME_END 0xC0u
#define IWIP_FRAME_ESC 0xDBu
#define IWIP_FRAME_ESC_END 0xDCu
#define IWIP_FRAME_ESC_ESC 0xDDu

#define IWIP_FRAME_DATAGRAM 0x01u
#define IWIP_FRAME_INFO 0x02u
#define IWIP_FRAME_COUNTS 0x03u
#define IWIP_FRAME_LOG 0x10u

/* Largest decoded frame (payload + CRC) and the largest datagram a frame carries. */
#define IWIP_FRAME_MAX 2048u
#define IWIP_FRAME_CRC 4u
#define IWIP_FRAME_MAX_DATAGRAM (IWIP_FRAME_MAX - IWIP_FRAME_CRC - 2u - 16u)

/* The decoder's counters: frames accepted, and frames dropped by reason. */
typedef struct {
    uint64_t frames, overlong, bad_escape, truncated, bad_crc;
} iwip_frame_counts;

typedef struct {
    uint8_t buf[IWIP_FRAME_MAX];
    size_t n;
    uint8_t esc, bad_escape, overlong;
    iwip_frame_counts counts;
} iwip_frame_rx;

/* CRC-32 (IEEE 802.3, reflected, as zlib.crc32); crc = 0 to start, or a previous result. */
uint32_t iwip_crc32(uint32_t crc, const void *data, size_t n);

void iwip_frame_rx_init(iwip_frame_rx *r);
/* Feed one received byte. Returns the payload length (>= 1, CRC checked and removed; the payload
 * is in r->buf until the next call) when a good frame ends with this byte, else 0. */
size_t iwip_frame_rx_byte(iwip_frame_rx *r, uint8_t byte);

/* Write one frame of payload kind || a || b (b may be NULL) through put(ctx, byte): the leading
 * END, the escaped payload and CRC, the trailing END. Returns the number of bytes written, 0 if
 * the payload is longer than IWIP_FRAME_MAX - IWIP_FRAME_CRC (nothing written). */
size_t iwip_frame_write(void (*put)(void *ctx, uint8_t byte), void *ctx, uint8_t kind, const uint8_t *a, size_t na,
                        const uint8_t *b, size_t nb);

#endif
