/* SHA-256 (FIPS 180-4) and HMAC-SHA256 (RFC 2104), for the IWGP bench core.
 *
 * No dynamic memory, no OS calls. Keys longer than the 64-byte block are hashed first, as
 * RFC 2104 requires (RFC 4231 cases 6 and 7 check that). iwip_hmac_key keeps the two
 * padded-key states so that a session key costs its pad compressions once per session,
 * not once per datagram.
 */
#ifndef IWIP_SHA256_H
#define IWIP_SHA256_H

#include <stddef.h>
#include <stdint.h>

#define IWIP_SHA256_SIZE 32
#define IWIP_SHA256_BLOCK 64

typedef struct {
    uint32_t h[8];
    uint64_t len;            /* bytes hashed so far */
    uint8_t buf[IWIP_SHA256_BLOCK];
    size_t nbuf;
} iwip_sha256_ctx;

void iwip_sha256_init(iwip_sha256_ctx *c);
void iwip_sha256_update(iwip_sha256_ctx *c, const void *data, size_t n);
void iwip_sha256_final(iwip_sha256_ctx *c, uint8_t out[IWIP_SHA256_SIZE]);
void iwip_sha256(const void *data, size_t n, uint8_t out[IWIP_SHA256_SIZE]);

/* A key prepared for HMAC: the SHA-256 states after the inner and the outer padded key block. */
typedef struct {
    iwip_sha256_ctx inner, outer;
} iwip_hmac_key;

void iwip_hmac_prepare(iwip_hmac_key *k, const uint8_t *key, size_t keylen);
/* tag = HMAC(key, a || b); b may be NULL with nb = 0. */
void iwip_hmac_2(const iwip_hmac_key *k, const void *a, size_t na, const void *b, size_t nb, uint8_t *tag);
void iwip_hmac(const uint8_t *key, size_t keylen, const void *data, size_t n, uint8_t tag[IWIP_SHA256_SIZE]);
/* Constant-time comparison: 1 if equal. */
int iwip_ct_equal(const uint8_t *a, const uint8_t *b, size_t n);
/* Overwrite memory in a way the compiler does not remove (key material). */
void iwip_wipe(void *p, size_t n);

#endif
