/* C unit tests of the bench core: SHA-256/HMAC vectors (FIPS 180-4, RFC 4231), the spec's
 * IWGP/3 test vectors, the parser's edge cases, the replay rules, sessions, bounds, the clamp,
 * the FAULT latch and the real-time watchdog, on a fake HAL with a fake clock.
 * Built with -fsanitize=address,undefined by `make check`; exit status = number of failures. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "iwip/bench.h"
#include "iwip/plant.h"
#include "iwip/sha256.h"
#include "keyfile.h"

static int failures, checks;
#define CHECK(cond)                                                                                   \
    do {                                                                                              \
        checks++;                                                                                     \
        if (!(cond)) {                                                                                \
            failures++;                                                                               \
            fprintf(stderr, "%s:%d: check failed: %s\n", __FILE__, __LINE__, #cond);                  \
        }                                                                                             \
    } while (0)

static size_t unhex(const char *h, uint8_t *out)
{
    size_t n = 0;
    while (h[0] && h[1]) {
        unsigned v;
        if (h[0] == ' ') {
            h++;
            continue;
        }
        sscanf(h, "%2x", &v);
        out[n++] = (uint8_t)v;
        h += 2;
    }
    return n;
}

static int eq_hex(const uint8_t *got, const char *want_hex)
{
    uint8_t w[256];
    size_t n = unhex(want_hex, w);
    return memcmp(got, w, n) == 0;
}

/* ---------------------------------------------------------------- SHA-256 / HMAC */

static void test_sha256(void)
{
    uint8_t h[32], *big;
    iwip_sha256_ctx c;
    size_t i;
    iwip_sha256("", 0, h);
    CHECK(eq_hex(h, "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855"));
    iwip_sha256("abc", 3, h);
    CHECK(eq_hex(h, "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"));
    iwip_sha256("abcdbcdecdefdefgefghfghighijhijkijkljklmklmnlmnomnopnopq", 56, h);
    CHECK(eq_hex(h, "248d6a61d20638b8e5c026930c3e6039a33ce45964ff2167f6ecedd419db06c1"));
    /* one million 'a', fed in odd pieces to exercise the buffering */
    big = calloc(1000000, 1);
    memset(big, 'a', 1000000);
    iwip_sha256_init(&c);
    for (i = 0; i < 1000000;) {
        size_t k = (i * 7 + 13) % 333 + 1;
        if (i + k > 1000000)
            k = 1000000 - i;
        iwip_sha256_update(&c, big + i, k);
        i += k;
    }
    iwip_sha256_final(&c, h);
    CHECK(eq_hex(h, "cdc76e5c9914fb9281a1c7e284d73e67f1809a48a497200e046d39ccc7112cd0"));
    free(big);
}

static void test_rfc4231(void)
{
    struct {
        const char *key, *data, *tag;
        size_t taglen;
    } v[7];
    uint8_t key[200], data[200], tag[32];
    size_t i, kl, dl;
    char k3[400], d3[400], k6[400];
    /* case 3/4/6/7 keys and data built from their repetitive definitions */
    memset(k3, 0, sizeof k3);
    for (i = 0; i < 20; i++)
        strcat(k3, "aa");
    memset(d3, 0, sizeof d3);
    for (i = 0; i < 50; i++)
        strcat(d3, "dd");
    memset(k6, 0, sizeof k6);
    for (i = 0; i < 131; i++)
        strcat(k6, "aa");
    v[0].key = "0b0b0b0b0b0b0b0b0b0b0b0b0b0b0b0b0b0b0b0b";
    v[0].data = "4869205468657265";
    v[0].tag = "b0344c61d8db38535ca8afceaf0bf12b881dc200c9833da726e9376c2e32cff7";
    v[1].key = "4a656665";
    v[1].data = "7768617420646f2079612077616e7420666f72206e6f7468696e673f";
    v[1].tag = "5bdcc146bf60754e6a042426089575c75a003f089d2739839dec58b964ec3843";
    v[2].key = k3;
    v[2].data = d3;
    v[2].tag = "773ea91e36800e46854db8ebd09181a72959098b3ef8c122d9635514ced565fe";
    v[3].key = "0102030405060708090a0b0c0d0e0f10111213141516171819";
    v[3].data = "cdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcdcd";
    v[3].tag = "82558a389a443c0ea4cc819899f2083a85f0faa3e578f8077a2e3ff46729665b";
    v[4].key = "0c0c0c0c0c0c0c0c0c0c0c0c0c0c0c0c0c0c0c0c";
    v[4].data = "546573742057697468205472756e636174696f6e";
    v[4].tag = "a3b6167473100ee06e0c796c2955552b"; /* truncated to 128 bits */
    v[5].key = k6;
    v[5].data = "54657374205573696e67204c6172676572205468616e20426c6f636b2d53697a65204b6579202d2048617368204b6579204669727374";
    v[5].tag = "60e431591ee0b67f0d8a26aacbf5b77f8e0bc6213728c5140546040f0ee37f54";
    v[6].key = k6;
    v[6].data = "5468697320697320612074657374207573696e672061206c6172676572207468616e20626c6f636b2d73697a65206b657920616e642061206c6172676572207468616e20626c6f636b2d73697a6520646174612e20546865206b6579206e6565647320746f20626520686173686564206265666f7265206265696e6720757365642062792074686520484d414320616c676f726974686d2e";
    v[6].tag = "9b09ffa71b942fcb27635fbcd5b0e944bfdc63644f0713938a7f51535c3a35e2";
    for (i = 0; i < 7; i++) {
        iwip_hmac_key hk;
        uint8_t tag2[32];
        kl = unhex(v[i].key, key);
        dl = unhex(v[i].data, data);
        iwip_hmac(key, kl, data, dl, tag);
        CHECK(eq_hex(tag, v[i].tag));
        /* the prepared-key path, message split in two parts, gives the same tag */
        iwip_hmac_prepare(&hk, key, kl);
        iwip_hmac_2(&hk, data, dl / 3, data + dl / 3, dl - dl / 3, tag2);
        CHECK(memcmp(tag, tag2, 32) == 0);
        if (i == 4) /* the full tag of case 5 differs from a wrong key */
            CHECK(!eq_hex(tag, "a3b6167473100ee06e0c796c2955552c"));
    }
    CHECK(iwip_ct_equal((const uint8_t *)"abcd", (const uint8_t *)"abcd", 4));
    CHECK(!iwip_ct_equal((const uint8_t *)"abcd", (const uint8_t *)"abce", 4));
}

/* ---------------------------------------------------------------- fake HAL */

#define MAXOUT 64
typedef struct {
    uint64_t now;
    double tau, d1, d2, x[4];
    double applied[4096]; /* torque in force for each advance() */
    int nadv;
    uint8_t out[MAXOUT][IWGP_MAX_SIZE];
    size_t outn[MAXOUT];
    int nout;
    uint32_t rnd;
    int prepared_cfg, activations;
    double prep_y0[4];
} fake;

static fake F;

static uint64_t f_now(void *c) { return ((fake *)c)->now; }
static int f_prepare(void *c, const iwip_plant_config *cfg, const double x0[4], double y0[4], char *err, size_t n)
{
    fake *f = (fake *)c;
    if (cfg && iwip_plant_validate(cfg, x0, err, n) != 0)
        return -1;
    memcpy(y0, f->prep_y0, sizeof f->prep_y0);
    if (cfg) {
        y0[0] = x0[0];
        f->prepared_cfg = 1;
    }
    return cfg ? 1 : 0;
}
static void f_activate(void *c) { ((fake *)c)->activations++; }
static void f_apply(void *c, double tau, double d1, double d2)
{
    fake *f = (fake *)c;
    f->tau = tau;
    f->d1 = d1;
    f->d2 = d2;
}
static int f_advance(void *c, double h)
{
    fake *f = (fake *)c;
    if (f->nadv < 4096)
        f->applied[f->nadv++] = f->tau;
    f->x[0] += f->tau * h;
    if (f->d1 == 900.0) /* the fake state overflows for this one push */
        f->x[1] = INFINITY;
    return 0;
}
static void f_read(void *c, double y[4]) { memcpy(y, ((fake *)c)->x, 4 * sizeof(double)); }
static int f_random(void *c, uint8_t *b, size_t n)
{
    fake *f = (fake *)c;
    while (n--) {
        f->rnd = f->rnd * 1103515245u + 12345u;
        *b++ = (uint8_t)(f->rnd >> 16);
    }
    return 0;
}
static void f_send(void *c, const uint8_t *d, size_t n, const iwip_addr *to)
{
    fake *f = (fake *)c;
    (void)to;
    if (f->nout < MAXOUT && n <= IWGP_MAX_SIZE) {
        memcpy(f->out[f->nout], d, n);
        f->outn[f->nout++] = n;
    }
}

static iwip_hal HAL = {&F, f_prepare, f_activate, f_apply, f_advance, f_read, f_now, f_random, f_send, NULL};
static iwip_bench B;
static const uint8_t KEY[32] = {0,  1,  2,  3,  4,  5,  6,  7,  8,  9,  10, 11, 12, 13, 14, 15,
                                16, 17, 18, 19, 20, 21, 22, 23, 24, 25, 26, 27, 28, 29, 30, 31};
static iwip_addr PEER = {6, {127, 0, 0, 1, 0x12, 0x34}}, OTHER = {6, {127, 0, 0, 1, 0x55, 0x66}};

static void reset(uint8_t modes)
{
    iwip_bench_config c;
    memset(&F, 0, sizeof F);
    F.now = 1000000;
    iwip_bench_default_config(&c);
    c.modes = modes;
    iwip_bench_init(&B, &c, &HAL, KEY, sizeof KEY);
}

static uint64_t cnt(enum iwip_counter c) { return B.counts[c]; }

/* ---------------------------------------------------------------- a minimal client, from the spec */

typedef struct {
    uint8_t nonce[16];
    uint32_t session, seq;
    iwip_hmac_key c2b, b2c;
} client;

static void put_tag(const uint8_t *key, size_t kl, uint8_t *d, size_t n)
{
    iwip_hmac(key, kl, d, n - 32, d + n - 32);
}

static void ctag(const iwip_hmac_key *k, uint8_t *d, size_t n) { iwip_hmac_2(k, d, n - 32, NULL, 0, d + n - 32); }

/* a HELLO; with cookie != NULL it echoes a COOKIE's time and MAC (hflags bit 1, R23a) */
static size_t make_hello_c(uint8_t *d, const uint8_t nonce[16], unsigned mode, const double *f15, const uint32_t *u4,
                           const uint8_t *key, uint64_t ctime, const uint8_t *cookie)
{
    int i;
    memset(d, 0, IWGP_SIZE_HELLO);
    iwgp_put_header(d, IWGP_HELLO, 0, 0);
    memcpy(d + 16, nonce, 16);
    d[32] = (uint8_t)mode;
    d[33] = (uint8_t)((f15 ? 1 : 0) | (cookie ? 2 : 0));
    if (cookie) {
        iwgp_put_u64(d + 180, ctime);
        memcpy(d + 188, cookie, 16);
    }
    iwgp_put_f64(d + 36, 1e-3);
    for (i = 0; f15 && i < 15; i++)
        iwgp_put_f64(d + 44 + 8 * i, f15[i]);
    for (i = 0; u4 && i < 4; i++)
        iwgp_put_u32(d + 164 + 4 * i, u4[i]);
    put_tag(key, 32, d, IWGP_SIZE_HELLO);
    return IWGP_SIZE_HELLO;
}

static size_t make_hello(uint8_t *d, const uint8_t nonce[16], unsigned mode, const double *f15, const uint32_t *u4,
                         const uint8_t *key)
{
    return make_hello_c(d, nonce, mode, f15, u4, key, 0, NULL);
}

/* the COOKIE of the last answer (F.out[0]): 1 if it is one, verified with K and echoing nonce */
static uint8_t last_cookie[16];
static uint64_t last_cookie_time;
static int got_cookie(const uint8_t nonce[16])
{
    uint8_t tag[32];
    const uint8_t *k = F.out[0];
    if (F.nout != 1 || F.outn[0] != IWGP_SIZE_COOKIE || k[5] != IWGP_COOKIE)
        return 0;
    iwip_hmac(KEY, 32, k, IWGP_SIZE_COOKIE - 32, tag);
    if (memcmp(tag, k + IWGP_SIZE_COOKIE - 32, 32) || memcmp(k + 16, nonce, 16))
        return 0;
    last_cookie_time = iwgp_get_u64(k + 32);
    memcpy(last_cookie, k + 40, 16);
    return 1;
}
static void derive_c(const uint8_t *key, const char *label, const uint8_t *nc, const uint8_t *nb, uint32_t sid,
                     iwip_hmac_key *out)
{
    uint8_t m[64], ks[32];
    size_t l = strlen(label);
    memcpy(m, label, l);
    memcpy(m + l, nc, 16);
    memcpy(m + l + 16, nb, 16);
    iwgp_put_u32(m + l + 32, sid);
    iwip_hmac(key, 32, m, l + 36, ks);
    iwip_hmac_prepare(out, ks, 32);
}

/* handshake: returns 0 on success; the session stays pending until the first datagram */
static int connect_(client *c, unsigned mode, const double *f15, const uint32_t *u4)
{
    uint8_t d[IWGP_MAX_SIZE], tag[32];
    const uint8_t *a;
    int i;
    for (i = 0; i < 16; i++)
        c->nonce[i] = (uint8_t)(rand() & 0xff);
    F.nout = 0;
    iwip_bench_receive(&B, d, make_hello(d, c->nonce, mode, f15, u4, KEY), &PEER, F.now);
    if (!got_cookie(c->nonce)) /* R23a: no state for a HELLO without a cookie */
        return -4;
    F.now += 10; /* a later cookie than any pending session's (R23b) */
    F.nout = 0;
    iwip_bench_receive(&B, d, make_hello_c(d, c->nonce, mode, f15, u4, KEY, last_cookie_time, last_cookie), &PEER,
                       F.now);
    if (F.nout != 1 || F.outn[0] != IWGP_SIZE_HELLO_ACK)
        return -1;
    a = F.out[0];
    iwip_hmac(KEY, 32, a, IWGP_SIZE_HELLO_ACK - 32, tag);
    if (memcmp(tag, a + IWGP_SIZE_HELLO_ACK - 32, 32) || memcmp(a + 16, c->nonce, 16) || a[48] != mode)
        return -2;
    c->session = iwgp_get_u32(a + 8);
    c->seq = 0;
    derive_c(KEY, "IWGP/3 c2b", c->nonce, a + 32, c->session, &c->c2b);
    derive_c(KEY, "IWGP/3 b2c", c->nonce, a + 32, c->session, &c->b2c);
    return c->session ? 0 : -3;
}

static double basis_override = -1.0;
static size_t make_command(const client *c, uint8_t *d, uint32_t seq, double t, double h, double tau, double d1,
                           double d2)
{
    memset(d, 0, IWGP_SIZE_COMMAND);
    iwgp_put_header(d, IWGP_COMMAND, c->session, seq);
    iwgp_put_f64(d + 16, t);
    iwgp_put_f64(d + 24, h);
    iwgp_put_f64(d + 32, tau);
    iwgp_put_f64(d + 40, d1);
    iwgp_put_f64(d + 48, d2);
    /* the basis (R44): the latest sample of this session unless a test sets basis_override >= 0 */
    iwgp_put_f64(d + 56, !(basis_override < 0.0) ? basis_override
                                                : (B.active.used && B.active.id == c->session ? B.active.bench_time : 0.0));
    ctag(&c->c2b, d, IWGP_SIZE_COMMAND);
    return IWGP_SIZE_COMMAND;
}

/* send a COMMAND, return the REPLY's status (or -1 if no single verified REPLY came) */
static long command(client *c, uint32_t seq, double t, double h, double tau, double d1, double d2, double y[4],
                    double *tau_applied)
{
    uint8_t d[IWGP_MAX_SIZE], tag[32];
    const uint8_t *r;
    F.nout = 0;
    iwip_bench_receive(&B, d, make_command(c, d, seq, t, h, tau, d1, d2), &PEER, F.now);
    /* one REPLY, after a BYE TAKEN_OVER to the previous session's peer if this confirmed a new session */
    if (F.nout < 1 || F.nout > 2 || F.outn[F.nout - 1] != IWGP_SIZE_REPLY ||
        (F.nout == 2 && (F.outn[0] != IWGP_SIZE_BYE || iwgp_get_u32(F.out[0] + 16) != IWIP_BYE_TAKEN_OVER)))
        return -1;
    r = F.out[F.nout - 1];
    iwip_hmac_2(&c->b2c, r, IWGP_SIZE_REPLY - 32, NULL, 0, tag);
    if (memcmp(tag, r + IWGP_SIZE_REPLY - 32, 32) || iwgp_get_u32(r + 16) != seq)
        return -2;
    if (y) {
        y[0] = iwgp_get_f64(r + 32);
        y[2] = iwgp_get_f64(r + 40);
        y[1] = iwgp_get_f64(r + 48);
        y[3] = iwgp_get_f64(r + 56);
    }
    if (tau_applied)
        *tau_applied = iwgp_get_f64(r + 64);
    return (long)iwgp_get_u32(r + 20);
}

/* ---------------------------------------------------------------- parser edge cases */

static void test_parser(void)
{
    uint8_t d[300];
    size_t n;
    uint64_t before;
    reset(3);
    iwip_bench_receive(&B, d, 0, &PEER, F.now);
    memcpy(d, "IWGP", 4);
    iwip_bench_receive(&B, d, 15, &PEER, F.now);
    CHECK(cnt(IWIP_C_REJ_TRUNCATED) == 2);
    memset(d, 0, sizeof d);
    memcpy(d, "IWGQ", 4);
    iwip_bench_receive(&B, d, 88, &PEER, F.now);
    CHECK(cnt(IWIP_C_REJ_BAD_MAGIC) == 1);
    iwgp_put_header(d, IWGP_COMMAND, 0, 1);
    d[4] = 1; /* IWGP/1 is refused */
    iwip_bench_receive(&B, d, 88, &PEER, F.now);
    d[4] = 4;
    iwip_bench_receive(&B, d, 88, &PEER, F.now);
    d[4] = 2; /* IWGP/2 too (R3) */
    iwip_bench_receive(&B, d, 88, &PEER, F.now);
    CHECK(cnt(IWIP_C_REJ_BAD_VERSION) == 3);
    iwgp_put_header(d, 0, 0, 1);
    iwip_bench_receive(&B, d, 88, &PEER, F.now);
    iwgp_put_header(d, 9, 0, 1);
    iwip_bench_receive(&B, d, 88, &PEER, F.now);
    iwgp_put_header(d, 255, 0, 1);
    iwip_bench_receive(&B, d, 88, &PEER, F.now);
    CHECK(cnt(IWIP_C_REJ_BAD_TYPE) == 3);
    /* every length but the exact one is truncated / oversized, for every type */
    for (n = 16; n <= IWGP_MAX_SIZE + 1; n++) {
        unsigned t;
        for (t = 1; t <= 8; t++) {
            iwgp_put_header(d, t, 0, 1);
            before = cnt(IWIP_C_REJ_TRUNCATED) + cnt(IWIP_C_REJ_OVERSIZED);
            iwip_bench_receive(&B, d, n, &PEER, F.now);
            if (n != iwgp_size(t))
                CHECK(cnt(IWIP_C_REJ_TRUNCATED) + cnt(IWIP_C_REJ_OVERSIZED) == before + 1);
        }
    }
    /* the bench never accepts what only a bench sends */
    before = cnt(IWIP_C_REJ_UNEXPECTED);
    iwgp_put_header(d, IWGP_HELLO_ACK, 0, 0);
    iwip_bench_receive(&B, d, IWGP_SIZE_HELLO_ACK, &PEER, F.now);
    iwgp_put_header(d, IWGP_REPLY, 0, 1);
    iwip_bench_receive(&B, d, IWGP_SIZE_REPLY, &PEER, F.now);
    iwgp_put_header(d, IWGP_ERROR, 0, 0);
    iwip_bench_receive(&B, d, IWGP_SIZE_ERROR, &PEER, F.now);
    iwgp_put_header(d, IWGP_COOKIE, 0, 0);
    iwip_bench_receive(&B, d, IWGP_SIZE_COOKIE, &PEER, F.now);
    CHECK(cnt(IWIP_C_REJ_UNEXPECTED) == before + 4);
    /* in-session types without a session */
    iwgp_put_header(d, IWGP_COMMAND, 0x1234, 1);
    iwip_bench_receive(&B, d, IWGP_SIZE_COMMAND, &PEER, F.now);
    CHECK(cnt(IWIP_C_REJ_SESSION) >= 1);
    CHECK(iwip_bench_accepted(&B) == 0);
    CHECK(F.nadv == 0);
    for (n = 0; n < (size_t)F.nout; n++) /* only AUTH advisories for the well-formed bad-tag HELLOs */
        CHECK(F.outn[n] == IWGP_SIZE_ERROR && iwgp_get_u32(F.out[n] + 16) == IWGP_ERR_AUTH);
}

/* ---------------------------------------------------------------- sessions and replay rules */

static void test_wrong_key_and_advisory(void)
{
    uint8_t d[IWGP_MAX_SIZE], bad[32], nonce[16] = {1}, z[32] = {0};
    iwip_addr src;
    int i;
    reset(3);
    memcpy(bad, KEY, 32);
    bad[0] ^= 1;
    for (i = 0; i < 25; i++)
        iwip_bench_receive(&B, d, make_hello(d, nonce, 0, NULL, NULL, bad), &PEER, F.now);
    CHECK(cnt(IWIP_C_REJ_AUTH) == 25);
    CHECK(F.nout == 1); /* R33: one per 100 ms per source */
    CHECK(F.outn[0] == IWGP_SIZE_ERROR && F.out[0][5] == IWGP_ERROR);
    CHECK(iwgp_get_u32(F.out[0] + 8) == 0 && iwgp_get_u32(F.out[0] + 12) == 0);
    CHECK(iwgp_get_u32(F.out[0] + 16) == IWGP_ERR_AUTH);
    CHECK(memcmp(F.out[0] + 24, nonce, 16) == 0);                      /* bound to the HELLO's nonce */
    CHECK(memcmp(F.out[0] + IWGP_SIZE_ERROR - 32, z, 32) == 0);        /* zero tag */
    CHECK(F.nadv == 0 && iwip_bench_accepted(&B) == 0 && !B.active.used && !B.pending.used);
    F.now += 100000;
    iwip_bench_receive(&B, d, make_hello(d, nonce, 0, NULL, NULL, bad), &PEER, F.now);
    CHECK(F.nout == 2);
    /* 300 other sources within one second: at most 100 in total */
    F.now += 1000000;
    F.nout = 0;
    for (i = 0; i < 300; i++) {
        src = PEER;
        src.b[4] = (uint8_t)(i >> 8);
        src.b[5] = (uint8_t)i;
        src.b[3] = 9;
        if (i % 10 == 0)
            F.now += 5000;
        iwip_bench_receive(&B, d, make_hello(d, nonce, 0, NULL, NULL, bad), &src, F.now);
    }
    CHECK(cnt(IWIP_C_ADVISORY_SENT) <= 2 + 100 && cnt(IWIP_C_ADVISORY_SENT) >= 2 + 32);
    CHECK(cnt(IWIP_C_ADVISORY_SENT) + cnt(IWIP_C_ADVISORY_SUPPRESSED) == cnt(IWIP_C_REJ_AUTH));
}

static void test_lockstep_session(void)
{
    client c;
    uint8_t d[IWGP_MAX_SIZE], cached[IWGP_SIZE_REPLY];
    double y[4], ta;
    long st;
    int i;
    uint64_t auth0;
    reset(3);
    CHECK(connect_(&c, IWGP_LOCKSTEP, NULL, NULL) == 0);
    CHECK(B.pending.used && !B.active.used && F.activations == 0);
    CHECK(iwgp_get_f64(F.out[0] + 76) == 1.0); /* max_step in the HELLO_ACK */
    st = command(&c, 1, 0.0, 1e-3, 0.25, 0, 0, y, &ta);
    CHECK(st == 0 && ta == 0.25 && B.active.used && !B.pending.used && F.activations == 1);
    CHECK(F.nadv == 1 && F.applied[0] == 0.25);
    memcpy(cached, F.out[0], IWGP_SIZE_REPLY);
    /* retransmission: same bytes, no step (R38) */
    F.nout = 0;
    iwip_bench_receive(&B, d, make_command(&c, d, 1, 0.0, 1e-3, 0.25, 0, 0), &PEER, F.now);
    CHECK(F.nout == 1 && memcmp(F.out[0], cached, IWGP_SIZE_REPLY) == 0 && F.nadv == 1);
    CHECK(cnt(IWIP_C_RETX_REPLY) == 1);
    /* the same datagram from another address is a replay */
    F.nout = 0;
    iwip_bench_receive(&B, d, IWGP_SIZE_COMMAND, &OTHER, F.now);
    CHECK(F.nout == 0 && cnt(IWIP_C_REJ_REPLAYED) == 1);
    /* a gap (a lost heartbeat took seq 2) is fine: accept iff seq > highest (R37) */
    CHECK(command(&c, 3, 1e-3, 1e-3, 0.5, 0, 0, y, NULL) == 0);
    CHECK(F.nadv == 2);
    /* older: unseen inside the window -> out_of_order; seen -> duplicate; >= 64 below -> replayed */
    F.nout = 0;
    iwip_bench_receive(&B, d, make_command(&c, d, 2, 0, 1e-3, 0, 0, 0), &PEER, F.now);
    CHECK(cnt(IWIP_C_REJ_OUT_OF_ORDER) == 1);
    iwip_bench_receive(&B, d, make_command(&c, d, 1, 0, 1e-3, 0, 0, 0), &PEER, F.now);
    CHECK(cnt(IWIP_C_REJ_DUPLICATE) == 1 && F.nout == 0 && F.nadv == 2);
    CHECK(command(&c, 200, 2e-3, 1e-3, 0.5, 0, 0, y, NULL) == 0); /* a jump > 64 resets the bitmap */
    iwip_bench_receive(&B, d, make_command(&c, d, 100, 0, 1e-3, 0, 0, 0), &PEER, F.now);
    CHECK(cnt(IWIP_C_REJ_REPLAYED) == 2);
    iwip_bench_receive(&B, d, make_command(&c, d, 199, 0, 1e-3, 0, 0, 0), &PEER, F.now);
    CHECK(cnt(IWIP_C_REJ_OUT_OF_ORDER) == 2);
    iwip_bench_receive(&B, d, make_command(&c, d, 0, 0, 1e-3, 0, 0, 0), &PEER, F.now);
    CHECK(cnt(IWIP_C_REJ_REPLAYED) == 3); /* seq 0 is never accepted (R36) */
    /* a bit flip anywhere but the session id: auth */
    auth0 = cnt(IWIP_C_REJ_AUTH);
    for (i = 0; i < IWGP_SIZE_COMMAND; i++) {
        make_command(&c, d, 201, 0, 1e-3, 0, 0, 0);
        d[i] ^= 0x10;
        iwip_bench_receive(&B, d, IWGP_SIZE_COMMAND, &PEER, F.now);
    }
    CHECK(cnt(IWIP_C_REJ_AUTH) == auth0 + IWGP_SIZE_COMMAND - 4 - 1 - 1 - 4);
    CHECK(F.nadv == 3);
    /* the right tag from another address: peer (check 10) */
    iwip_bench_receive(&B, d, make_command(&c, d, 201, 0, 1e-3, 0, 0, 0), &OTHER, F.now);
    CHECK(cnt(IWIP_C_REJ_PEER) == 1 && F.nadv == 3);
    /* retransmissions are capped at 16, then duplicate; they do not refresh the idle timer */
    {
        uint64_t before = cnt(IWIP_C_REJ_DUPLICATE), last = B.active.last_rx_us;
        F.now += 5000;
        for (i = 0; i < 40; i++)
            iwip_bench_receive(&B, d, make_command(&c, d, 200, 0, 1e-3, 0.5, 0, 0), &PEER, F.now);
        CHECK(cnt(IWIP_C_REJ_DUPLICATE) == before + 40 - 16 && B.active.last_rx_us == last);
    }
    /* a HEARTBEAT in between does not stop the retry rule (R38 before R37) */
    {
        uint8_t hb[IWGP_SIZE_HEARTBEAT];
        memset(hb, 0, sizeof hb);
        iwgp_put_header(hb, IWGP_HEARTBEAT, c.session, 202);
        ctag(&c.c2b, hb, sizeof hb);
        F.nout = 0;
        iwip_bench_receive(&B, hb, sizeof hb, &PEER, F.now);
        CHECK(F.nout == 1 && F.outn[0] == IWGP_SIZE_HEARTBEAT && iwgp_get_u32(F.out[0] + 28) == 202);
        CHECK(command(&c, 203, 3e-3, 1e-3, 0.5, 0, 0, y, NULL) == 0);
        F.nout = 0;
        iwgp_put_header(hb, IWGP_HEARTBEAT, c.session, 204);
        ctag(&c.c2b, hb, sizeof hb);
        iwip_bench_receive(&B, hb, sizeof hb, &PEER, F.now);
        iwip_bench_receive(&B, d, make_command(&c, d, 203, 3e-3, 1e-3, 0.5, 0, 0), &PEER, F.now);
        CHECK(F.nout == 2 && F.outn[1] == IWGP_SIZE_REPLY && iwgp_get_u32(F.out[1] + 16) == 203 && F.nadv == 4);
    }
    /* reflection: a REPLY sent back is unexpected; a COMMAND tagged with K_b2c fails auth */
    {
        uint8_t r[IWGP_SIZE_COMMAND];
        uint64_t u = cnt(IWIP_C_REJ_UNEXPECTED), au = cnt(IWIP_C_REJ_AUTH);
        iwip_bench_receive(&B, cached, IWGP_SIZE_REPLY, &PEER, F.now);
        CHECK(cnt(IWIP_C_REJ_UNEXPECTED) == u + 1);
        make_command(&c, r, 300, 0, 1e-3, 0, 0, 0);
        ctag(&c.b2c, r, IWGP_SIZE_COMMAND);
        iwip_bench_receive(&B, r, IWGP_SIZE_COMMAND, &PEER, F.now);
        CHECK(cnt(IWIP_C_REJ_AUTH) == au + 1 && F.nadv == 4);
    }
}

static void test_hello_retry_replay_and_takeover(void)
{
    client c, c2;
    uint8_t hello[IWGP_SIZE_HELLO], ack[IWGP_SIZE_HELLO_ACK], d[IWGP_MAX_SIZE];
    int i;
    reset(3);
    CHECK(connect_(&c, IWGP_LOCKSTEP, NULL, NULL) == 0);
    memcpy(ack, F.out[0], sizeof ack);
    make_hello(hello, c.nonce, IWGP_LOCKSTEP, NULL, NULL, KEY);
    /* R23: a retry from the peer gets the same HELLO_ACK bytes (16 times), from elsewhere it is replayed */
    F.nout = 0;
    iwip_bench_receive(&B, hello, sizeof hello, &PEER, F.now);
    CHECK(F.nout == 1 && memcmp(F.out[0], ack, sizeof ack) == 0);
    iwip_bench_receive(&B, hello, sizeof hello, &OTHER, F.now);
    CHECK(F.nout == 1 && cnt(IWIP_C_REJ_REPLAYED) == 1);
    for (i = 0; i < 20; i++)
        iwip_bench_receive(&B, hello, sizeof hello, &PEER, F.now);
    CHECK(cnt(IWIP_C_RETX_HELLO_ACK) == 16 && cnt(IWIP_C_REJ_DUPLICATE) == 5);
    CHECK(command(&c, 1, 0.0, 1e-3, 0.1, 0, 0, NULL, NULL) == 0);
    /* the recorded HELLO of the active session: duplicate from the peer, replayed from elsewhere */
    F.nout = 0;
    iwip_bench_receive(&B, hello, sizeof hello, &OTHER, F.now);
    iwip_bench_receive(&B, hello, sizeof hello, &PEER, F.now);
    CHECK(cnt(IWIP_C_REJ_REPLAYED) == 2 && cnt(IWIP_C_REJ_DUPLICATE) == 6 && F.nout == 0);
    CHECK(command(&c, 2, 1e-3, 1e-3, 0.1, 0, 0, NULL, NULL) == 0);
    /* H2 after a restart: a fresh bench has no memory, the replay creates a pending session only */
    reset(3);
    CHECK(connect_(&c2, IWGP_LOCKSTEP, NULL, NULL) == 0);
    CHECK(command(&c2, 1, 0.0, 1e-3, 0.1, 0, 0, NULL, NULL) == 0);
    F.nout = 0;
    iwip_bench_receive(&B, hello, sizeof hello, &OTHER, F.now); /* recorded in the bench's previous life */
    /* F1 (IWGP/3 R23a): a HELLO without a cookie creates nothing; it gets a COOKIE for its source */
    CHECK(got_cookie(c.nonce) && !B.pending.used && B.active.used && B.active.id == c2.session);
    CHECK(cnt(IWIP_C_COOKIE_SENT) == 2 && cnt(IWIP_C_SESS_PENDING) == 1);
    {
        /* that cookie is bound to OTHER: echoed from PEER it is invalid, answered again, nothing created */
        uint8_t ck[16], rec[IWGP_SIZE_HELLO];
        uint64_t ct = last_cookie_time;
        client cp;
        memcpy(ck, last_cookie, 16);
        F.nout = 0;
        iwip_bench_receive(&B, d, make_hello_c(d, c.nonce, IWGP_LOCKSTEP, NULL, NULL, KEY, ct, ck), &PEER, F.now);
        CHECK(got_cookie(c.nonce) && !B.pending.used && cnt(IWIP_C_COOKIE_INVALID) == 1);
        /* a pending session of a real client; its recorded cookie-HELLO replayed later changes nothing */
        CHECK(connect_(&cp, IWGP_LOCKSTEP, NULL, NULL) == 0 && B.pending.used);
        make_hello_c(rec, cp.nonce, IWGP_LOCKSTEP, NULL, NULL, KEY, last_cookie_time, last_cookie);
        {
            client cq;
            uint32_t pend = 0;
            CHECK(connect_(&cq, IWGP_LOCKSTEP, NULL, NULL) == 0); /* the client restarts: a fresh nonce */
            pend = B.pending.id;
            F.nout = 0;
            iwip_bench_receive(&B, rec, sizeof rec, &PEER, F.now); /* R23b: an older cookie: replayed */
            CHECK(F.nout == 0 && B.pending.id == pend && cnt(IWIP_C_REJ_REPLAYED) == 1);
            F.now += 2000001; /* expired: a new COOKIE, still nothing changed */
            iwip_bench_receive(&B, rec, sizeof rec, &PEER, F.now);
            CHECK(got_cookie(cp.nonce) && B.pending.id == pend);
            /* a cookie time in the future (forged by a key holder) is invalid too */
            F.nout = 0;
            iwip_bench_receive(&B, d, make_hello_c(d, cp.nonce, 0, NULL, NULL, KEY, F.now + 5, ck), &PEER, F.now);
            CHECK(got_cookie(cp.nonce) && B.pending.id == pend);
        }
    }
    for (i = 2; i < 50; i++)
        CHECK(command(&c2, (uint32_t)i, 0.0, 1e-3, 0.1, 0, 0, NULL, NULL) == 0);
    CHECK(B.active.id == c2.session && cnt(IWIP_C_SESS_TAKEN_OVER) == 0);
    /* R26: the unconfirmed pending session is discarded after 10 s */
    F.now += 10000001;
    iwip_bench_poll(&B);
    CHECK(!B.pending.used && cnt(IWIP_C_SESS_PENDING_DISCARDED) == 2);
    /* a real new session takes over on its first datagram; the old peer gets BYE TAKEN_OVER */
    CHECK(command(&c2, 50, 0.0, 1e-3, 0.1, 0, 0, NULL, NULL) == 0);
    {
        client c3;
        uint8_t tag[32];
        CHECK(connect_(&c3, IWGP_LOCKSTEP, NULL, NULL) == 0);
        CHECK(command(&c2, 51, 0.0, 1e-3, 0.1, 0, 0, NULL, NULL) == 0); /* still served */
        F.nout = 0;
        iwip_bench_receive(&B, d, make_command(&c3, d, 1, 0.0, 1e-3, 0.2, 0, 0), &OTHER, F.now);
        /* from OTHER: the peer of c3 is PEER in connect_, so this is `peer` and changes nothing */
        CHECK(F.nout == 0 && cnt(IWIP_C_REJ_PEER) == 1 && B.active.id == c2.session);
        iwip_bench_receive(&B, d, make_command(&c3, d, 1, 0.0, 1e-3, 0.2, 0, 0), &PEER, F.now);
        CHECK(F.nout == 2 && B.active.id == c3.session && cnt(IWIP_C_SESS_TAKEN_OVER) == 1);
        CHECK(F.outn[0] == IWGP_SIZE_BYE && iwgp_get_u32(F.out[0] + 8) == c2.session);
        CHECK(iwgp_get_u32(F.out[0] + 16) == IWIP_BYE_TAKEN_OVER);
        iwip_hmac_2(&c2.b2c, F.out[0], IWGP_SIZE_BYE - 32, NULL, 0, tag);
        CHECK(memcmp(tag, F.out[0] + IWGP_SIZE_BYE - 32, 32) == 0);
        CHECK(F.outn[1] == IWGP_SIZE_REPLY);
        CHECK(command(&c2, 52, 0.0, 1e-3, 0.1, 0, 0, NULL, NULL) == -1); /* the old session is gone */
    }
}

static void test_mode_and_config_refusals(void)
{
    client c;
    uint8_t d[IWGP_MAX_SIZE];
    double f15[15] = {0.031468, 4.176e-4, 0.06, 0.044, 3.228, 0.86422, 9.8, 0.05, 0, 0, 0, 0, 0, 0, 0};
    uint32_t u4[4] = {1, 0, 0, 0};
    uint8_t tag[32];
    reset(1); /* lockstep only */
    CHECK(connect_(&c, IWGP_REALTIME, NULL, NULL) == -1);
    CHECK(F.nout == 1 && F.outn[0] == IWGP_SIZE_ERROR && iwgp_get_u32(F.out[0] + 16) == IWGP_ERR_MODE);
    CHECK(memcmp(F.out[0] + 24, c.nonce, 16) == 0);
    iwip_hmac(KEY, 32, F.out[0], IWGP_SIZE_ERROR - 32, tag);
    CHECK(memcmp(tag, F.out[0] + IWGP_SIZE_ERROR - 32, 32) == 0); /* tagged with K */
    /* R22: the retry gets its own ERROR again */
    F.nout = 0;
    iwip_bench_receive(&B, d, make_hello_c(d, c.nonce, IWGP_REALTIME, NULL, NULL, KEY, last_cookie_time, last_cookie),
                       &PEER, F.now);
    CHECK(F.nout == 1 && iwgp_get_u32(F.out[0] + 16) == IWGP_ERR_MODE && cnt(IWIP_C_REFUSED_HELLO) == 2);
    /* F7 (R22b): the refused HELLOs' log lines are rate-limited; the second came within 100 ms */
    CHECK(cnt(IWIP_C_LOG_SUPPRESSED) == 1);
    CHECK(connect_(&c, 2, NULL, NULL) == -1 && iwgp_get_u32(F.out[0] + 16) == IWGP_ERR_MODE);
    f15[7] = NAN; /* H1: theta1_0 = NaN */
    CHECK(connect_(&c, IWGP_LOCKSTEP, f15, u4) == -1);
    CHECK(iwgp_get_u32(F.out[0] + 16) == IWGP_ERR_CONFIG);
    CHECK(strstr((const char *)F.out[0] + 40, "theta1_0") != NULL);
    f15[7] = 2e6; /* |x0| > 1e6 */
    CHECK(connect_(&c, IWGP_LOCKSTEP, f15, u4) == -1 && iwgp_get_u32(F.out[0] + 16) == IWGP_ERR_CONFIG);
    f15[7] = 0.05;
    u4[0] = 0xFFFFFFFFu; /* M3: substeps, an hour per COMMAND */
    CHECK(connect_(&c, IWGP_LOCKSTEP, f15, u4) == -1 && iwgp_get_u32(F.out[0] + 16) == IWGP_ERR_CONFIG);
    u4[0] = 1001;
    CHECK(connect_(&c, IWGP_LOCKSTEP, f15, u4) == -1 && iwgp_get_u32(F.out[0] + 16) == IWGP_ERR_CONFIG);
    u4[0] = 1000;
    u4[3] = 10001; /* delay_steps */
    CHECK(connect_(&c, IWGP_LOCKSTEP, f15, u4) == -1 && iwgp_get_u32(F.out[0] + 16) == IWGP_ERR_CONFIG);
    CHECK(F.out[0][40 + 47] == 0); /* R32: byte 47 of the text is NUL */
    u4[3] = 10000;
    CHECK(connect_(&c, IWGP_LOCKSTEP, f15, u4) == 0 && F.prepared_cfg == 1);
    CHECK(F.out[0][49] == 1); /* configuration applied */
    CHECK(!B.active.used);
    /* --ignore-config: the configuration is not applied, aflags bit 0 clear */
    B.cfg.accept_config = 0;
    F.prepared_cfg = 0;
    f15[7] = NAN;
    CHECK(connect_(&c, IWGP_LOCKSTEP, f15, u4) == 0 && F.prepared_cfg == 0 && F.out[0][49] == 0);
}

static void test_bounds_clamp_and_fault_latch(void)
{
    client c;
    double y[4], ta;
    long st;
    size_t i;
    struct {
        double t, h, tau, d1, d2;
        int cause;
    } bad[] = {{INFINITY, 1e-3, 0, 0, 0, 1},  {NAN, 1e-3, 0, 0, 0, 1},      {0, 1e300, 0.1, 0, 0, 2},
               {0, 0.0, 0.1, 0, 0, 2},        {0, -1e-3, 0.1, 0, 0, 2},     {0, 1.0 + 1e-9, 0.1, 0, 0, 2},
               {0, NAN, 0.1, 0, 0, 1},        {0, 1e-3, NAN, 0, 0, 1},      {0, 1e-3, 0, 1e308, 0, 3},
               {0, 1e-3, 0, 0, -1e308, 3},    {0, 1e-3, INFINITY, 0, 0, 1}, {0, 1e-3, 0, 1000.5, 0, 3}};
    reset(3);
    CHECK(connect_(&c, IWGP_LOCKSTEP, NULL, NULL) == 0);
    st = command(&c, 1, 0.0, 1e-3, 100.0, 0, 0, y, &ta);
    CHECK(st == IWGP_ST_CLAMPED && ta == 5.0 && F.applied[0] == 5.0);
    st = command(&c, 2, 1e-3, 1e-3, -100.0, 0, 0, y, &ta);
    CHECK(st == IWGP_ST_CLAMPED && ta == -5.0);
    st = command(&c, 3, 2e-3, 1e-3, 1.0, 0, 0, y, &ta);
    CHECK(st == 0 && ta == 1.0);
    CHECK(command(&c, 4, 3e-3, 1.0, 1.0, 1000.0, -1000.0, y, &ta) == 0); /* on the bounds */
    /* without a clamp, |tau| <= 1000 still holds */
    B.cfg.tau_limit = 0.0;
    CHECK(command(&c, 5, 3e-3, 1e-3, 1000.0, 0, 0, y, &ta) == 0 && ta == 1000.0);
    CHECK((command(&c, 6, 3e-3, 1e-3, 1000.5, 0, 0, y, &ta) & 0xff04) == (0x300 | IWGP_ST_FAULT));
    /* each out-of-bounds command latches FAULT with its cause: torque 0 for the rest of the session */
    for (i = 0; i < sizeof bad / sizeof bad[0]; i++) {
        int nadv;
        client k;
        reset(3);
        CHECK(connect_(&k, IWGP_LOCKSTEP, NULL, NULL) == 0);
        CHECK(command(&k, 1, 0.0, 1e-3, 0.5, 0, 0, NULL, NULL) == 0);
        nadv = F.nadv;
        st = command(&k, 2, bad[i].t, bad[i].h, bad[i].tau, bad[i].d1, bad[i].d2, y, &ta);
        CHECK(st == (long)(IWGP_ST_FAULT | (unsigned)bad[i].cause << 8) && ta == 0.0 && F.nadv == nadv &&
              F.tau == 0.0);
        if (st != (long)(IWGP_ST_FAULT | (unsigned)bad[i].cause << 8))
            fprintf(stderr, "  bad[%zu]: status 0x%lx\n", i, st);
        st = command(&k, 3, 2e-3, 1e-3, 0.5, 0, 0, y, &ta); /* latched, first cause kept */
        CHECK(st == (long)(IWGP_ST_FAULT | (unsigned)bad[i].cause << 8) && ta == 0.0 && F.nadv == nadv);
        CHECK(B.active.used); /* never loses the session */
    }
    /* a state that overflows: FAULT, cause 4 */
    reset(3);
    CHECK(connect_(&c, IWGP_LOCKSTEP, NULL, NULL) == 0);
    st = command(&c, 1, 0.0, 1e-3, 0.0, 900.0, 0, y, &ta); /* the fake plant overflows for a big push */
    CHECK(st == (long)(IWGP_ST_FAULT | 4u << 8) && ta == 0.0);
    /* a new confirmed session starts without FAULT */
    CHECK(connect_(&c, IWGP_LOCKSTEP, NULL, NULL) == 0);
    F.x[1] = 0.0;
    CHECK(command(&c, 1, 0.0, 1e-3, 0.1, 0, 0, y, &ta) == 0);
}

static void test_realtime_watchdog_at_tick_time(void)
{
    client c;
    double y[4];
    int i, zeros = 0;
    reset(3);
    CHECK(connect_(&c, IWGP_REALTIME, NULL, NULL) == 0);
    CHECK(command(&c, 1, 0.0, 1e-3, 1.0, 0, 0, y, NULL) == 0);
    /* 10 ms of 1 kHz ticks with fresh commands */
    for (i = 2; i <= 11; i++) {
        F.now += 1000;
        iwip_bench_poll(&B);
        CHECK(command(&c, (uint32_t)i, 0, 1e-3, 1.0, 0, 0, y, NULL) >= 0);
    }
    CHECK(F.nadv == 10);
    for (i = 0; i < 10; i++)
        CHECK(F.applied[i] == 1.0);
    /* M6: a 100 ms stall of the bench, then a command with tau = 2 arrives: the stalled ticks see the
     * old command until the watchdog (20 ms) and 0 after it, never the new command (R42, R44) */
    F.now += 100000;
    basis_override = 0.110; /* computed from the sample of the last stalled tick: fresh */
    CHECK((command(&c, 12, 0, 1e-3, 2.0, 0, 0, y, NULL) & IWGP_ST_WATCHDOG) != 0); /* reported once */
    basis_override = -1.0;
    CHECK(F.nadv == 110);
    for (i = 10; i < 110; i++) {
        CHECK(F.applied[i] != 2.0);
        zeros += F.applied[i] == 0.0;
    }
    CHECK(zeros == 80 || zeros == 81);
    CHECK(cnt(IWIP_C_SAFETY_WATCHDOG) == 1 && cnt(IWIP_C_RT_LATE) >= 99);
    F.now += 1000;
    iwip_bench_poll(&B);
    CHECK(F.applied[110] == 2.0);
    F.now += 1000;
    CHECK(command(&c, 13, 0, 1e-3, 2.0, 0, 0, y, NULL) == 0); /* WATCHDOG cleared after one REPLY */
    /* sample_age: from the sample's tick to the sending */
    F.now += 1300;
    iwip_bench_poll(&B);
    {
        uint8_t d[IWGP_MAX_SIZE];
        F.nout = 0;
        iwip_bench_receive(&B, d, make_command(&c, d, 14, 0, 1e-3, 2.0, 0, 0), &PEER, F.now);
        CHECK(F.nout == 1 && fabs(iwgp_get_f64(F.out[0] + 72) - 300e-6) < 1e-9);
    }
    /* clamped command in force */
    CHECK(command(&c, 15, 0, 1e-3, 9.0, 0, 0, y, NULL) == IWGP_ST_CLAMPED);
    /* L6: a NaN torque in real time: FAULT in the very reply, torque 0 applied from the next tick */
    F.now += 1000;
    {
        double ta = -1;
        long st = command(&c, 16, 0, 1e-3, NAN, 0, 0, y, &ta);
        CHECK(st == (long)(IWGP_ST_FAULT | 1u << 8) && ta == 0.0);
    }
    F.now += 5000;
    iwip_bench_poll(&B);
    CHECK(F.applied[F.nadv - 1] == 0.0 && F.applied[F.nadv - 5] == 0.0);
}

/* R40: a port without advance() (a rig that cannot hold a torque for h) offers no lockstep; with it,
 * the torque goes back to 0 after every lockstep step */
static void test_lockstep_needs_advance(void)
{
    client c;
    iwip_hal no_adv = HAL;
    no_adv.advance = NULL;
    reset(3);
    CHECK(connect_(&c, IWGP_LOCKSTEP, NULL, NULL) == 0);
    CHECK(command(&c, 1, 0.0, 1e-3, 0.7, 0, 0, NULL, NULL) == 0 && F.applied[0] == 0.7 && F.tau == 0.0);
    B.hal = &no_adv;
    CHECK(connect_(&c, IWGP_LOCKSTEP, NULL, NULL) == -1 && iwgp_get_u32(F.out[0] + 16) == IWGP_ERR_MODE);
    CHECK(connect_(&c, IWGP_REALTIME, NULL, NULL) == 0);
    CHECK(command(&c, 1, 0.0, 1e-3, 0.7, 0, 0, NULL, NULL) == 0);
    F.now += 3000;
    iwip_bench_poll(&B);
    CHECK(F.tau == 0.7 && cnt(IWIP_C_RT_TICKS) == 3);
}

static void test_bye_and_expiry(void)
{
    client c;
    uint8_t d[IWGP_SIZE_BYE], tag[32];
    reset(3);
    CHECK(connect_(&c, IWGP_LOCKSTEP, NULL, NULL) == 0);
    CHECK(command(&c, 1, 0.0, 1e-3, 1.0, 0, 0, NULL, NULL) == 0);
    memset(d, 0, sizeof d);
    iwgp_put_header(d, IWGP_BYE, c.session, 2);
    ctag(&c.c2b, d, sizeof d);
    F.nout = 0;
    iwip_bench_receive(&B, d, sizeof d, &PEER, F.now);
    CHECK(F.nout == 1 && F.outn[0] == IWGP_SIZE_BYE && !B.active.used && F.tau == 0.0);
    CHECK(iwgp_get_u32(F.out[0] + 16) == IWIP_BYE_NORMAL);
    iwip_hmac_2(&c.b2c, F.out[0], IWGP_SIZE_BYE - 32, NULL, 0, tag);
    CHECK(memcmp(tag, F.out[0] + IWGP_SIZE_BYE - 32, 32) == 0);
    /* R48: idle -> BYE IDLE */
    CHECK(connect_(&c, IWGP_LOCKSTEP, NULL, NULL) == 0);
    CHECK(command(&c, 1, 0.0, 1e-3, 1.0, 0, 0, NULL, NULL) == 0);
    F.now += 61000000;
    F.nout = 0;
    iwip_bench_poll(&B);
    CHECK(!B.active.used && F.tau == 0.0 && F.nout == 1 && iwgp_get_u32(F.out[0] + 16) == IWIP_BYE_IDLE);
    /* shutdown -> BYE SHUTDOWN */
    CHECK(connect_(&c, IWGP_LOCKSTEP, NULL, NULL) == 0);
    CHECK(command(&c, 1, 0.0, 1e-3, 1.0, 0, 0, NULL, NULL) == 0);
    F.nout = 0;
    iwip_bench_shutdown(&B);
    CHECK(F.nout == 1 && iwgp_get_u32(F.out[0] + 16) == IWIP_BYE_SHUTDOWN && F.tau == 0.0);
    /* R36: seq never wraps: the bench's next seq would be 2^32-1 -> BYE SEQ_EXHAUSTED instead */
    reset(3);
    CHECK(connect_(&c, IWGP_LOCKSTEP, NULL, NULL) == 0);
    CHECK(command(&c, 1, 0.0, 1e-3, 1.0, 0, 0, NULL, NULL) == 0);
    B.active.tx_seq = 0xFFFFFFFDu;
    CHECK(command(&c, 2, 0.0, 1e-3, 1.0, 0, 0, NULL, NULL) == 0); /* seq 2^32 - 2 */
    F.nout = 0;
    {
        uint8_t cmd[IWGP_SIZE_COMMAND];
        iwip_bench_receive(&B, cmd, make_command(&c, cmd, 3, 0.0, 1e-3, 1.0, 0, 0), &PEER, F.now);
    }
    CHECK(F.nout == 1 && F.outn[0] == IWGP_SIZE_BYE && iwgp_get_u32(F.out[0] + 12) == 0xFFFFFFFFu &&
          iwgp_get_u32(F.out[0] + 16) == IWIP_BYE_SEQ_EXHAUSTED && !B.active.used);
}


/* IWGP/3: the findings of the second review that the core decides (F2, F3, F5, F12; F1 above) */
static int nonfinite_y0;
static int f_prepare_nan(void *c, const iwip_plant_config *cfg, const double x0[4], double y0[4], char *err, size_t n)
{
    int r = f_prepare(c, cfg, x0, y0, err, n);
    if (nonfinite_y0)
        y0[1] = INFINITY; /* a port that does not check y0 itself */
    return r;
}

static void test_iwgp3_findings(void)
{
    client c;
    double y[4], ta;
    long st;
    uint8_t d[IWGP_MAX_SIZE];
    iwip_hal h2 = HAL;
    int i, nadv;
    /* F12 (R36b): a COMMAND with seq 2^32-1 is dropped; the session goes on */
    reset(3);
    CHECK(connect_(&c, IWGP_LOCKSTEP, NULL, NULL) == 0);
    CHECK(command(&c, 1, 0.0, 1e-3, 0.1, 0, 0, y, NULL) == 0);
    F.nout = 0;
    iwip_bench_receive(&B, d, make_command(&c, d, 0xFFFFFFFFu, 1e-3, 1e-3, 0.1, 0, 0), &PEER, F.now);
    CHECK(F.nout == 0 && cnt(IWIP_C_REJ_REPLAYED) == 1 && B.active.rx_highest == 1);
    CHECK(command(&c, 2, 1e-3, 1e-3, 0.1, 0, 0, y, NULL) == 0);
    /* F2 (R44): real time, a command computed from a sample older than the watchdog is never applied */
    reset(3);
    CHECK(connect_(&c, IWGP_REALTIME, NULL, NULL) == 0);
    CHECK(command(&c, 1, 0.0, 1e-3, 1.0, 0, 0, y, &ta) == 0 && ta == 1.0);
    for (i = 2; i <= 40; i++) { /* every command still names the first sample (basis 0): 1 ms apart */
        F.now += 1000;
        iwip_bench_poll(&B);
        basis_override = 0.0;
        st = command(&c, (uint32_t)i, 0, 1e-3, 1.0, 0, 0, y, &ta);
        basis_override = -1.0;
        if (i <= 21) /* up to exactly 20 ms old */
            CHECK(st == 0 && ta == 1.0);
        else
            CHECK((st & IWGP_ST_WATCHDOG) && ta == 0.0); /* older than 20 ms at arrival */
    }
    CHECK(cnt(IWIP_C_SAFETY_WATCHDOG) == 1);
    nadv = F.nadv;
    for (i = 20; i < nadv; i++) /* the ticks after 20 ms applied 0 although commands kept arriving */
        CHECK(F.applied[i] == 0.0);
    F.now += 1000;
    CHECK(command(&c, 41, 0, 1e-3, 1.0, 0, 0, y, &ta) == IWGP_ST_WATCHDOG && ta == 1.0); /* fresh again */
    F.now += 1000;
    iwip_bench_poll(&B);
    CHECK(F.applied[F.nadv - 1] == 1.0);
    /* a basis naming a sample not yet taken: FAULT, cause 6 BASIS; a NaN basis: cause 1 */
    basis_override = B.active.bench_time + 0.01;
    st = command(&c, 42, 0, 1e-3, 1.0, 0, 0, y, &ta);
    basis_override = -1.0;
    CHECK(st == (long)(IWGP_ST_FAULT | 6u << 8) && ta == 0.0);
    reset(3);
    CHECK(connect_(&c, IWGP_REALTIME, NULL, NULL) == 0);
    basis_override = NAN;
    CHECK(command(&c, 1, 0.0, 1e-3, 1.0, 0, 0, y, &ta) == (long)(IWGP_ST_FAULT | 1u << 8));
    basis_override = -1.0;
    /* lockstep ignores the basis (bit for bit the plant run) */
    reset(3);
    CHECK(connect_(&c, IWGP_LOCKSTEP, NULL, NULL) == 0);
    basis_override = 1e300;
    CHECK(command(&c, 1, 0.0, 1e-3, 1.0, 0, 0, y, &ta) == 0 && ta == 1.0);
    basis_override = -1.0;
    /* F3 (R22a): a port that returns a non-finite y0: the HELLO is refused, and the pending session whose
     * plant the port replaced is ended (the Linux port prepares in a scratch plant and refuses itself) */
    h2.prepare = f_prepare_nan;
    reset(3);
    B.hal = &h2;
    CHECK(connect_(&c, IWGP_LOCKSTEP, NULL, NULL) == 0 && B.pending.used);
    nonfinite_y0 = 1;
    CHECK(connect_(&c, IWGP_LOCKSTEP, NULL, NULL) == -1 && iwgp_get_u32(F.out[0] + 16) == IWGP_ERR_CONFIG);
    CHECK(!B.pending.used && cnt(IWIP_C_SESS_PENDING_DISCARDED) == 1);
    nonfinite_y0 = 0;
    /* F5 (R50): a state overflow in real time is cause 4, once; the plant is not stepped again */
    reset(3);
    CHECK(connect_(&c, IWGP_REALTIME, NULL, NULL) == 0);
    CHECK(command(&c, 1, 0.0, 1e-3, 0.0, 900.0, 0, y, NULL) == 0);
    F.now += 5000;
    iwip_bench_poll(&B);
    CHECK(B.active.status & IWGP_ST_FAULT && B.active.fault_cause == IWIP_CAUSE_STATE);
    CHECK(F.nadv == 1 && cnt(IWIP_C_RT_TICKS) == 5 && cnt(IWIP_C_SAFETY_FAULT) == 1);
    st = command(&c, 2, 0.0, 1e-3, 0.5, 0, 0, y, &ta);
    CHECK(st == (long)(IWGP_ST_FAULT | 4u << 8) && ta == 0.0 && isfinite(y[0]) && isfinite(y[1]));
}

/* ---------------------------------------------------------------- the spec's test vectors (C1) */

typedef struct {
    char name[32];
    uint8_t v[256];
    size_t n;
} vec;
static vec V[48];
static int NV;

static const vec *getv(const char *name)
{
    int i;
    for (i = 0; i < NV; i++)
        if (!strcmp(V[i].name, name))
            return &V[i];
    fprintf(stderr, "test vector %s missing in the spec\n", name);
    failures++;
    return NULL;
}

static int load_vectors(const char *path)
{
    static char text[1 << 17];
    FILE *f = fopen(path, "r");
    size_t n;
    char *p, *line;
    if (!f)
        return -1;
    n = fread(text, 1, sizeof text - 1, f);
    fclose(f);
    text[n] = 0;
    p = strstr(text, "<!-- iwgp3-test-vectors -->");
    if (!p || !(p = strstr(p, "```")))
        return -1;
    p += 3;
    for (line = strtok(p, "\n"); line && strncmp(line, "```", 3) != 0; line = strtok(NULL, "\n")) {
        char *eq = strchr(line, '='), *h;
        size_t k = 0;
        if (!eq || NV == 48)
            continue;
        while (line[k] && line[k] != ' ' && line + k < eq && k < 31) {
            V[NV].name[k] = line[k];
            k++;
        }
        V[NV].name[k] = 0;
        h = eq + 1;
        while (*h == ' ')
            h++;
        if (!strncmp(h, "0x", 2)) { /* session = 0x11223344: little-endian u32 */
            uint32_t x = (uint32_t)strtoul(h, NULL, 16);
            iwgp_put_u32(V[NV].v, x);
            V[NV].n = 4;
        } else if (!strcmp(V[NV].name, "key_id")) {
            memcpy(V[NV].v, h, 8);
            V[NV].n = 8;
        } else {
            V[NV].n = unhex(h, V[NV].v);
        }
        NV++;
    }
    return NV;
}

/* a HAL for the vectors: scripted random bytes, the real plant for y0, scripted sensors */
static uint8_t vrand[96];
static size_t vrand_n, vrand_i;
static double vsens[4];
static iwip_plant vplant;
static int v_prepare(void *c, const iwip_plant_config *cfg, const double x0[4], double y0[4], char *err, size_t n)
{
    (void)c;
    if (!cfg || iwip_plant_init(&vplant, cfg, x0, err, n) != 0)
        return -1;
    iwip_plant_measurement(&vplant, y0);
    return 1;
}
static int v_random(void *c, uint8_t *b, size_t n)
{
    (void)c;
    while (n--)
        *b++ = vrand_i < vrand_n ? vrand[vrand_i++] : 0;
    return 0;
}
static int v_advance(void *c, double h)
{
    (void)c;
    (void)h;
    return 0;
}
static void v_read(void *c, double y[4])
{
    (void)c;
    memcpy(y, vsens, sizeof vsens);
}

static int same(const uint8_t *got, size_t n, const vec *body, const vec *tag)
{
    return body && tag && n == body->n + 32 && memcmp(got, body->v, body->n) == 0 &&
           memcmp(got + body->n, tag->v, 32) == 0;
}

static void test_spec_vectors(const char *spec)
{
    const vec *K, *nc, *nb, *sid;
    uint8_t c2b[32], b2c[32], buf[IWGP_MAX_SIZE];
    char kid[9];
    iwip_hal vh = {&F, v_prepare, f_activate, f_apply, v_advance, v_read, f_now, v_random, f_send, NULL};
    iwip_bench vb;
    iwip_bench_config cfg;
    int n = load_vectors(spec);
    CHECK(n >= 20);
    if (n < 20) {
        fprintf(stderr, "cannot read the test vectors from %s\n", spec);
        return;
    }
    K = getv("K");
    nc = getv("nonce_c");
    nb = getv("nonce_b");
    sid = getv("session");
    if (!K || !nc || !nb || !sid)
        return;
    iwip_session_keys(K->v, K->n, nc->v, nb->v, iwgp_get_u32(sid->v), c2b, b2c);
    CHECK(getv("K_c2b") && memcmp(c2b, getv("K_c2b")->v, 32) == 0);
    CHECK(getv("K_b2c") && memcmp(b2c, getv("K_b2c")->v, 32) == 0);
    iwip_key_id(K->v, K->n, kid);
    CHECK(getv("key_id") && memcmp(kid, getv("key_id")->v, 8) == 0);
    /* the KDF inputs: label || nonce_c || nonce_b || S_le32, 46 bytes */
    {
        uint8_t m[46];
        memcpy(m, "IWGP/3 c2b", 10);
        memcpy(m + 10, nc->v, 16);
        memcpy(m + 26, nb->v, 16);
        memcpy(m + 42, sid->v, 4);
        CHECK(getv("kdf_c2b") && getv("kdf_c2b")->n == 46 && memcmp(m, getv("kdf_c2b")->v, 46) == 0);
        m[7] = 'b';
        m[9] = 'c';
        CHECK(getv("kdf_b2c") && memcmp(m, getv("kdf_b2c")->v, 46) == 0);
    }
    /* the tags of the datagrams, with the keys of R2 */
    {
        struct {
            const char *name;
            const uint8_t *key;
        } t[] = {{"HELLO", K->v},        {"HELLO_ACK", K->v},  {"ERROR_CONFIG", K->v}, {"HEARTBEAT_c2b", c2b},
                 {"HEARTBEAT_b2c", b2c}, {"COMMAND", c2b},     {"REPLY", b2c},         {"BYE_c2b", c2b},
                 {"BYE_b2c", b2c},       {"COOKIE", K->v},     {"HELLO_COOKIE", K->v}};
        size_t i;
        for (i = 0; i < sizeof t / sizeof t[0]; i++) {
            char tn[40];
            uint8_t tag[32];
            const vec *body = getv(t[i].name), *tv;
            snprintf(tn, sizeof tn, "%s.tag", t[i].name);
            tv = getv(tn);
            if (!body || !tv)
                continue;
            iwip_hmac(t[i].key, 32, body->v, body->n, tag);
            CHECK(memcmp(tag, tv->v, 32) == 0);
            CHECK(body->n + 32 == iwgp_size(body->v[5]));
        }
    }
    /* the cookie (R23a): HMAC(bench secret, "IWGP/3 cookie" | address | nonce_c | time_le64), 16 bytes */
    {
        const vec *sec = getv("bench_secret"), *ci = getv("cookie_input"), *ck = getv("cookie");
        uint8_t mac[32], m[64];
        if (sec && ci && ck && getv("cookie_addr") && getv("cookie_time_le")) {
            memcpy(m, "IWGP/3 cookie", 13);
            memcpy(m + 13, getv("cookie_addr")->v, 6);
            memcpy(m + 19, nc->v, 16);
            memcpy(m + 35, getv("cookie_time_le")->v, 8);
            CHECK(ci->n == 43 && memcmp(m, ci->v, 43) == 0);
            iwip_hmac(sec->v, sec->n, ci->v, ci->n, mac);
            CHECK(ck->n == 16 && memcmp(mac, ck->v, 16) == 0);
        }
    }
    /* the bench itself produces the vectors: HELLO -> COOKIE, HELLO_COOKIE -> HELLO_ACK, HEARTBEAT ->
     * HEARTBEAT, COMMAND -> REPLY, BYE -> BYE; and the advisory for the HELLO with another key */
    memset(&F, 0, sizeof F);
    F.now = 5000000;
    iwip_bench_default_config(&cfg);
    if (!getv("bench_secret") || !getv("HELLO_COOKIE") || !getv("HELLO_COOKIE.tag"))
        return;
    memcpy(vrand, getv("bench_secret")->v, 32); /* drawn by iwip_bench_init */
    memcpy(vrand + 32, sid->v, 4);
    memcpy(vrand + 36, nb->v, 16);
    vrand_n = 52;
    vrand_i = 0;
    iwip_bench_init(&vb, &cfg, &vh, K->v, K->n);
    memcpy(buf, getv("HELLO")->v, getv("HELLO")->n);
    memcpy(buf + getv("HELLO")->n, getv("HELLO.tag")->v, 32);
    iwip_bench_receive(&vb, buf, IWGP_SIZE_HELLO, &PEER, F.now);
    CHECK(F.nout == 1 && same(F.out[0], F.outn[0], getv("COOKIE"), getv("COOKIE.tag")) && !vb.pending.used);
    F.nout = 0;
    memcpy(buf, getv("HELLO_COOKIE")->v, getv("HELLO_COOKIE")->n);
    memcpy(buf + getv("HELLO_COOKIE")->n, getv("HELLO_COOKIE.tag")->v, 32);
    iwip_bench_receive(&vb, buf, IWGP_SIZE_HELLO, &PEER, F.now);
    CHECK(F.nout == 1 && same(F.out[0], F.outn[0], getv("HELLO_ACK"), getv("HELLO_ACK.tag")));
    memcpy(buf, getv("HEARTBEAT_c2b")->v, 32);
    memcpy(buf + 32, getv("HEARTBEAT_c2b.tag")->v, 32);
    iwip_bench_receive(&vb, buf, IWGP_SIZE_HEARTBEAT, &PEER, F.now);
    CHECK(F.nout == 2 && same(F.out[1], F.outn[1], getv("HEARTBEAT_b2c"), getv("HEARTBEAT_b2c.tag")));
    vsens[0] = 0.05;
    vsens[1] = 0.5;
    vsens[2] = 0.0;
    vsens[3] = -0.25;
    memcpy(buf, getv("COMMAND")->v, 64);
    memcpy(buf + 64, getv("COMMAND.tag")->v, 32);
    iwip_bench_receive(&vb, buf, IWGP_SIZE_COMMAND, &PEER, F.now);
    CHECK(F.nout == 3 && same(F.out[2], F.outn[2], getv("REPLY"), getv("REPLY.tag")));
    memcpy(buf, getv("BYE_c2b")->v, 24);
    memcpy(buf + 24, getv("BYE_c2b.tag")->v, 32);
    iwip_bench_receive(&vb, buf, IWGP_SIZE_BYE, &PEER, F.now);
    CHECK(F.nout == 4 && same(F.out[3], F.outn[3], getv("BYE_b2c"), getv("BYE_b2c.tag")));
    {
        uint8_t other[32];
        memset(other, 0x77, 32);
        iwip_bench_init(&vb, &cfg, &vh, other, 32);
        memcpy(buf, getv("HELLO")->v, getv("HELLO")->n);
        memcpy(buf + getv("HELLO")->n, getv("HELLO.tag")->v, 32);
        iwip_bench_receive(&vb, buf, IWGP_SIZE_HELLO, &PEER, F.now);
        CHECK(F.nout == 5 && same(F.out[4], F.outn[4], getv("ERROR_AUTH"), getv("ERROR_AUTH.tag")));
    }
}

static void test_key_files(void)
{
    uint8_t k[32];
    char why[128];
    const char *good = "000102030405060708090a0b0c0d0e0f101112131415161718191a1b1c1d1e1f\n";
    CHECK(iwip_key_parse(good, strlen(good), k, why, sizeof why) == 0 && memcmp(k, KEY, 32) == 0);
    {
        /* R60: nothing but 64 hex digits and an optional \n or \r\n */
        const char *spaced = " 0001020304050607 08090A0B0C0D0E0F\t101112131415161718191a1b1c1d1e1f\r\n";
        const char *crlf = "000102030405060708090A0B0C0D0E0F101112131415161718191a1b1c1d1e1f\r\n";
        CHECK(iwip_key_parse(spaced, strlen(spaced), k, why, sizeof why) == -1);
        CHECK(iwip_key_parse(crlf, strlen(crlf), k, why, sizeof why) == 0 && memcmp(k, KEY, 32) == 0);
        CHECK(iwip_key_parse(crlf, 64, k, why, sizeof why) == 0 && memcmp(k, KEY, 32) == 0);
        CHECK(iwip_key_parse(crlf, 65, k, why, sizeof why) == -1); /* a lone \r */
        CHECK(iwip_key_parse("000102030405060708090a0b0c0d0e0f101112131415161718191a1b1c1d1e1f\n\n", 66, k, why,
                             sizeof why) == -1);
    }
    CHECK(iwip_key_parse(good, 63, k, why, sizeof why) == -1);                        /* 63 digits */
    CHECK(iwip_key_parse("000102030405060708090a0b0c0d0e0f101112131415161718191a1b1c1d1e1f00", 66, k, why,
                         sizeof why) == -1);                                          /* 66 digits */
    CHECK(iwip_key_parse("O00102030405060708090a0b0c0d0e0f101112131415161718191a1b1c1d1e1", 64, k, why,
                         sizeof why) == -1);                                          /* a typo */
    CHECK(iwip_key_parse("passwordpassword", 16, k, why, sizeof why) == -1);
    CHECK(iwip_key_parse("", 0, k, why, sizeof why) == -1);
}

static void test_plant_bounds(void)
{
    iwip_plant_config c;
    double x0[4] = {0, 0, 0, 0};
    char err[128];
    iwip_plant_default_config(&c);
    CHECK(iwip_plant_validate(&c, x0, err, sizeof err) == 0);
    c.substeps = 0;
    CHECK(iwip_plant_validate(&c, x0, err, sizeof err) == -1 && strstr(err, "substeps"));
    c.substeps = 1;
    c.p.i2 = -1;
    CHECK(iwip_plant_validate(&c, x0, err, sizeof err) == -1 && strstr(err, "'i2'") && strstr(err, "-1.0"));
    c.p.i2 = 4.176e-4;
    x0[3] = INFINITY;
    CHECK(iwip_plant_validate(&c, x0, err, sizeof err) == -1 && strstr(err, "dtheta2_0") && strstr(err, "inf"));
}

int main(int argc, char **argv)
{
    srand(7);
    test_spec_vectors(argc > 1 ? argv[1] : "../docs/gateway-protocol.md");
    test_sha256();
    test_rfc4231();
    test_parser();
    test_wrong_key_and_advisory();
    test_lockstep_session();
    test_hello_retry_replay_and_takeover();
    test_mode_and_config_refusals();
    test_bounds_clamp_and_fault_latch();
    test_realtime_watchdog_at_tick_time();
    test_bye_and_expiry();
    test_iwgp3_findings();
    test_lockstep_needs_advance();
    test_key_files();
    test_plant_bounds();
    printf("unit: %d checks, %d failures\n", checks, failures);
    return failures ? 1 : 0;
}
