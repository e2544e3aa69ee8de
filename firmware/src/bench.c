/* The bench side of IWGP/3, written from docs/gateway-protocol.md (rules R1-R64 cited as
 * "Rn"). See bench.h. No allocation, no OS calls, no stdio: everything through iwip_hal. */
#include "bench_int.h"

#include <math.h>
#include <string.h>

const char *const iwip_counter_names[IWIP_C_N] = {
#define IWIP_C_NAME(id, name) name,
    IWIP_COUNTERS(IWIP_C_NAME)
#undef IWIP_C_NAME
};

/* ---- labels: ASCII without a terminator (R1, R10) ---- */
static const char LABEL_C2B[] = "IWGP/3 c2b";
static const char LABEL_B2C[] = "IWGP/3 b2c";
static const char LABEL_KEYID[] = "IWGP/1 key-id";
static const char LABEL_COOKIE[] = "IWGP/3 cookie";
#define LEN(s) (sizeof(s) - 1)

void iwip_bench_default_config(iwip_bench_config *c)
{
    c->modes = 3;
    c->accept_config = 1;
    c->tau_limit = 5.0;
    c->watchdog = 0.020;
    c->period = 1e-3;
    c->max_step = 1.0;
    c->session_timeout = 60.0;
}

/* ---- a tiny string builder (no stdio in the core) ---- */
typedef struct {
    char *p;
    size_t n, len;
} sbuf;

static void s_add(sbuf *s, const char *t)
{
    if (!s->n)
        return;
    while (*t && s->len + 1 < s->n)
        s->p[s->len++] = *t++;
    s->p[s->len] = 0;
}

static void s_hex32(sbuf *s, uint32_t v)
{
    static const char hex[] = "0123456789abcdef";
    char d[9];
    int i;
    for (i = 0; i < 8; i++)
        d[i] = hex[(v >> (28 - 4 * i)) & 15];
    d[8] = 0;
    s_add(s, d);
}

static int opt_fail(char *err, size_t errlen, const char *name, const char *what)
{
    sbuf s;
    s.p = err;
    s.n = err ? errlen : 0;
    s.len = 0;
    s_add(&s, "option --");
    s_add(&s, name);
    s_add(&s, " must be ");
    s_add(&s, what);
    return -1;
}

int iwip_bench_config_check(const iwip_bench_config *c, char *err, size_t errlen)
{
    if (!(c->modes & 3) || (c->modes & ~3u))
        return opt_fail(err, errlen, "mode", "lockstep, realtime or any");
    if (!(c->tau_limit >= 0.0 && c->tau_limit <= IWIP_TORQUE_BOUND))
        return opt_fail(err, errlen, "tau-limit", "in [0, 1000] N.m");
    if (!(c->watchdog > 0.0 && c->watchdog <= 10.0))
        return opt_fail(err, errlen, "watchdog", "in (0, 10000] ms");
    if (!(c->period >= 1e-4 && c->period <= 1.0))
        return opt_fail(err, errlen, "period", "in [0.1, 1000] ms");
    if (!(c->max_step > 0.0 && c->max_step <= 1.0))
        return opt_fail(err, errlen, "max-step", "in (0, 1] s");
    if (!(c->session_timeout > 0.0 && c->session_timeout <= 86400.0))
        return opt_fail(err, errlen, "session-timeout", "in (0, 86400] s");
    return 0;
}

uint64_t iwip__us(double s) { return (uint64_t)(s * 1e6 + 0.5); }

void iwip__logline(iwip_bench *b, const char *a, uint32_t sid, const char *t)
{
    char line[160];
    sbuf s;
    if (!b->hal->log)
        return;
    s.p = line;
    s.n = sizeof line;
    s.len = 0;
    line[0] = 0;
    if (sid) {
        s_add(&s, "session ");
        s_hex32(&s, sid);
        s_add(&s, " ");
    }
    s_add(&s, a);
    s_add(&s, t);
    b->hal->log(b->hal->ctx, line);
}

void iwip_bench_init(iwip_bench *b, const iwip_bench_config *c, const iwip_hal *hal, const uint8_t *key,
                     size_t keylen)
{
    uint8_t secret[32];
    memset(b, 0, sizeof *b);
    b->cfg = *c;
    b->hal = hal;
    iwip_hmac_prepare(&b->key, key, keylen);
    if (hal->random(hal->ctx, secret, sizeof secret) == 0) { /* R23a: the cookie secret, per start */
        iwip_hmac_prepare(&b->cookie_key, secret, sizeof secret);
        b->have_cookie_key = 1;
    }
    iwip_wipe(secret, sizeof secret);
}

void iwip_key_id(const uint8_t *key, size_t keylen, char out[9])
{
    static const char hex[] = "0123456789abcdef";
    iwip_sha256_ctx c;
    uint8_t h[32];
    int i;
    iwip_sha256_init(&c);
    iwip_sha256_update(&c, LABEL_KEYID, LEN(LABEL_KEYID));
    iwip_sha256_update(&c, key, keylen);
    iwip_sha256_final(&c, h);
    for (i = 0; i < 4; i++) {
        out[2 * i] = hex[h[i] >> 4];
        out[2 * i + 1] = hex[h[i] & 15];
    }
    out[8] = 0;
}

uint64_t iwip_bench_accepted(const iwip_bench *b)
{
    return b->counts[IWIP_C_ACC_HELLO] + b->counts[IWIP_C_ACC_COMMAND] + b->counts[IWIP_C_ACC_HEARTBEAT] +
           b->counts[IWIP_C_ACC_BYE];
}

uint64_t iwip_bench_rejected(const iwip_bench *b)
{
    uint64_t n = 0;
    int i;
    for (i = IWIP_C_REJ_TRUNCATED; i <= IWIP_C_REJ_PEER; i++)
        n += b->counts[i];
    return n;
}

static void kdf(const iwip_hmac_key *k, const char *label, size_t llen, const uint8_t *nc, const uint8_t *nb,
                uint32_t sid, uint8_t out[32])
{
    uint8_t msg[10 + 2 * IWGP_NONCE + 4]; /* R10: 46 bytes */
    memcpy(msg, label, llen);
    memcpy(msg + llen, nc, IWGP_NONCE);
    memcpy(msg + llen + IWGP_NONCE, nb, IWGP_NONCE);
    iwgp_put_u32(msg + llen + 2 * IWGP_NONCE, sid);
    iwip_hmac_2(k, msg, llen + 2 * IWGP_NONCE + 4, NULL, 0, out);
}

void iwip_session_keys(const uint8_t *key, size_t keylen, const uint8_t nonce_c[16], const uint8_t nonce_b[16],
                       uint32_t session, uint8_t k_c2b[32], uint8_t k_b2c[32])
{
    iwip_hmac_key k;
    iwip_hmac_prepare(&k, key, keylen);
    kdf(&k, LABEL_C2B, LEN(LABEL_C2B), nonce_c, nonce_b, session, k_c2b);
    kdf(&k, LABEL_B2C, LEN(LABEL_B2C), nonce_c, nonce_b, session, k_b2c);
    iwip_wipe(&k, sizeof k);
}

/* ---------------------------------------------------------------- sending */

void iwip__tag_and_send(iwip_bench *b, const iwip_hmac_key *k, uint8_t *d, size_t n, const iwip_addr *to)
{
    if (k)
        iwip_hmac_2(k, d, n - IWGP_TAG, NULL, 0, d + n - IWGP_TAG);
    else
        memset(d + n - IWGP_TAG, 0, IWGP_TAG);
    b->hal->send(b->hal->ctx, d, n, to);
}

/* R31, R32: an ERROR answering the HELLO with `nonce`; tagged with K, or a zero tag for AUTH (R33). */
static void send_error(iwip_bench *b, uint32_t code, const uint8_t *nonce, const char *text, const iwip_addr *to)
{
    uint8_t d[IWGP_SIZE_ERROR];
    size_t i;
    memset(d, 0, sizeof d);
    iwgp_put_header(d, IWGP_ERROR, 0, 0);
    iwgp_put_u32(d + E_CODE, code);
    memcpy(d + E_NONCE, nonce, IWGP_NONCE);
    for (i = 0; text[i] && i < E_TEXT_LEN - 1; i++) /* at most 47 bytes: byte 47 stays NUL */
        d[E_TEXT + i] = (uint8_t)((text[i] >= 0x20 && text[i] <= 0x7e) ? text[i] : '?');
    iwip__tag_and_send(b, code == IWGP_ERR_AUTH ? NULL : &b->key, d, sizeof d, to);
}

/* R23a: the cookie, the first 16 bytes of HMAC(secret, "IWGP/3 cookie" | source | nonce_c | time_le64). */
static void cookie_mac(const iwip_bench *b, const iwip_addr *from, const uint8_t *nonce, uint64_t t,
                       uint8_t out[IWIP_COOKIE_SIZE])
{
    uint8_t msg[LEN(LABEL_COOKIE) + IWIP_ADDR_MAX + IWGP_NONCE + 8], mac[32];
    size_t n = LEN(LABEL_COOKIE);
    memcpy(msg, LABEL_COOKIE, n);
    memcpy(msg + n, from->b, from->len);
    n += from->len;
    memcpy(msg + n, nonce, IWGP_NONCE);
    n += IWGP_NONCE;
    iwgp_put_u64(msg + n, t);
    iwip_hmac_2(&b->cookie_key, msg, n + 8, NULL, 0, mac);
    memcpy(out, mac, IWIP_COOKIE_SIZE);
}

/* R23a: the stateless answer to a HELLO without a valid cookie, tagged with K. */
static void send_cookie(iwip_bench *b, const uint8_t *nonce, uint64_t now, const iwip_addr *to)
{
    uint8_t d[IWGP_SIZE_COOKIE];
    memset(d, 0, sizeof d);
    iwgp_put_header(d, IWGP_COOKIE, 0, 0);
    memcpy(d + K_NONCE, nonce, IWGP_NONCE);
    iwgp_put_u64(d + K_TIME, now);
    cookie_mac(b, to, nonce, now, d + K_COOKIE);
    iwip__tag_and_send(b, &b->key, d, sizeof d, to);
}

/* R22b: log lines caused by HELLOs, at most one per IWIP_HELLO_LOG_INTERVAL_US. */
static void hello_log(iwip_bench *b, uint64_t now, const char *a, uint32_t sid, const char *t)
{
    if (b->hello_logged && now - b->hello_logged_us < IWIP_HELLO_LOG_INTERVAL_US) {
        b->counts[IWIP_C_LOG_SUPPRESSED]++;
        return;
    }
    b->hello_logged = 1;
    b->hello_logged_us = now;
    iwip__logline(b, a, sid, t);
}

/* ---------------------------------------------------------------- sessions */

static int addr_eq(const iwip_addr *a, const iwip_addr *b)
{
    return a->len == b->len && memcmp(a->b, b->b, a->len) == 0;
}

static void wipe_session(iwip_session *s) { iwip_wipe(s, sizeof *s); }

void iwip__stop_actuating(iwip_bench *b) { b->hal->apply_torque(b->hal->ctx, 0.0, 0.0, 0.0); }

/* End s (active or pending); a BYE with `reason` to its peer if reason >= 0 and a seq is left (R47). */
static void end_session(iwip_bench *b, iwip_session *s, int reason, const char *why)
{
    if (!s->used)
        return;
    if (reason >= 0 && s->tx_seq + 1u < IWIP_SEQ_MAX) {
        uint8_t r[IWGP_SIZE_BYE];
        memset(r, 0, sizeof r);
        iwgp_put_header(r, IWGP_BYE, s->id, ++s->tx_seq);
        iwgp_put_u32(r + B_REASON, (uint32_t)reason);
        iwip__tag_and_send(b, &s->k_b2c, r, sizeof r, &s->peer);
    }
    if (s == &b->active) {
        iwip__stop_actuating(b);
        iwip__logline(b, "ended: ", s->id, why);
        b->counts[IWIP_C_SESS_ENDED]++;
    } else {
        b->counts[IWIP_C_SESS_PENDING_DISCARDED]++;
    }
    wipe_session(s);
}

/* Next tx seq of s, or 0 after ending s with BYE SEQ_EXHAUSTED (R36). */
uint32_t iwip__next_seq(iwip_bench *b, iwip_session *s)
{
    if (s->tx_seq + 1u >= IWIP_SEQ_MAX) {
        uint8_t r[IWGP_SIZE_BYE];
        memset(r, 0, sizeof r);
        iwgp_put_header(r, IWGP_BYE, s->id, IWIP_SEQ_MAX);
        iwgp_put_u32(r + B_REASON, IWIP_BYE_SEQ_EXHAUSTED);
        iwip__tag_and_send(b, &s->k_b2c, r, sizeof r, &s->peer);
        end_session(b, s, -1, "sequence numbers used up");
        return 0;
    }
    return ++s->tx_seq;
}

/* R25: the pending session's first datagram was accepted: it becomes the active one. */
static void promote(iwip_bench *b)
{
    if (b->active.used) {
        b->counts[IWIP_C_SESS_TAKEN_OVER]++;
        end_session(b, &b->active, IWIP_BYE_TAKEN_OVER, "taken over by a confirmed new session");
    }
    b->active = b->pending;
    wipe_session(&b->pending);
    b->hal->activate(b->hal->ctx);
    iwip__stop_actuating(b);
    b->counts[IWIP_C_SESS_OPENED]++;
    iwip__logline(b, "active: mode=", b->active.id, b->active.mode == IWGP_REALTIME ? "realtime" : "lockstep");
}

static void derive(const iwip_bench *b, iwip_hmac_key *out, const char *label, size_t llen, const uint8_t *nc,
                   const uint8_t *nb, uint32_t sid)
{
    uint8_t ks[32];
    kdf(&b->key, label, llen, nc, nb, sid, ks);
    iwip_hmac_prepare(out, ks, sizeof ks);
    iwip_wipe(ks, sizeof ks);
}

int iwip__all_finite(const double *v, int n)
{
    int i;
    for (i = 0; i < n; i++)
        if (!isfinite(v[i]))
            return 0;
    return 1;
}

static void read_config(const uint8_t *d, iwip_plant_config *pc, double x0[4])
{
    const uint8_t *f = d + H_F64, *u = d + H_U32;
    int i;
    memset(pc, 0, sizeof *pc); /* max_step and the motor are not in a HELLO: 0 (R45 table) */
    pc->p.i1 = iwgp_get_f64(f + 0);
    pc->p.i2 = iwgp_get_f64(f + 8);
    pc->p.l = iwgp_get_f64(f + 16);
    pc->p.L = iwgp_get_f64(f + 24);
    pc->p.m = iwgp_get_f64(f + 32);
    pc->p.M = iwgp_get_f64(f + 40);
    pc->p.g = iwgp_get_f64(f + 48);
    for (i = 0; i < 4; i++)
        x0[i] = iwgp_get_f64(f + 56 + 8 * i);
    pc->tau_max = iwgp_get_f64(f + 88);
    pc->b_visc = iwgp_get_f64(f + 96);
    pc->tau_coulomb = iwgp_get_f64(f + 104);
    pc->noise_std = iwgp_get_f64(f + 112);
    pc->substeps = iwgp_get_u32(u);
    pc->encoder_cpr = iwgp_get_u32(u + 4);
    pc->seed = (int32_t)iwgp_get_u32(u + 8); /* i32 on the wire (two's complement) */
    pc->delay_steps = iwgp_get_u32(u + 12);
}

/* A verified HELLO (R22-R24). */
static void on_hello(iwip_bench *b, const uint8_t *d, const iwip_addr *from, uint64_t now)
{
    const uint8_t *nonce = d + H_NONCE;
    unsigned mode = d[H_MODE];
    iwip_session *p = &b->pending, *a = &b->active;
    iwip_plant_config pc;
    double x0[4] = {0, 0, 0, 0}, y0[4];
    char err[64];
    uint8_t bnonce[IWGP_NONCE], sidb[4];
    uint32_t sid = 0;
    uint64_t ctime = iwgp_get_u64(d + H_COOKIE_TIME);
    uint8_t want[IWIP_COOKIE_SIZE];
    int applied, i, tries, has_cookie = (d[H_FLAGS] & H_HAS_COOKIE) != 0;

    if (p->used && memcmp(p->client_nonce, nonce, IWGP_NONCE) == 0) { /* R23: a retry of the pending HELLO */
        if (!addr_eq(&p->peer, from)) {
            b->counts[IWIP_C_REJ_REPLAYED]++;
        } else if (p->ack_retransmits >= IWIP_RETRANSMIT_MAX) {
            b->counts[IWIP_C_REJ_DUPLICATE]++;
        } else {
            p->ack_retransmits++;
            b->counts[IWIP_C_RETX_HELLO_ACK]++;
            b->hal->send(b->hal->ctx, p->ack, IWGP_SIZE_HELLO_ACK, from);
        }
        return;
    }
    if (a->used && memcmp(a->client_nonce, nonce, IWGP_NONCE) == 0) {
        b->counts[addr_eq(&a->peer, from) ? IWIP_C_REJ_DUPLICATE : IWIP_C_REJ_REPLAYED]++;
        return;
    }
    if (!b->have_cookie_key) { /* no cookie secret: no session can be offered */
        b->counts[IWIP_C_SAFETY_EXCEPTION]++;
        return;
    }
    if (has_cookie && ctime <= now && now - ctime <= IWIP_COOKIE_LIFETIME_US)
        cookie_mac(b, from, nonce, ctime, want);
    if (!has_cookie || ctime > now || now - ctime > IWIP_COOKIE_LIFETIME_US ||
        !iwip_ct_equal(want, d + H_COOKIE, IWIP_COOKIE_SIZE)) { /* R23a: answer statelessly */
        b->counts[IWIP_C_COOKIE_SENT]++;
        if (has_cookie)
            b->counts[IWIP_C_COOKIE_INVALID]++;
        send_cookie(b, nonce, now, from);
        return;
    }
    if (p->used && ctime <= p->cookie_time) { /* R23b: a cookie older than the pending session's */
        b->counts[IWIP_C_REJ_REPLAYED]++;
        return;
    }
    b->counts[IWIP_C_ACC_HELLO]++;
    if (mode > 1 || !(b->cfg.modes & (1u << mode)) || (mode == IWGP_LOCKSTEP && !b->hal->advance)) {
        b->counts[IWIP_C_REFUSED_HELLO]++;
        send_error(b, IWGP_ERR_MODE, nonce,
                   mode > 1 ? "unknown mode (0 lockstep, 1 real time)"
                            : (mode ? "mode 1 (real time) not offered by this bench"
                                    : "mode 0 (lockstep) not offered by this bench"),
                   from);
        hello_log(b, now, "HELLO refused: mode not offered", 0, "");
        return;
    }
    err[0] = 0;
    if ((d[H_FLAGS] & H_CONFIG_VALID) && b->cfg.accept_config) {
        read_config(d, &pc, x0);
        applied = b->hal->prepare(b->hal->ctx, &pc, x0, y0, err, sizeof err);
    } else {
        applied = b->hal->prepare(b->hal->ctx, NULL, x0, y0, err, sizeof err);
    }
    if (applied >= 0 && !iwip__all_finite(y0, 4)) {
        /* the port accepted a plant it should have refused (hal.h): the pending plant is replaced */
        applied = -1;
        memcpy(err, "initial measurement is not finite", 34);
        end_session(b, p, -1, "its plant was replaced by a refused configuration");
    }
    if (applied < 0) {
        b->counts[IWIP_C_REFUSED_HELLO]++;
        send_error(b, IWGP_ERR_CONFIG, nonce, err[0] ? err : "configuration refused", from);
        hello_log(b, now, "HELLO refused: ", 0, err);
        return;
    }
    /* prepare() has replaced the pending slot's plant: from here on the old pending session is gone */
    for (tries = 0; sid == 0 || (a->used && sid == a->id) || (p->used && sid == p->id); tries++) {
        if (tries > 64 || b->hal->random(b->hal->ctx, sidb, 4) != 0) {
            b->counts[IWIP_C_SAFETY_EXCEPTION]++;
            end_session(b, p, -1, "no random bytes for a new session");
            return;
        }
        sid = iwgp_get_u32(sidb);
    }
    if (b->hal->random(b->hal->ctx, bnonce, IWGP_NONCE) != 0) {
        b->counts[IWIP_C_SAFETY_EXCEPTION]++;
        end_session(b, p, -1, "no random bytes for a new session");
        return;
    }
    if (p->used)
        end_session(b, p, -1, "replaced by a new pending session");
    p->used = 1;
    p->rx_bits = 1u; /* R36a: seq 0 counts as seen (accepted before the first datagram) */
    p->mode = (uint8_t)mode;
    p->id = sid;
    p->peer = *from;
    memcpy(p->client_nonce, nonce, IWGP_NONCE);
    derive(b, &p->k_c2b, LABEL_C2B, LEN(LABEL_C2B), nonce, bnonce, sid);
    derive(b, &p->k_b2c, LABEL_B2C, LEN(LABEL_B2C), nonce, bnonce, sid);
    p->created_us = p->last_rx_us = now;
    p->cookie_time = ctime;
    memcpy(p->y, y0, sizeof p->y);
    iwgp_put_header(p->ack, IWGP_HELLO_ACK, sid, 0);
    memcpy(p->ack + A_NONCE, nonce, IWGP_NONCE);
    memcpy(p->ack + A_BNONCE, bnonce, IWGP_NONCE);
    p->ack[A_MODE] = (uint8_t)mode; /* R22: the HELLO's mode, never another */
    p->ack[A_FLAGS] = applied ? 1 : 0;
    iwgp_put_u16(p->ack + A_FLAGS + 1, 0);
    iwgp_put_f64(p->ack + A_PERIOD, b->cfg.period);
    iwgp_put_f64(p->ack + A_TAU_LIMIT, b->cfg.tau_limit);
    iwgp_put_f64(p->ack + A_WATCHDOG, b->cfg.watchdog);
    iwgp_put_f64(p->ack + A_MAX_STEP, b->cfg.max_step);
    for (i = 0; i < 4; i++)
        iwgp_put_f64(p->ack + A_Y0 + 8 * i, y0[i]);
    b->counts[IWIP_C_SESS_PENDING]++;
    hello_log(b, now, "offered (pending until its first datagram)", sid, "");
    iwip__tag_and_send(b, &b->key, p->ack, IWGP_SIZE_HELLO_ACK, from);
    iwip_wipe(bnonce, sizeof bnonce);
}

/* ---------------------------------------------------------------- receive path (R21) */

static void in_session(iwip_bench *b, const uint8_t *d, size_t n, unsigned type, const iwip_addr *from,
                       uint64_t now)
{
    uint32_t sid = iwgp_get_u32(d + IWGP_OFF_SESSION), seq = iwgp_get_u32(d + IWGP_OFF_SEQ);
    iwip_session *s;
    uint8_t tag[IWGP_TAG];
    int from_peer;
    /* 7: session */
    if (b->active.used && sid == b->active.id)
        s = &b->active;
    else if (b->pending.used && sid == b->pending.id)
        s = &b->pending;
    else {
        b->counts[IWIP_C_REJ_SESSION]++;
        return;
    }
    /* 8: tag with that session's K_c2b */
    iwip_hmac_2(&s->k_c2b, d, n - IWGP_TAG, NULL, 0, tag);
    if (!iwip_ct_equal(tag, d + n - IWGP_TAG, IWGP_TAG)) {
        b->counts[IWIP_C_REJ_AUTH]++;
        return;
    }
    if (seq == IWIP_SEQ_MAX && type != IWGP_BYE) { /* R36b: reserved for the final BYE */
        b->counts[IWIP_C_REJ_REPLAYED]++;
        return;
    }
    from_peer = addr_eq(from, &s->peer);
    /* 9: the lockstep retry rule first (R38), then seq > highest (R37) */
    if (type == IWGP_COMMAND && s->mode == IWGP_LOCKSTEP && s->have_reply && seq == s->reply_seq && from_peer) {
        if (s->retransmits >= IWIP_RETRANSMIT_MAX) {
            b->counts[IWIP_C_REJ_DUPLICATE]++;
            return;
        }
        s->retransmits++;
        b->counts[IWIP_C_RETX_REPLY]++;
        b->hal->send(b->hal->ctx, s->reply, IWGP_SIZE_REPLY, from); /* no idle refresh (R38) */
        return;
    }
    if (seq <= s->rx_highest) {
        uint32_t dist = s->rx_highest - seq;
        int seen = dist == 0 || (dist < WINDOW && ((s->rx_bits >> dist) & 1u));
        if (dist >= WINDOW || (seen && !from_peer))
            b->counts[IWIP_C_REJ_REPLAYED]++;
        else if (seen)
            b->counts[IWIP_C_REJ_DUPLICATE]++;
        else
            b->counts[IWIP_C_REJ_OUT_OF_ORDER]++;
        return;
    }
    /* 10: peer */
    if (!from_peer) {
        b->counts[IWIP_C_REJ_PEER]++;
        return;
    }
    {
        uint32_t dist = seq - s->rx_highest; /* >= 1; a shift by >= 64 is never evaluated (R37) */
        s->rx_bits = dist >= WINDOW ? 1u : ((s->rx_bits << dist) | 1u);
        s->rx_highest = seq;
    }
    s->last_rx_us = now;
    if (s == &b->pending) {
        promote(b);
        s = &b->active;
    }
    if (type == IWGP_COMMAND) {
        b->counts[IWIP_C_ACC_COMMAND]++;
        if (s->mode == IWGP_LOCKSTEP)
            iwip__lockstep_command(b, s, seq, d, from);
        else
            iwip__rt_command(b, s, seq, d, now, from);
    } else if (type == IWGP_HEARTBEAT) { /* R46: answer, do not feed the watchdog */
        uint8_t r[IWGP_SIZE_HEARTBEAT];
        uint32_t tx;
        b->counts[IWIP_C_ACC_HEARTBEAT]++;
        tx = iwip__next_seq(b, s);
        if (!tx)
            return;
        memset(r, 0, sizeof r);
        iwgp_put_header(r, IWGP_HEARTBEAT, s->id, tx);
        iwgp_put_f64(r + HB_TIME, s->bench_time);
        iwgp_put_u32(r + HB_STATUS, iwip__status_word(s, s->mode == IWGP_REALTIME && s->cmd_clamped));
        iwgp_put_u32(r + HB_ECHO, seq);
        iwip__tag_and_send(b, &s->k_b2c, r, sizeof r, from);
    } else { /* BYE: answer with BYE NORMAL and end the session, torque 0 (R47) */
        b->counts[IWIP_C_ACC_BYE]++;
        end_session(b, s, IWIP_BYE_NORMAL, "BYE");
    }
}

/* R33: at most one advisory per 100 ms per source and 100 per second in total. */
static int advisory_allowed(iwip_bench *b, const iwip_addr *from, uint64_t now)
{
    iwip_advisory_src *slot = NULL;
    int i;
    if (now - b->advisory_window_us >= 1000000u) {
        b->advisory_window_us = now;
        b->advisory_count = 0;
    }
    if (b->advisory_count >= IWIP_ADVISORY_PER_SECOND)
        return 0;
    for (i = 0; i < IWIP_ADVISORY_SOURCES; i++) {
        iwip_advisory_src *e = &b->advisory_src[i];
        if (e->addr.len && addr_eq(&e->addr, from)) {
            if (now - e->last_us < IWIP_ADVISORY_INTERVAL_US)
                return 0;
            slot = e;
            break;
        }
    }
    if (!slot) /* a free slot, or one whose 100 ms are over: never forget a source inside its interval */
        for (i = 0; i < IWIP_ADVISORY_SOURCES && !slot; i++) {
            iwip_advisory_src *e = &b->advisory_src[i];
            if (!e->addr.len || now - e->last_us >= IWIP_ADVISORY_INTERVAL_US)
                slot = e;
        }
    if (!slot)
        return 0;
    slot->addr = *from;
    slot->last_us = now;
    b->advisory_count++;
    return 1;
}

void iwip_bench_receive(iwip_bench *b, const uint8_t *d, size_t n, const iwip_addr *from, uint64_t rx_us)
{
    unsigned type;
    size_t want;
    iwip__run_ticks(b, rx_us); /* R42: every tick due before this arrival, with the previous command */
    if (n < IWGP_HEADER) { /* 1 */
        b->counts[IWIP_C_REJ_TRUNCATED]++;
        return;
    }
    if (memcmp(d, "IWGP", 4) != 0) { /* 2 */
        b->counts[IWIP_C_REJ_BAD_MAGIC]++;
        return;
    }
    if (d[IWGP_OFF_VERSION] != IWGP_VERSION) { /* 3, R3 */
        b->counts[IWIP_C_REJ_BAD_VERSION]++;
        if ((d[IWGP_OFF_VERSION] == 1 || d[IWGP_OFF_VERSION] == 2) && d[IWGP_OFF_TYPE] == IWGP_HELLO &&
            n == 212 && (!b->v1_logged || rx_us - b->v1_logged_us > 10000000u)) {
            b->v1_logged = 1;
            b->v1_logged_us = rx_us;
            iwip__logline(b, d[IWGP_OFF_VERSION] == 1 ? "IWGP/1 HELLO refused: this bench speaks IWGP/3"
                                                      : "IWGP/2 HELLO refused: this bench speaks IWGP/3",
                          0, "");
        }
        return;
    }
    type = d[IWGP_OFF_TYPE];
    want = iwgp_size(type);
    if (want == 0) { /* 4 */
        b->counts[IWIP_C_REJ_BAD_TYPE]++;
        return;
    }
    if (n != want) { /* 5 */
        b->counts[n < want ? IWIP_C_REJ_TRUNCATED : IWIP_C_REJ_OVERSIZED]++;
        return;
    }
    if (type != IWGP_HELLO && type != IWGP_COMMAND && type != IWGP_HEARTBEAT && type != IWGP_BYE) { /* 6 */
        b->counts[IWIP_C_REJ_UNEXPECTED]++;
        return;
    }
    if (type == IWGP_HELLO) {
        uint8_t tag[IWGP_TAG];
        iwip_hmac_2(&b->key, d, n - IWGP_TAG, NULL, 0, tag);
        if (!iwip_ct_equal(tag, d + n - IWGP_TAG, IWGP_TAG)) { /* 8 */
            b->counts[IWIP_C_REJ_AUTH]++;
            if (advisory_allowed(b, from, rx_us)) {
                b->counts[IWIP_C_ADVISORY_SENT]++;
                send_error(b, IWGP_ERR_AUTH, d + H_NONCE, "HELLO tag does not verify: wrong key", from);
            } else {
                b->counts[IWIP_C_ADVISORY_SUPPRESSED]++;
            }
            return;
        }
        on_hello(b, d, from, rx_us); /* 11: the nonce rules */
        return;
    }
    in_session(b, d, n, type, from, rx_us);
}

void iwip_bench_poll(iwip_bench *b)
{
    uint64_t now = b->hal->now_us(b->hal->ctx);
    iwip__run_ticks(b, now);
    if (b->active.used && now - b->active.last_rx_us > iwip__us(b->cfg.session_timeout))
        end_session(b, &b->active, IWIP_BYE_IDLE, "idle timeout"); /* R48 */
    if (b->pending.used && now - b->pending.created_us > IWIP_PENDING_TIMEOUT_US)
        end_session(b, &b->pending, -1, "not confirmed"); /* R26: silently */
}

uint64_t iwip_bench_next_due_us(const iwip_bench *b)
{
    const iwip_session *s = &b->active;
    uint64_t next = UINT64_MAX;
    if (s->used) {
        next = s->last_rx_us + iwip__us(b->cfg.session_timeout) + 1;
        if (s->mode == IWGP_REALTIME && s->started) {
            uint64_t t = s->t0_us + (s->ticks + 1) * iwip__us(b->cfg.period);
            if (t < next)
                next = t;
        }
    }
    if (b->pending.used) {
        uint64_t t = b->pending.created_us + IWIP_PENDING_TIMEOUT_US + 1;
        if (t < next)
            next = t;
    }
    return next;
}

void iwip_bench_shutdown(iwip_bench *b)
{
    end_session(b, &b->active, IWIP_BYE_SHUTDOWN, "bench shutdown");
    if (b->pending.used)
        wipe_session(&b->pending);
    iwip_wipe(&b->key, sizeof b->key);
}
