/* IWGP/3 bench core, part 2: bounds and the FAULT latch (R45, R50-R52), real time at tick time
 * (R41-R44), lockstep exactly once (R38, R40). See bench.c for sessions and the receive path. */
#include "bench_int.h"

#include <math.h>
#include <string.h>

/* ---------------------------------------------------------------- safety (R45, R50, R51) */

uint32_t iwip__status_word(const iwip_session *s, int clamped)
{
    uint32_t w = s->status | (clamped ? (uint32_t)IWGP_ST_CLAMPED : 0u);
    if (w & IWGP_ST_FAULT)
        w |= (uint32_t)s->fault_cause << 8;
    return w;
}

void iwip__fault(iwip_bench *b, iwip_session *s, int cause)
{
    if (!(s->status & IWGP_ST_FAULT)) {
        static const char *const text[] = {"", "non-finite t, h, tau, d1 or d2", "step h outside (0, max_step]",
                                           "torque or push beyond 1000 N.m", "non-finite plant state",
                                           "internal error", "basis names no sample of this session"};
        s->fault_cause = (uint8_t)cause;
        s->status |= IWGP_ST_FAULT;
        iwip__logline(b, "FAULT latched, torque 0: ", s->id, text[cause]);
    }
    b->counts[IWIP_C_SAFETY_FAULT]++;
    iwip__stop_actuating(b);
}

/* R45, R45a on a COMMAND: the cause (0 = within bounds); tau clamped to tau_limit, *clamped set.
 * rt: the real-time session whose samples the basis must name (lockstep: NULL, the basis is ignored). */
int iwip__check_command(iwip_bench *b, const iwip_session *rt, const uint8_t *d, double c[3], int *clamped)
{
    double t = iwgp_get_f64(d + C_T), h = iwgp_get_f64(d + C_H), lim = b->cfg.tau_limit;
    double basis = rt ? iwgp_get_f64(d + C_BASIS) : 0.0;
    c[0] = iwgp_get_f64(d + C_TAU);
    c[1] = iwgp_get_f64(d + C_D1);
    c[2] = iwgp_get_f64(d + C_D2);
    *clamped = 0;
    if (!(isfinite(t) && isfinite(h) && iwip__all_finite(c, 3) && isfinite(basis)))
        return IWIP_CAUSE_NONFINITE;
    if (!(h > 0.0 && h <= b->cfg.max_step))
        return IWIP_CAUSE_STEP;
    if (lim > 0.0 && fabs(c[0]) > lim) {
        c[0] = copysign(lim, c[0]);
        *clamped = 1;
        b->counts[IWIP_C_SAFETY_CLAMPED]++;
    }
    if (fabs(c[0]) > IWIP_TORQUE_BOUND || fabs(c[1]) > IWIP_TORQUE_BOUND || fabs(c[2]) > IWIP_TORQUE_BOUND)
        return IWIP_CAUSE_TORQUE;
    if (rt && !(basis >= 0.0 && basis <= rt->bench_time + 0.5 * b->cfg.period))
        return IWIP_CAUSE_BASIS; /* names a sample not yet taken */
    return IWIP_CAUSE_NONE;
}

/* ---------------------------------------------------------------- real time (R41-R44) */

static uint64_t period_us(const iwip_bench *b) { return iwip__us(b->cfg.period); }

/* Run every tick t_k = t0 + k period <= now, each with the command and the watchdog as of t_k (R42). */
void iwip__run_ticks(iwip_bench *b, uint64_t now)
{
    iwip_session *s = &b->active;
    uint64_t per, due, wd = iwip__us(b->cfg.watchdog);
    if (!s->used || s->mode != IWGP_REALTIME || !s->started || now < s->t0_us)
        return;
    per = period_us(b);
    due = (now - s->t0_us) / per;
    if (due > s->ticks + 1)
        b->counts[IWIP_C_RT_LATE] += due - s->ticks - 1;
    while (s->ticks < due) {
        uint64_t k = s->ticks + 1, t_k = s->t0_us + k * per;
        double tau = 0.0, d1 = 0.0, d2 = 0.0, y[4];
        if (s->status & IWGP_ST_FAULT) {
            /* torque 0 */
        } else if (t_k - s->cmd_arrival_us > wd || t_k - s->cmd_basis_us > wd) { /* R44 */
            if (!s->in_trip) {
                s->in_trip = 1;
                b->counts[IWIP_C_SAFETY_WATCHDOG]++;
            }
            s->status |= IWGP_ST_WATCHDOG;
        } else {
            s->in_trip = 0;
            tau = s->cmd[0];
            d1 = s->cmd[1];
            d2 = s->cmd[2];
        }
        b->hal->apply_torque(b->hal->ctx, tau, d1, d2);
        if (s->fault_cause != IWIP_CAUSE_STATE) { /* a non-finite plant is not stepped again (R50) */
            if (b->hal->advance && b->hal->advance(b->hal->ctx, b->cfg.period) != 0) {
                b->counts[IWIP_C_SAFETY_EXCEPTION]++;
                iwip__fault(b, s, IWIP_CAUSE_INTERNAL);
            }
            b->hal->read_sensors(b->hal->ctx, y);
            if (iwip__all_finite(y, 4))
                memcpy(s->y, y, sizeof s->y);
            else
                iwip__fault(b, s, IWIP_CAUSE_STATE);
        }
        s->ticks = k;
        s->bench_time = (double)k * b->cfg.period;
        s->sample_us = t_k;
        b->counts[IWIP_C_RT_TICKS]++;
    }
}

static void put_reply(uint8_t *r, const iwip_session *s, uint32_t seq, uint32_t echo, uint32_t status,
                      const double y[4], double tau, double age)
{
    iwgp_put_header(r, IWGP_REPLY, s->id, seq);
    iwgp_put_u32(r + R_ECHO, echo);
    iwgp_put_u32(r + R_STATUS, status);
    iwgp_put_f64(r + R_TIME, s->bench_time);
    iwgp_put_f64(r + R_Y, y[0]);
    iwgp_put_f64(r + R_Y + 8, y[2]);
    iwgp_put_f64(r + R_Y + 16, y[1]);
    iwgp_put_f64(r + R_Y + 24, y[3]);
    iwgp_put_f64(r + R_TAU, tau);
    iwgp_put_f64(r + R_AGE, age);
}

void iwip__rt_command(iwip_bench *b, iwip_session *s, uint32_t echo, const uint8_t *d, uint64_t now,
                       const iwip_addr *to)
{
    uint8_t r[IWGP_SIZE_REPLY];
    double c[3], tau;
    int clamped, cause;
    uint32_t seq;
    if (!s->started) {
        s->started = 1;
        s->t0_us = now;
        s->sample_us = now;
    }
    cause = iwip__check_command(b, s, d, c, &clamped);
    if (cause)
        iwip__fault(b, s, cause); /* R43: this very REPLY carries FAULT */
    if (s->status & IWGP_ST_FAULT) {
        c[0] = c[1] = c[2] = 0.0;
        clamped = 0;
    } else { /* R44: the tick time of the sample the command was computed from */
        double kb = iwgp_get_f64(d + C_BASIS) / b->cfg.period + 0.5;
        s->cmd_basis_us = s->t0_us + (uint64_t)kb * period_us(b);
    }
    memcpy(s->cmd, c, sizeof s->cmd);
    s->cmd_clamped = (uint8_t)clamped;
    s->cmd_arrival_us = now;
    tau = c[0];
    if (!(s->status & IWGP_ST_FAULT) && now > s->cmd_basis_us && now - s->cmd_basis_us > iwip__us(b->cfg.watchdog)) {
        s->status |= IWGP_ST_WATCHDOG; /* R44: its sample is already too old: never applied */
        tau = 0.0;
    }
    seq = iwip__next_seq(b, s);
    if (!seq)
        return;
    put_reply(r, s, seq, echo, iwip__status_word(s, clamped), s->y, tau,
              now > s->sample_us ? (double)(now - s->sample_us) * 1e-6 : 0.0);
    s->status &= ~(uint32_t)IWGP_ST_WATCHDOG; /* latched until sent once in a REPLY (R44) */
    iwip__tag_and_send(b, &s->k_b2c, r, sizeof r, to);
}

/* ---------------------------------------------------------------- lockstep (R38, R40) */

void iwip__lockstep_command(iwip_bench *b, iwip_session *s, uint32_t echo, const uint8_t *d, const iwip_addr *to)
{
    double c[3], y[4];
    int clamped, cause = iwip__check_command(b, NULL, d, c, &clamped);
    uint32_t seq;
    if (cause)
        iwip__fault(b, s, cause);
    else if (s->status & IWGP_ST_FAULT)
        b->counts[IWIP_C_SAFETY_FAULT]++;
    if (s->status & IWGP_ST_FAULT) {
        c[0] = 0.0;
        clamped = 0; /* the last measurement again (s->y); the plant is not stepped */
    } else {
        double h = iwgp_get_f64(d + C_H);
        b->hal->apply_torque(b->hal->ctx, c[0], c[1], c[2]);
        if (b->hal->advance(b->hal->ctx, h) != 0) {
            b->counts[IWIP_C_SAFETY_EXCEPTION]++;
            iwip__fault(b, s, IWIP_CAUSE_INTERNAL);
            c[0] = 0.0;
            clamped = 0;
        } else {
            b->hal->read_sensors(b->hal->ctx, y);
            if (iwip__all_finite(y, 4)) {
                memcpy(s->y, y, sizeof s->y);
                s->bench_time = iwgp_get_f64(d + C_T) + h;
            } else { /* R50: the REPLY repeats the last finite measurement */
                iwip__fault(b, s, IWIP_CAUSE_STATE);
                c[0] = 0.0;
                clamped = 0;
            }
        }
        iwip__stop_actuating(b); /* R40: actuate for h (inside advance), then hold 0 until the next COMMAND */
    }
    seq = iwip__next_seq(b, s);
    if (!seq)
        return;
    put_reply(s->reply, s, seq, echo, iwip__status_word(s, clamped), s->y, c[0], 0.0);
    s->have_reply = 1;
    s->reply_seq = echo;
    s->retransmits = 0;
    iwip__tag_and_send(b, &s->k_b2c, s->reply, IWGP_SIZE_REPLY, to);
}

