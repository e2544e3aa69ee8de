/* HMAC_DRBG with SHA-256 (NIST SP 800-90A Rev. 1, section 10.1.2), on the core's HMAC (sha256.h).
 *
 * The CSPRNG of a port without an OS (hal.h `random`): instantiated once from the board's entropy
 * source (a TRNG) with a nonce and a personalization string, then Generate for every nonce and
 * session id. No prediction resistance; reseed (from the TRNG) whenever the port can, and at the
 * latest after IWIP_DRBG_RESEED_INTERVAL requests (Generate refuses then). Security strength 256
 * bits: give at least 32 bytes of full entropy and a 16-byte nonce (or 48 bytes of entropy).
 * Checked against the NIST CAVP HMAC_DRBG.rsp vectors (tests/mcu_unit.c, and iwip_drbg_selftest
 * at every boot of the mps2 port, the health test of SP 800-90A 11.3).
 */
#ifndef IWIP_DRBG_H
#define IWIP_DRBG_H

#include <stddef.h>
#include <stdint.h>

#define IWIP_DRBG_MAX_REQUEST 65536u /* bytes per Generate (2^19 bits, Table 2) */
#define IWIP_DRBG_RESEED_INTERVAL (1ull << 48)
#define IWIP_DRBG_MIN_ENTROPY 32u /* bytes */

typedef struct {
    uint8_t K[32], V[32];
    uint64_t reseed_counter; /* 0: not instantiated */
} iwip_drbg;

/* Instantiate; 0 on success, -1 if entropy is shorter than IWIP_DRBG_MIN_ENTROPY (d untouched). */
int iwip_drbg_instantiate(iwip_drbg *d, const uint8_t *entropy, size_t ne, const uint8_t *nonce, size_t nn,
                          const uint8_t *pers, size_t np);
/* Reseed with fresh entropy (and optional additional input); 0 on success, -1 as above. */
int iwip_drbg_reseed(iwip_drbg *d, const uint8_t *entropy, size_t ne, const uint8_t *add, size_t na);
/* n pseudorandom bytes; 0 on success, -1 if not instantiated, n > IWIP_DRBG_MAX_REQUEST or a
 * reseed is required (out is then zeroed). */
int iwip_drbg_generate(iwip_drbg *d, uint8_t *out, size_t n, const uint8_t *add, size_t na);
/* Wipe the state (uninstantiate). */
void iwip_drbg_wipe(iwip_drbg *d);
/* Known-answer test on a scratch instance (two CAVP vectors); 0 if it passes. */
int iwip_drbg_selftest(void);

#endif
