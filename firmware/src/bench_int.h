/* Internals shared by bench.c (sessions, receive path) and modes.c (safety, real time, lockstep).
 * Not part of the API (include/iwip/bench.h); names start with iwip__. */
#ifndef IWIP_BENCH_INT_H
#define IWIP_BENCH_INT_H

#include "iwip/bench.h"

/* payload offsets from the start of the datagram */
#define H_NONCE 16 /* HELLO */
#define H_MODE 32
#define H_FLAGS 33
#define H_F64 44
#define H_U32 164
#define H_CONFIG_VALID 0x01u
#define H_HAS_COOKIE 0x02u
#define H_COOKIE_TIME 180
#define H_COOKIE 188
#define A_NONCE 16 /* HELLO_ACK */
#define A_BNONCE 32
#define A_MODE 48
#define A_FLAGS 49
#define A_PERIOD 52
#define A_TAU_LIMIT 60
#define A_WATCHDOG 68
#define A_MAX_STEP 76
#define A_Y0 84
#define C_T 16 /* COMMAND */
#define C_H 24
#define C_TAU 32
#define C_D1 40
#define C_D2 48
#define C_BASIS 56
#define R_ECHO 16 /* REPLY */
#define R_STATUS 20
#define R_TIME 24
#define R_Y 32 /* theta1, theta2, dtheta1, dtheta2 */
#define R_TAU 64
#define R_AGE 72
#define HB_TIME 16 /* HEARTBEAT */
#define HB_STATUS 24
#define HB_ECHO 28
#define B_REASON 16 /* BYE */
#define E_CODE 16 /* ERROR */
#define E_NONCE 24
#define E_TEXT 40
#define E_TEXT_LEN 48
#define K_NONCE 16 /* COOKIE */
#define K_TIME 32
#define K_COOKIE 40

#define WINDOW 64


uint64_t iwip__us(double s);
void iwip__logline(iwip_bench *b, const char *a, uint32_t sid, const char *t);
void iwip__tag_and_send(iwip_bench *b, const iwip_hmac_key *k, uint8_t *d, size_t n, const iwip_addr *to);
void iwip__stop_actuating(iwip_bench *b);
uint32_t iwip__next_seq(iwip_bench *b, iwip_session *s);
int iwip__all_finite(const double *v, int n);

uint32_t iwip__status_word(const iwip_session *s, int clamped);
void iwip__fault(iwip_bench *b, iwip_session *s, int cause);
int iwip__check_command(iwip_bench *b, const iwip_session *rt, const uint8_t *d, double c[3], int *clamped);
void iwip__run_ticks(iwip_bench *b, uint64_t now);
void iwip__rt_command(iwip_bench *b, iwip_session *s, uint32_t echo, const uint8_t *d, uint64_t now,
                      const iwip_addr *to);
void iwip__lockstep_command(iwip_bench *b, iwip_session *s, uint32_t echo, const uint8_t *d, const iwip_addr *to);

#endif
