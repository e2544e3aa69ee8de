/* The bench side of IWGP/3 (docs/gateway-protocol.md): sessions, replay rules, lockstep and
 * real-time modes, watchdog, torque clamp, FAULT latch, status bits, bounds, counters.
 *
 * Portable C99; no dynamic memory, no OS calls: everything goes through iwip_hal (hal.h).
 * Usage by a port:
 *     iwip_bench b;  iwip_bench_init(&b, &cfg, &hal, key, keylen);   (the key is copied
 *                                                                  into HMAC pad states only)
 *     on every received datagram: iwip_bench_receive(&b, data, n, &from, arrival_us);
 *     at least every iwip_bench_next_due_us(&b) and on every timer tick: iwip_bench_poll(&b);
 */
#ifndef IWIP_BENCH_H
#define IWIP_BENCH_H

#include <stddef.h>
#include <stdint.h>

#include "iwip/hal.h"
#include "iwip/sha256.h"
#include "iwip/wire.h"

/* Counters, named as in the spec's exit log ("rejected.<reason>", "accepted.<TYPE>", ...). */
#define IWIP_COUNTERS(X)                                                                                        \
    X(ACC_HELLO, "accepted.HELLO") X(ACC_COMMAND, "accepted.COMMAND") X(ACC_HEARTBEAT, "accepted.HEARTBEAT")     \
    X(ACC_BYE, "accepted.BYE")                                                                                 \
    X(REJ_TRUNCATED, "rejected.truncated") X(REJ_BAD_MAGIC, "rejected.bad_magic")                              \
    X(REJ_BAD_VERSION, "rejected.bad_version") X(REJ_BAD_TYPE, "rejected.bad_type")                            \
    X(REJ_OVERSIZED, "rejected.oversized") X(REJ_UNEXPECTED, "rejected.unexpected")                            \
    X(REJ_SESSION, "rejected.session") X(REJ_AUTH, "rejected.auth") X(REJ_REPLAYED, "rejected.replayed")        \
    X(REJ_DUPLICATE, "rejected.duplicate") X(REJ_OUT_OF_ORDER, "rejected.out_of_order")                         \
    X(REJ_PEER, "rejected.peer")                                                                               \
    X(RETX_REPLY, "retransmit.REPLY") X(RETX_HELLO_ACK, "retransmit.HELLO_ACK") X(REFUSED_HELLO, "refused.HELLO") \
    X(SAFETY_CLAMPED, "safety.clamped") X(SAFETY_FAULT, "safety.fault") X(SAFETY_EXCEPTION, "safety.exception")  \
    X(SAFETY_WATCHDOG, "safety.watchdog_trips") X(RT_TICKS, "rt.ticks") X(RT_LATE, "rt.late_ticks")             \
    X(SESS_PENDING, "session.pending") X(SESS_PENDING_DISCARDED, "session.pending_discarded")                   \
    X(SESS_OPENED, "session.opened") X(SESS_TAKEN_OVER, "session.taken_over") X(SESS_ENDED, "session.ended")    \
    X(ADVISORY_SENT, "advisory.sent") X(ADVISORY_SUPPRESSED, "advisory.suppressed")                             \
    X(COOKIE_SENT, "cookie.sent") X(COOKIE_INVALID, "cookie.invalid") X(LOG_SUPPRESSED, "log.suppressed")

enum iwip_counter {
#define IWIP_C_ENUM(id, name) IWIP_C_##id,
    IWIP_COUNTERS(IWIP_C_ENUM)
#undef IWIP_C_ENUM
    IWIP_C_N
};
extern const char *const iwip_counter_names[IWIP_C_N];

/* Limits of the spec (R33, R36, R38, R45, R26). */
#define IWIP_TORQUE_BOUND 1000.0       /* |tau| after the clamp, |d1|, |d2| [N.m] */
#define IWIP_RETRANSMIT_MAX 16u        /* cached REPLY / HELLO_ACK re-sends per seq / HELLO */
#define IWIP_SEQ_MAX 0xFFFFFFFFu       /* reserved for the final BYE SEQ_EXHAUSTED */
#define IWIP_PENDING_TIMEOUT_US 10000000u
#define IWIP_ADVISORY_INTERVAL_US 100000u /* per source */
#define IWIP_ADVISORY_PER_SECOND 100u     /* in total, per fixed 1 s window */
#define IWIP_COOKIE_LIFETIME_US 2000000u  /* R23a: a cookie is valid this long after it was issued */
#define IWIP_COOKIE_SIZE 16u
#define IWIP_HELLO_LOG_INTERVAL_US 100000u /* R22b: HELLO-caused log lines at most this often */
#ifndef IWIP_ADVISORY_SOURCES
#define IWIP_ADVISORY_SOURCES 32 /* sources remembered for the per-source limit */
#endif

enum iwip_fault_cause { IWIP_CAUSE_NONE, IWIP_CAUSE_NONFINITE, IWIP_CAUSE_STEP, IWIP_CAUSE_TORQUE, IWIP_CAUSE_STATE,
                        IWIP_CAUSE_INTERNAL, IWIP_CAUSE_BASIS };
enum iwip_bye_reason { IWIP_BYE_NORMAL, IWIP_BYE_TAKEN_OVER, IWIP_BYE_IDLE, IWIP_BYE_SHUTDOWN, IWIP_BYE_SEQ_EXHAUSTED };

/* Bench options (the CLI flags of a Linux port; constants on a microcontroller). R45 bounds. */
typedef struct {
    uint8_t modes;          /* bit 0: lockstep offered, bit 1: real time offered */
    uint8_t accept_config;  /* apply the HELLO's plant configuration (simulated benches) */
    double tau_limit;       /* torque clamp [N.m], 0 = none; <= 1000 */
    double watchdog;        /* [s] real time: no COMMAND for this long -> torque 0; (0, 10] */
    double period;          /* [s] real-time tick period; [1e-4, 1] */
    double max_step;        /* [s] largest COMMAND h; (0, 1] */
    double session_timeout; /* [s] idle expiry of the active session; (0, 86400] */
} iwip_bench_config;

void iwip_bench_default_config(iwip_bench_config *c);
/* Check the options; 0 if valid, else -1 and a message naming the option in err. */
int iwip_bench_config_check(const iwip_bench_config *c, char *err, size_t errlen);

typedef struct {
    uint8_t used;
    uint8_t mode;
    uint32_t id;
    iwip_addr peer;
    uint8_t client_nonce[IWGP_NONCE];
    iwip_hmac_key k_c2b, k_b2c; /* direction keys as HMAC pad states: verify c2b, tag b2c */
    uint8_t ack[IWGP_SIZE_HELLO_ACK];
    uint32_t ack_retransmits;
    uint64_t created_us, last_rx_us;
    uint64_t cookie_time; /* issue time [us] of the cookie that created this session (R23b) */
    double y[4];          /* the latest finite measurement (real time: of the latest tick) */
    uint32_t rx_highest; /* highest accepted seq (0: none yet; seq 0 is never accepted) */
    uint64_t rx_bits;    /* bit i: rx_highest - i was accepted (seq 0 counts as accepted, R36a) */
    uint32_t tx_seq;
    uint8_t reply[IWGP_SIZE_REPLY]; /* lockstep: the cached REPLY of the last COMMAND answered */
    uint8_t have_reply;
    uint32_t reply_seq, retransmits;
    double bench_time;
    uint32_t status;      /* latched WATCHDOG and FAULT */
    uint8_t fault_cause;  /* cause of the first FAULT (status bits 8-15) */
    /* real time */
    uint8_t started, in_trip, cmd_clamped;
    uint64_t t0_us, ticks, cmd_arrival_us, sample_us;
    uint64_t cmd_basis_us; /* tick time of the sample the command in force was computed from (R44) */
    double cmd[3]; /* tau (clamped), d1, d2 in force; zeros under FAULT */
} iwip_session;

typedef struct {
    iwip_addr addr;
    uint64_t last_us;
} iwip_advisory_src;

typedef struct {
    iwip_bench_config cfg;
    const iwip_hal *hal;
    iwip_hmac_key key; /* the long-term key, kept only as HMAC pad states */
    iwip_hmac_key cookie_key; /* R23a: the cookie secret (hal->random at init), as HMAC pad states */
    uint8_t have_cookie_key;  /* 0 if hal->random failed: every HELLO is dropped (counted) */
    uint64_t hello_logged_us;
    uint8_t hello_logged;
    iwip_session active, pending;
    uint64_t counts[IWIP_C_N];
    uint64_t advisory_window_us, v1_logged_us;
    uint32_t advisory_count;
    uint8_t v1_logged;
    iwip_advisory_src advisory_src[IWIP_ADVISORY_SOURCES];
} iwip_bench;

/* key: the shared long-term key (16..64 bytes recommended; any length works). Draws the cookie
 * secret (32 bytes) from hal->random. */
void iwip_bench_init(iwip_bench *b, const iwip_bench_config *c, const iwip_hal *hal, const uint8_t *key,
                     size_t keylen);
/* Handle one datagram received from `from` at monotonic time rx_us (the arrival time). */
void iwip_bench_receive(iwip_bench *b, const uint8_t *data, size_t n, const iwip_addr *from, uint64_t rx_us);
/* Run the real-time ticks due by now and expire idle sessions. */
void iwip_bench_poll(iwip_bench *b);
/* Monotonic time of the next thing to do (tick or expiry), UINT64_MAX if none. */
uint64_t iwip_bench_next_due_us(const iwip_bench *b);
/* End the active session (torque 0) and wipe the key material (shutdown). */
void iwip_bench_shutdown(iwip_bench *b);
/* Total accepted / rejected. */
uint64_t iwip_bench_accepted(const iwip_bench *b);
uint64_t iwip_bench_rejected(const iwip_bench *b);

/* R10: the raw direction keys of a session (test vectors; the core keeps only their HMAC pads). */
void iwip_session_keys(const uint8_t *key, size_t keylen, const uint8_t nonce_c[16], const uint8_t nonce_b[16],
                       uint32_t session, uint8_t k_c2b[32], uint8_t k_b2c[32]);
/* Key id for logs: first 8 hex digits of SHA-256("IWGP/1 key-id" || key) (R1); out gets 9 bytes incl. NUL. */
void iwip_key_id(const uint8_t *key, size_t keylen, char out[9]);

#endif
