/* SLIP framing with CRC-32 and a length limit (frame.h). No malloc, no OS calls. */
#include "iwip/frame.h"

#include <string.h>

uint32_t iwip_crc32(uint32_t crc, const void *data, size_t n)
{
    /* nibble table: 64 bytes of rodata instead of 1 KiB */
    static const uint32_t T[16] = {0x00000000u, 0x1DB71064u, 0x3B6E20C8u, 0x26D930ACu, 0x76DC4190u, 0x6B6B51F4u,
                                   0x4DB26158u, 0x5005713Cu, 0xEDB88320u, 0xF00F9344u, 0xD6D6A3E8u, 0xCB61B38Cu,
                                   0x9B64C2B0u, 0x86D3D2D4u, 0xA00AE278u, 0xBDBDF21Cu};
    const uint8_t *p = (const uint8_t *)data;
    crc = ~crc;
    while (n--) {
        crc ^= *p++;
        crc = (crc >> 4) ^ T[crc & 15u];
        crc = (crc >> 4) ^ T[crc & 15u];
    }
    return ~crc;
}

void iwip_frame_rx_init(iwip_frame_rx *r)
{
    memset(r, 0, sizeof *r);
}

static void rx_reset(iwip_frame_rx *r)
{
    r->n = 0;
    r->esc = r->bad_escape = r->overlong = 0;
}

static void rx_put(iwip_frame_rx *r, uint8_t c)
{
    if (r->n < IWIP_FRAME_MAX)
        r->buf[r->n++] = c;
    else
        r->overlong = 1;
}

size_t iwip_frame_rx_byte(iwip_frame_rx *r, uint8_t c)
{
    if (c == IWIP_FRAME_END) {
        size_t n = r->n, payload;
        uint32_t crc;
        if (r->overlong) {
            r->counts.overlong++;
        } else if (r->bad_escape || r->esc) { /* an ESC right before END is a bad escape too */
            r->counts.bad_escape++;
        } else if (n == 0) {
            /* END END: the flush before a frame, not counted */
        } else if (n < 1 + IWIP_FRAME_CRC) {
            r->counts.truncated++;
        } else {
            payload = n - IWIP_FRAME_CRC;
            crc = (uint32_t)r->buf[payload] | (uint32_t)r->buf[payload + 1] << 8 |
                  (uint32_t)r->buf[payload + 2] << 16 | (uint32_t)r->buf[payload + 3] << 24;
            rx_reset(r);
            if (iwip_crc32(0, r->buf, payload) != crc) {
                r->counts.bad_crc++;
                return 0;
            }
            r->counts.frames++;
            return payload;
        }
        rx_reset(r);
        return 0;
    }
    if (r->overlong || r->bad_escape)
        return 0; /* discard the rest of a dropped frame up to its END */
    if (r->esc) {
        r->esc = 0;
        if (c == IWIP_FRAME_ESC_END)
            rx_put(r, IWIP_FRAME_END);
        else if (c == IWIP_FRAME_ESC_ESC)
            rx_put(r, IWIP_FRAME_ESC);
        else
            r->bad_escape = 1;
        return 0;
    }
    if (c == IWIP_FRAME_ESC)
        r->esc = 1;
    else
        rx_put(r, c);
    return 0;
}

static size_t put_escaped(void (*put)(void *, uint8_t), void *ctx, const uint8_t *p, size_t n)
{
    size_t k = 0;
    while (n--) {
        uint8_t c = *p++;
        if (c == IWIP_FRAME_END) {
            put(ctx, IWIP_FRAME_ESC);
            put(ctx, IWIP_FRAME_ESC_END);
            k += 2;
        } else if (c == IWIP_FRAME_ESC) {
            put(ctx, IWIP_FRAME_ESC);
            put(ctx, IWIP_FRAME_ESC_ESC);
            k += 2;
        } else {
            put(ctx, c);
            k++;
        }
    }
    return k;
}

size_t iwip_frame_write(void (*put)(void *ctx, uint8_t byte), void *ctx, uint8_t kind, const uint8_t *a, size_t na,
                        const uint8_t *b, size_t nb)
{
    uint8_t crcb[IWIP_FRAME_CRC];
    uint32_t crc;
    size_t k = 0;
    if (!b)
        nb = 0;
    if (!a)
        na = 0;
    if (na > IWIP_FRAME_MAX || nb > IWIP_FRAME_MAX || 1 + na + nb > IWIP_FRAME_MAX - IWIP_FRAME_CRC)
        return 0;
    crc = iwip_crc32(0, &kind, 1);
    crc = iwip_crc32(crc, a, na);
    crc = iwip_crc32(crc, b, nb);
    crcb[0] = (uint8_t)crc;
    crcb[1] = (uint8_t)(crc >> 8);
    crcb[2] = (uint8_t)(crc >> 16);
    crcb[3] = (uint8_t)(crc >> 24);
    put(ctx, IWIP_FRAME_END);
    k = 1 + put_escaped(put, ctx, &kind, 1);
    k += put_escaped(put, ctx, a, na);
    k += put_escaped(put, ctx, b, nb);
    k += put_escaped(put, ctx, crcb, sizeof crcb);
    put(ctx, IWIP_FRAME_END);
    return k + 1;
}
