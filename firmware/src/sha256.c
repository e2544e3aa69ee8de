/* SHA-256 (FIPS 180-4) and HMAC-SHA256 (RFC 2104). Portable C99, no allocation. */
#include "iwip/sha256.h"

#include <string.h>

static const uint32_t K256[64] = {
    0x428a2f98u, 0x71374491u, 0xb5c0fbcfu, 0xe9b5dba5u, 0x3956c25bu, 0x59f111f1u, 0x923f82a4u, 0xab1c5ed5u,
    0xd807aa98u, 0x12835b01u, 0x243185beu, 0x550c7dc3u, 0x72be5d74u, 0x80deb1feu, 0x9bdc06a7u, 0xc19bf174u,
    0xe49b69c1u, 0xefbe4786u, 0x0fc19dc6u, 0x240ca1ccu, 0x2de92c6fu, 0x4a7484aau, 0x5cb0a9dcu, 0x76f988dau,
    0x983e5152u, 0xa831c66du, 0xb00327c8u, 0xbf597fc7u, 0xc6e00bf3u, 0xd5a79147u, 0x06ca6351u, 0x14292967u,
    0x27b70a85u, 0x2e1b2138u, 0x4d2c6dfcu, 0x53380d13u, 0x650a7354u, 0x766a0abbu, 0x81c2c92eu, 0x92722c85u,
    0xa2bfe8a1u, 0xa81a664bu, 0xc24b8b70u, 0xc76c51a3u, 0xd192e819u, 0xd6990624u, 0xf40e3585u, 0x106aa070u,
    0x19a4c116u, 0x1e376c08u, 0x2748774cu, 0x34b0bcb5u, 0x391c0cb3u, 0x4ed8aa4au, 0x5b9cca4fu, 0x682e6ff3u,
    0x748f82eeu, 0x78a5636fu, 0x84c87814u, 0x8cc70208u, 0x90befffau, 0xa4506cebu, 0xbef9a3f7u, 0xc67178f2u,
};

#define ROR(x, n) (((x) >> (n)) | ((x) << (32 - (n))))

static void compress(uint32_t h[8], const uint8_t *p)
{
    uint32_t w[64], a, b, c, d, e, f, g, hh;
    int i;
    for (i = 0; i < 16; i++)
        w[i] = (uint32_t)p[4 * i] << 24 | (uint32_t)p[4 * i + 1] << 16 | (uint32_t)p[4 * i + 2] << 8 | p[4 * i + 3];
    for (i = 16; i < 64; i++) {
        uint32_t s0 = ROR(w[i - 15], 7) ^ ROR(w[i - 15], 18) ^ (w[i - 15] >> 3);
        uint32_t s1 = ROR(w[i - 2], 17) ^ ROR(w[i - 2], 19) ^ (w[i - 2] >> 10);
        w[i] = w[i - 16] + s0 + w[i - 7] + s1;
    }
    a = h[0]; b = h[1]; c = h[2]; d = h[3]; e = h[4]; f = h[5]; g = h[6]; hh = h[7];
    for (i = 0; i < 64; i++) {
        uint32_t t1 = hh + (ROR(e, 6) ^ ROR(e, 11) ^ ROR(e, 25)) + ((e & f) ^ (~e & g)) + K256[i] + w[i];
        uint32_t t2 = (ROR(a, 2) ^ ROR(a, 13) ^ ROR(a, 22)) + ((a & b) ^ (a & c) ^ (b & c));
        hh = g; g = f; f = e; e = d + t1; d = c; c = b; b = a; a = t1 + t2;
    }
    h[0] += a; h[1] += b; h[2] += c; h[3] += d; h[4] += e; h[5] += f; h[6] += g; h[7] += hh;
}

void iwip_sha256_init(iwip_sha256_ctx *c)
{
    static const uint32_t iv[8] = {0x6a09e667u, 0xbb67ae85u, 0x3c6ef372u, 0xa54ff53au,
                                   0x510e527fu, 0x9b05688cu, 0x1f83d9abu, 0x5be0cd19u};
    memcpy(c->h, iv, sizeof iv);
    c->len = 0;
    c->nbuf = 0;
}

void iwip_sha256_update(iwip_sha256_ctx *c, const void *data, size_t n)
{
    const uint8_t *p = (const uint8_t *)data;
    c->len += n;
    if (c->nbuf) {
        size_t take = IWIP_SHA256_BLOCK - c->nbuf;
        if (take > n)
            take = n;
        memcpy(c->buf + c->nbuf, p, take);
        c->nbuf += take;
        p += take;
        n -= take;
        if (c->nbuf < IWIP_SHA256_BLOCK)
            return;
        compress(c->h, c->buf);
        c->nbuf = 0;
    }
    while (n >= IWIP_SHA256_BLOCK) {
        compress(c->h, p);
        p += IWIP_SHA256_BLOCK;
        n -= IWIP_SHA256_BLOCK;
    }
    if (n) {
        memcpy(c->buf, p, n);
        c->nbuf = n;
    }
}

void iwip_sha256_final(iwip_sha256_ctx *c, uint8_t out[IWIP_SHA256_SIZE])
{
    uint64_t bits = c->len * 8u;
    int i;
    c->buf[c->nbuf++] = 0x80;
    if (c->nbuf > 56) {
        memset(c->buf + c->nbuf, 0, IWIP_SHA256_BLOCK - c->nbuf);
        compress(c->h, c->buf);
        c->nbuf = 0;
    }
    memset(c->buf + c->nbuf, 0, 56 - c->nbuf);
    for (i = 0; i < 8; i++)
        c->buf[56 + i] = (uint8_t)(bits >> (56 - 8 * i));
    compress(c->h, c->buf);
    for (i = 0; i < 8; i++) {
        out[4 * i] = (uint8_t)(c->h[i] >> 24);
        out[4 * i + 1] = (uint8_t)(c->h[i] >> 16);
        out[4 * i + 2] = (uint8_t)(c->h[i] >> 8);
        out[4 * i + 3] = (uint8_t)c->h[i];
    }
    iwip_wipe(c->h, sizeof c->h);
    c->len = 0;
    iwip_wipe(c->buf, sizeof c->buf);
}

void iwip_sha256(const void *data, size_t n, uint8_t out[IWIP_SHA256_SIZE])
{
    iwip_sha256_ctx c;
    iwip_sha256_init(&c);
    iwip_sha256_update(&c, data, n);
    iwip_sha256_final(&c, out);
}

void iwip_hmac_prepare(iwip_hmac_key *k, const uint8_t *key, size_t keylen)
{
    uint8_t block[IWIP_SHA256_BLOCK];
    size_t i;
    memset(block, 0, sizeof block);
    if (keylen > IWIP_SHA256_BLOCK)
        iwip_sha256(key, keylen, block); /* RFC 2104: K = H(K) for long keys */
    else if (keylen)
        memcpy(block, key, keylen);
    for (i = 0; i < sizeof block; i++)
        block[i] ^= 0x36;
    iwip_sha256_init(&k->inner);
    iwip_sha256_update(&k->inner, block, sizeof block);
    for (i = 0; i < sizeof block; i++)
        block[i] ^= 0x36 ^ 0x5c;
    iwip_sha256_init(&k->outer);
    iwip_sha256_update(&k->outer, block, sizeof block);
    iwip_wipe(block, sizeof block);
}

void iwip_hmac_2(const iwip_hmac_key *k, const void *a, size_t na, const void *b, size_t nb,
                 uint8_t *tag)
{
    iwip_sha256_ctx c = k->inner;
    uint8_t ih[IWIP_SHA256_SIZE];
    iwip_sha256_update(&c, a, na);
    if (nb)
        iwip_sha256_update(&c, b, nb);
    iwip_sha256_final(&c, ih);
    c = k->outer;
    iwip_sha256_update(&c, ih, sizeof ih);
    iwip_sha256_final(&c, tag);
    iwip_wipe(ih, sizeof ih);
}

void iwip_hmac(const uint8_t *key, size_t keylen, const void *data, size_t n, uint8_t tag[IWIP_SHA256_SIZE])
{
    iwip_hmac_key k;
    iwip_hmac_prepare(&k, key, keylen);
    iwip_hmac_2(&k, data, n, NULL, 0, tag);
    iwip_wipe(&k, sizeof k);
}

int iwip_ct_equal(const uint8_t *a, const uint8_t *b, size_t n)
{
    uint8_t d = 0;
    size_t i;
    for (i = 0; i < n; i++)
        d |= (uint8_t)(a[i] ^ b[i]);
    return d == 0;
}

void iwip_wipe(void *p, size_t n)
{
    volatile uint8_t *v = (volatile uint8_t *)p;
    while (n--)
        *v++ = 0;
}
