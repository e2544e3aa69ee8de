/* HMAC_DRBG, SHA-256 (SP 800-90A Rev. 1, 10.1.2). No malloc, no OS calls. */
#include "iwip/drbg.h"

#include <string.h>

#include "iwip/sha256.h"

/* HMAC(K, V || [sep] || p1 || p2 || p3) -> out; sep < 0: none (the V = HMAC(K, V) steps). */
static void hmac_parts(const uint8_t K[32], const uint8_t V[32], int sep, const uint8_t *p1, size_t n1,
                       const uint8_t *p2, size_t n2, const uint8_t *p3, size_t n3, uint8_t out[32])
{
    iwip_hmac_key k;
    iwip_sha256_ctx c;
    uint8_t inner[IWIP_SHA256_SIZE], s = (uint8_t)sep;
    iwip_hmac_prepare(&k, K, 32);
    c = k.inner;
    iwip_sha256_update(&c, V, 32);
    if (sep >= 0)
        iwip_sha256_update(&c, &s, 1);
    if (n1)
        iwip_sha256_update(&c, p1, n1);
    if (n2)
        iwip_sha256_update(&c, p2, n2);
    if (n3)
        iwip_sha256_update(&c, p3, n3);
    iwip_sha256_final(&c, inner);
    c = k.outer;
    iwip_sha256_update(&c, inner, sizeof inner);
    iwip_sha256_final(&c, out);
    iwip_wipe(&k, sizeof k);
    iwip_wipe(&c, sizeof c);
    iwip_wipe(inner, sizeof inner);
}

/* HMAC_DRBG_Update (10.1.2.2) with provided_data = p1 || p2 || p3. */
static void update(iwip_drbg *d, const uint8_t *p1, size_t n1, const uint8_t *p2, size_t n2, const uint8_t *p3,
                   size_t n3)
{
    hmac_parts(d->K, d->V, 0x00, p1, n1, p2, n2, p3, n3, d->K);
    hmac_parts(d->K, d->V, -1, NULL, 0, NULL, 0, NULL, 0, d->V);
    if (n1 + n2 + n3 == 0)
        return;
    hmac_parts(d->K, d->V, 0x01, p1, n1, p2, n2, p3, n3, d->K);
    hmac_parts(d->K, d->V, -1, NULL, 0, NULL, 0, NULL, 0, d->V);
}

int iwip_drbg_instantiate(iwip_drbg *d, const uint8_t *entropy, size_t ne, const uint8_t *nonce, size_t nn,
                          const uint8_t *pers, size_t np)
{
    if (!entropy || ne < IWIP_DRBG_MIN_ENTROPY)
        return -1;
    memset(d->K, 0x00, sizeof d->K);
    memset(d->V, 0x01, sizeof d->V);
    update(d, entropy, ne, nonce, nonce ? nn : 0, pers, pers ? np : 0);
    d->reseed_counter = 1;
    return 0;
}

int iwip_drbg_reseed(iwip_drbg *d, const uint8_t *entropy, size_t ne, const uint8_t *add, size_t na)
{
    if (!d->reseed_counter || !entropy || ne < IWIP_DRBG_MIN_ENTROPY)
        return -1;
    update(d, entropy, ne, add, add ? na : 0, NULL, 0);
    d->reseed_counter = 1;
    return 0;
}

int iwip_drbg_generate(iwip_drbg *d, uint8_t *out, size_t n, const uint8_t *add, size_t na)
{
    size_t done = 0;
    if (!add)
        na = 0;
    if (!d->reseed_counter || n > IWIP_DRBG_MAX_REQUEST || d->reseed_counter > IWIP_DRBG_RESEED_INTERVAL) {
        memset(out, 0, n);
        return -1;
    }
    if (na)
        update(d, add, na, NULL, 0, NULL, 0);
    while (done < n) {
        size_t k = n - done < 32 ? n - done : 32;
        hmac_parts(d->K, d->V, -1, NULL, 0, NULL, 0, NULL, 0, d->V);
        memcpy(out + done, d->V, k);
        done += k;
    }
    update(d, add, na, NULL, 0, NULL, 0);
    d->reseed_counter++;
    return 0;
}

void iwip_drbg_wipe(iwip_drbg *d)
{
    iwip_wipe(d, sizeof *d);
}

static int hexval(char c)
{
    return c >= '0' && c <= '9' ? c - '0' : c >= 'a' && c <= 'f' ? c - 'a' + 10 : -1;
}

static size_t unhex(const char *s, uint8_t *out)
{
    size_t n = 0;
    while (s[0] && s[1]) {
        out[n++] = (uint8_t)(hexval(s[0]) << 4 | hexval(s[1]));
        s += 2;
    }
    return n;
}

/* NIST CAVP drbgvectors_no_reseed, HMAC_DRBG.rsp, [SHA-256] [PredictionResistance = False]
 * [EntropyInputLen = 256] [NonceLen = 128] [PersonalizationStringLen = 0] [ReturnedBitsLen = 1024]:
 * COUNT = 0 of [AdditionalInputLen = 0] and COUNT = 0 of [AdditionalInputLen = 256]. Instantiate,
 * Generate twice (with the two additional inputs), the second output is ReturnedBits. */
static const char *const KAT[2][5] = {
    {"ca851911349384bffe89de1cbdc46e6831e44d34a4fb935ee285dd14b71a7488", "659ba96c601dc69fc902940805ec0ca8", "",
     "",
     "e528e9abf2dece54d47c7e75e5fe302149f817ea9fb4bee6f4199697d04d5b89d54fbb978a15b5c443c9ec21036d2460b6f73eba"
     "d0dc2aba6e624abf07745bc107694bb7547bb0995f70de25d6b29e2d3011bb19d27676c07162c8b5ccde0668961df86803482cb3"
     "7ed6d5c0bb8d50cf1f50d476aa0458bdaba806f48be9dcb8"},
    {"d3cc4d1acf3dde0c4bd2290d262337042dc632948223d3a2eaab87da44295fbd", "0109b0e729f457328aa18569a9224921",
     "3c311848183c9a212a26f27f8c6647e40375e466a0857cc39c4e47575d53f1f6",
     "fcb9abd19ccfbccef88c9c39bfb3dd7b1c12266c9808992e305bc3cff566e4e4",
     "9c7b758b212cd0fcecd5daa489821712e3cdea4467b560ef5ddc24ab47749a1f1ffdbbb118f4e62fcfca3371b8fbfc5b0646b83e"
     "06bfbbab5fac30ea09ea2bc76f1ea568c9be0444b2cc90517b20ca825f2d0eccd88e7175538b85d90ab390183ca6395535d34473"
     "af6b5a5b88f5a59ee7561573337ea819da0dcc3573a22974"},
};

int iwip_drbg_selftest(void)
{
    int i, bad = 0;
    for (i = 0; i < 2; i++) {
        uint8_t e[32], nonce[16], a1[32], a2[32], want[128], got[128];
        iwip_drbg d;
        size_t ne = unhex(KAT[i][0], e), nn = unhex(KAT[i][1], nonce), n1 = unhex(KAT[i][2], a1),
               n2 = unhex(KAT[i][3], a2);
        unhex(KAT[i][4], want);
        if (iwip_drbg_instantiate(&d, e, ne, nonce, nn, NULL, 0) != 0 ||
            iwip_drbg_generate(&d, got, sizeof got, a1, n1) != 0 || iwip_drbg_generate(&d, got, sizeof got, a2, n2) != 0 ||
            memcmp(got, want, sizeof want) != 0)
            bad = 1;
        iwip_drbg_wipe(&d);
    }
    return bad ? -1 : 0;
}
