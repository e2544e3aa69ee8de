/* Unit tests of the MCU pieces on the host (run by `make mcu-check` / `make check`, sanitizer build):
 * the SLIP/CRC framing (frame.h) and the HMAC_DRBG (drbg.h) against NIST CAVP vectors. */
#include <stdio.h>
#include <string.h>

#include "iwip/drbg.h"
#include "iwip/frame.h"

static int checks, failures;
#define CHECK(c)                                                                                                       \
    do {                                                                                                               \
        checks++;                                                                                                      \
        if (!(c)) {                                                                                                    \
            failures++;                                                                                                \
            fprintf(stderr, "%s:%d: check failed: %s\n", __FILE__, __LINE__, #c);                                      \
        }                                                                                                              \
    } while (0)

static uint8_t wire[2 * IWIP_FRAME_MAX + 64];
static size_t nwire;
static void put(void *ctx, uint8_t c)
{
    (void)ctx;
    if (nwire < sizeof wire)
        wire[nwire++] = c;
}

/* feed the wire bytes; the number of good frames, the last one's payload in out */
static int feed(iwip_frame_rx *r, const uint8_t *d, size_t n, uint8_t *out, size_t *nout)
{
    int good = 0;
    size_t i, k;
    for (i = 0; i < n; i++)
        if ((k = iwip_frame_rx_byte(r, d[i])) != 0) {
            good++;
            memcpy(out, r->buf, k);
            *nout = k;
        }
    return good;
}

static void test_frames(void)
{
    static uint8_t payload[IWIP_FRAME_MAX], out[IWIP_FRAME_MAX];
    iwip_frame_rx r;
    size_t n, i, nout = 0;
    uint32_t x = 12345;
    CHECK(iwip_crc32(0, "123456789", 9) == 0xCBF43926u); /* the CRC-32 check value */
    iwip_frame_rx_init(&r);
    /* round trips of every size class, with END/ESC bytes inside */
    for (n = 0; n < 300; n += 7) {
        for (i = 0; i < n; i++)
            payload[i] = (uint8_t)((x = x * 1103515245u + 12345u) >> 16);
        if (n > 3)
            payload[1] = IWIP_FRAME_END, payload[2] = IWIP_FRAME_ESC;
        nwire = 0;
        CHECK(iwip_frame_write(put, NULL, IWIP_FRAME_DATAGRAM, payload, n / 2, payload + n / 2, n - n / 2) == nwire);
        CHECK(feed(&r, wire, nwire, out, &nout) == 1 && nout == n + 1 && out[0] == IWIP_FRAME_DATAGRAM &&
              memcmp(out + 1, payload, n) == 0);
    }
    CHECK(r.counts.frames == 43 && r.counts.bad_crc == 0);
    /* the largest frame passes, one more byte is refused by the writer */
    nwire = 0;
    CHECK(iwip_frame_write(put, NULL, 1, payload, IWIP_FRAME_MAX - IWIP_FRAME_CRC - 1, NULL, 0) > 0);
    CHECK(feed(&r, wire, nwire, out, &nout) == 1 && nout == IWIP_FRAME_MAX - IWIP_FRAME_CRC);
    nwire = 0;
    CHECK(iwip_frame_write(put, NULL, 1, payload, IWIP_FRAME_MAX - IWIP_FRAME_CRC, NULL, 0) == 0 && nwire == 0);
    /* overlong: dropped, counted, and the next frame decodes */
    {
        static uint8_t big[IWIP_FRAME_MAX + 10];
        memset(big, 'A', sizeof big);
        big[0] = IWIP_FRAME_END;
        big[sizeof big - 1] = IWIP_FRAME_END;
        CHECK(feed(&r, big, sizeof big, out, &nout) == 0 && r.counts.overlong == 1);
    }
    nwire = 0;
    iwip_frame_write(put, NULL, IWIP_FRAME_INFO, NULL, 0, NULL, 0);
    CHECK(feed(&r, wire, nwire, out, &nout) == 1 && nout == 1 && out[0] == IWIP_FRAME_INFO);
    /* bad escape (ESC 0x41, and ESC right before END) */
    {
        const uint8_t a[] = {IWIP_FRAME_END, 1, 2, IWIP_FRAME_ESC, 0x41, 3, 4, 5, 6, IWIP_FRAME_END};
        const uint8_t b[] = {IWIP_FRAME_END, 1, 2, 3, 4, 5, IWIP_FRAME_ESC, IWIP_FRAME_END};
        CHECK(feed(&r, a, sizeof a, out, &nout) == 0 && r.counts.bad_escape == 1);
        CHECK(feed(&r, b, sizeof b, out, &nout) == 0 && r.counts.bad_escape == 2);
    }
    /* truncated (shorter than kind + CRC) and a flipped bit (bad CRC) */
    {
        const uint8_t t[] = {IWIP_FRAME_END, 1, 2, 3, IWIP_FRAME_END, IWIP_FRAME_END};
        CHECK(feed(&r, t, sizeof t, out, &nout) == 0 && r.counts.truncated == 1);
        nwire = 0;
        iwip_frame_write(put, NULL, IWIP_FRAME_DATAGRAM, payload, 40, NULL, 0);
        for (i = 1; i + 1 < nwire; i++) {
            uint8_t save = wire[i];
            wire[i] ^= 0x01;
            if (wire[i] != IWIP_FRAME_END && wire[i] != IWIP_FRAME_ESC && save != IWIP_FRAME_ESC) {
                uint64_t before = r.counts.bad_crc + r.counts.bad_escape;
                CHECK(feed(&r, wire, nwire, out, &nout) == 0 && r.counts.bad_crc + r.counts.bad_escape == before + 1);
            }
            wire[i] = save;
        }
        CHECK(feed(&r, wire, nwire, out, &nout) == 1);
    }
    CHECK(r.counts.frames == 46); /* 43 round trips, the largest, INFO, the unflipped one */
}

static size_t unhex(const char *s, uint8_t *out)
{
    size_t n = 0;
    unsigned v;
    while (s[0] && s[1] && sscanf(s, "%2x", &v) == 1) {
        out[n++] = (uint8_t)v;
        s += 2;
    }
    return n;
}

static void test_drbg(void)
{
    /* NIST CAVP HMAC_DRBG.rsp, SHA-256, no prediction resistance, no reseed, COUNT = 1 (COUNT = 0 of
     * both additional-input variants is iwip_drbg_selftest's): instantiate, generate 128 bytes twice */
    uint8_t e[32], n[16], out[128], want[128];
    iwip_drbg d;
    CHECK(iwip_drbg_selftest() == 0);
    unhex("79737479ba4e7642a221fcfd1b820b134e9e3540a35bb48ffae29c20f5418ea3", e);
    unhex("3593259c092bef4129bc2c6c9e19f343", n);
    unhex("cf5ad5984f9e43917aa9087380dac46e410ddc8a7731859c84e9d0f31bd43655b924159413e2293b17610f211e09f770"
          "f172b8fb693a35b85d3b9e5e63b1dc252ac0e115002e9bedfb4b5b6fd43f33b8e0eafb2d072e1a6fee1f159df9b51e6c8da"
          "737e60d5032dd30544ec51558c6f080bdbdab1de8a939e961e06b5f1aca37",
          want);
    CHECK(iwip_drbg_instantiate(&d, e, sizeof e, n, sizeof n, NULL, 0) == 0);
    CHECK(iwip_drbg_generate(&d, out, sizeof out, NULL, 0) == 0);
    CHECK(iwip_drbg_generate(&d, out, sizeof out, NULL, 0) == 0);
    CHECK(memcmp(out, want, sizeof want) == 0);
    /* refusals: short entropy, oversized request, uninstantiated */
    CHECK(iwip_drbg_instantiate(&d, e, 31, n, sizeof n, NULL, 0) == -1);
    {
        static uint8_t huge[IWIP_DRBG_MAX_REQUEST + 1u];
        CHECK(iwip_drbg_generate(&d, huge, sizeof huge, NULL, 0) == -1);
    }
    iwip_drbg_wipe(&d);
    CHECK(iwip_drbg_generate(&d, out, 16, NULL, 0) == -1 && out[0] == 0 && out[15] == 0);
    CHECK(iwip_drbg_reseed(&d, e, sizeof e, NULL, 0) == -1);
    /* reseeding changes the stream */
    {
        uint8_t a[32], b[32];
        iwip_drbg d2;
        iwip_drbg_instantiate(&d, e, sizeof e, n, sizeof n, NULL, 0);
        iwip_drbg_instantiate(&d2, e, sizeof e, n, sizeof n, NULL, 0);
        CHECK(iwip_drbg_reseed(&d2, e, sizeof e, n, sizeof n) == 0);
        iwip_drbg_generate(&d, a, sizeof a, NULL, 0);
        iwip_drbg_generate(&d2, b, sizeof b, NULL, 0);
        CHECK(memcmp(a, b, sizeof a) != 0);
    }
}

int main(void)
{
    test_frames();
    test_drbg();
    printf("mcu_unit: %d checks, %d failures\n", checks, failures);
    return failures != 0;
}
