/* LQRController: model and co-simulation state machine (see lqr_model.h). */
#include "lqr_model.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* The gains' defaults: the continuous-time LQR of (12) linearised at the upright with Table I,
 * Q = diag(1/0.05^2, 1/0.5^2, 1/50^2), R = 1/0.5^2 (Bryson's rule), rounded to 6 significant
 * digits; derived by src/iwip_fmu/export/lqr.py (lqr_gains), checked by tests/test_lqr_fmu.py. */
const lqr_var LQR_VARS[LQR_NVARS] = {
    {"theta1", LQR_INPUT, 0.0},
    {"dtheta1", LQR_INPUT, 0.0},
    {"dtheta2", LQR_INPUT, 0.0},
    {"d1_hat", LQR_INPUT, 0.0},
    {"d2_hat", LQR_INPUT, 0.0},
    {"tau_m", LQR_INPUT, 0.0},
    {"tau", LQR_OUTPUT, 0.0},
    {"tau_lin", LQR_OUTPUT, 0.0},
    {"k_theta1", LQR_PARAMETER, 23.4242},
    {"k_dtheta1", LQR_PARAMETER, 3.14768},
    {"k_dtheta2", LQR_PARAMETER, 0.01},
    {"tau_max", LQR_PARAMETER, 0.0},
};

/* a step within STEP_RTOL relative of the last one counts as on the FMU's time (libcosim's
 * integer-nanosecond clock), as the project's other FMUs */
#define STEP_RTOL 1e-6

static const char *const TYPE2[] = {"Real", "Integer", "Boolean", "String", "Binary", "Clock", "?"};
static const char *const TYPE3[] = {"Float64", "Int32", "Boolean", "String", "Binary", "Clock",
                                    "other"};

const char *lqr_type_name(const lqr_model *m, lqr_type t) {
    return (m->fmi3 ? TYPE3 : TYPE2)[t];
}

const char *lqr_state_name(lqr_state s) {
    switch (s) {
    case ST_INSTANTIATED: return "instantiated";
    case ST_INIT: return "initialization mode";
    case ST_STEP: return "step mode";
    case ST_TERMINATED: return "terminated";
    default: return "error state";
    }
}

void lqr_fmt_double(char *buf, size_t size, double x) {
    if (isnan(x)) {
        snprintf(buf, size, "nan");
        return;
    }
    if (isinf(x)) {
        snprintf(buf, size, x > 0 ? "inf" : "-inf");
        return;
    }
    for (int p = 1; p <= 17; p++) {
        snprintf(buf, size, "%.*g", p, x);
        if (strtod(buf, NULL) == x) break;
    }
    /* Python's repr: always a '.' or an exponent for a float */
    if (!strpbrk(buf, ".en") && strlen(buf) + 3 <= size) strcat(buf, ".0");
}

lqr_model *lqr_new(int fmi3, const char *instance, lqr_log_fn log, void *env, int logging_on) {
    lqr_model *m = calloc(1, sizeof *m);
    if (!m) return NULL;
    const char *name = instance ? instance : "";
    m->instance = malloc(strlen(name) + 1);
    if (!m->instance) {
        free(m);
        return NULL;
    }
    strcpy(m->instance, name);
    m->fmi3 = fmi3;
    m->log = log;
    m->env = env;
    m->logging_on = logging_on;
    lqr_reset(m);
    return m;
}

void lqr_free(lqr_model *m) {
    if (!m) return;
    free(m->instance);
    free(m);
}

void lqr_reset(lqr_model *m) {
    for (int i = 0; i < LQR_NVARS; i++) m->v[i] = LQR_VARS[i].start;
    m->state = ST_INSTANTIATED;
    m->initialized = 0;
    m->time = m->start_time = m->last_step = 0.0;
}

int lqr_fail(lqr_model *m, const char *fmt, ...) {
    char msg[512], line[768];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    snprintf(line, sizeof line, LQR_MODEL_NAME " '%s': %s", m->instance, msg);
    if (m->log) m->log(m->env, m->instance, 1, line);
    m->state = ST_ERROR;
    return 1;
}

/* the law: tau_lin = k . x, tau = clamp(tau_lin) */
static void law(const double *v, double *tau, double *tau_lin) {
    double u = v[VR_K_THETA1] * v[VR_THETA1] + v[VR_K_DTHETA1] * v[VR_DTHETA1] +
               v[VR_K_DTHETA2] * v[VR_DTHETA2];
    double tm = v[VR_TAU_MAX], t = u;
    if (tm > 0.0) t = u > tm ? tm : (u < -tm ? -tm : u);
    *tau = t;
    *tau_lin = u;
}

static int refuse_in_error(lqr_model *m, const char *call) {
    const char *p = m->fmi3 ? "fmi3" : "fmi2";
    return lqr_fail(m, "%s in error state (after an %sError only getters, %sReset and %sFreeInstance "
                       "are allowed)", call, p, p, p);
}

int lqr_check_ref(lqr_model *m, const char *call, unsigned vr, lqr_type t) {
    if (m->fmi3 && vr == LQR_VR_TIME && t != T_REAL)
        return lqr_fail(m, "%s: variable 'time' (value reference %u) is %s, not %s", call, vr,
                        lqr_type_name(m, T_REAL), lqr_type_name(m, t));
    if (m->fmi3 && vr == LQR_VR_TIME) return 0;
    if (vr >= LQR_NVARS) return lqr_fail(m, "%s: unknown value reference %u", call, vr);
    if (t != T_REAL)
        return lqr_fail(m, "%s: variable '%s' (value reference %u) is %s, not %s", call,
                        LQR_VARS[vr].name, vr, lqr_type_name(m, T_REAL), lqr_type_name(m, t));
    return 0;
}

int lqr_get_real(lqr_model *m, const char *call, const unsigned *vr, size_t n, double *out) {
    if (m->state == ST_INSTANTIATED)
        return lqr_fail(m, "%s in instantiated (allowed from %sEnterInitializationMode on)", call,
                        m->fmi3 ? "fmi3" : "fmi2");
    if (n > 0 && (!vr || !out)) return lqr_fail(m, "%s: NULL array for %zu values", call, n);
    for (size_t i = 0; i < n; i++)
        if (lqr_check_ref(m, call, vr[i], T_REAL)) return 1;
    double tau = m->v[VR_TAU], tau_lin = m->v[VR_TAU_LIN];
    if (!m->initialized) law(m->v, &tau, &tau_lin); /* provisional: the first sample */
    for (size_t i = 0; i < n; i++)
        out[i] = vr[i] == LQR_VR_TIME ? m->time
                 : vr[i] == VR_TAU   ? tau
                 : vr[i] == VR_TAU_LIN ? tau_lin
                                       : m->v[vr[i]];
    return 0;
}

int lqr_set_real(lqr_model *m, const char *call, const unsigned *vr, size_t n, const double *val) {
    if (m->state == ST_ERROR) return refuse_in_error(m, call);
    if (n > 0 && (!vr || !val)) return lqr_fail(m, "%s: NULL array for %zu values", call, n);
    const char *p = m->fmi3 ? "fmi3" : "fmi2";
    for (size_t i = 0; i < n; i++) { /* all checked before any is set */
        if (lqr_check_ref(m, call, vr[i], T_REAL)) return 1;
        if (vr[i] == LQR_VR_TIME)
            return lqr_fail(m, "%s: variable 'time' is the independent variable; it cannot be set",
                            call);
        const lqr_var *v = &LQR_VARS[vr[i]];
        if (v->kind == LQR_OUTPUT)
            return lqr_fail(m, "%s: variable '%s' is an output; outputs cannot be set", call,
                            v->name);
        if (m->state == ST_TERMINATED)
            return lqr_fail(m, "%s: variable '%s' cannot be set after %sTerminate", call, v->name,
                            p);
        if (v->kind == LQR_PARAMETER && m->state == ST_STEP)
            return lqr_fail(m, "%s: parameter '%s' is fixed; it can be set only before "
                               "%sExitInitializationMode", call, v->name, p);
    }
    for (size_t i = 0; i < n; i++) m->v[vr[i]] = val[i];
    return 0;
}

int lqr_wrong_type(lqr_model *m, const char *call, const unsigned *vr, size_t n, lqr_type t,
                   int setter) {
    if (setter && m->state == ST_ERROR) return refuse_in_error(m, call);
    if (!setter && m->state == ST_INSTANTIATED)
        return lqr_fail(m, "%s in instantiated (allowed from %sEnterInitializationMode on)", call,
                        m->fmi3 ? "fmi3" : "fmi2");
    if (n > 0 && !vr) return lqr_fail(m, "%s: NULL array for %zu values", call, n);
    for (size_t i = 0; i < n; i++)
        if (lqr_check_ref(m, call, vr[i], t)) return 1;
    return 0; /* n == 0: nothing asked */
}

int lqr_setup(lqr_model *m, const char *call, double start_time) {
    if (m->state != ST_INSTANTIATED)
        return lqr_fail(m, "%s in %s (allowed only after %sInstantiate%s)", call,
                        lqr_state_name(m->state), m->fmi3 ? "fmi3" : "fmi2",
                        m->fmi3 ? "CoSimulation" : "");
    if (!isfinite(start_time)) {
        char b[32];
        lqr_fmt_double(b, sizeof b, start_time);
        return lqr_fail(m, "%s: startTime must be finite, got %s", call, b);
    }
    m->start_time = m->time = start_time;
    return 0;
}

int lqr_enter_init(lqr_model *m, const char *call) {
    if (m->state != ST_INSTANTIATED)
        return lqr_fail(m, "%s in %s (allowed only after %sInstantiate%s)", call,
                        lqr_state_name(m->state), m->fmi3 ? "fmi3" : "fmi2",
                        m->fmi3 ? "CoSimulation" : "");
    m->state = ST_INIT;
    return 0;
}

static int bad_inputs(lqr_model *m, const char *call, double t) {
    char b[32], tb[32];
    lqr_fmt_double(tb, sizeof tb, t);
    for (int i = 0; i < LQR_NVARS; i++)
        if (LQR_VARS[i].kind == LQR_INPUT && !isfinite(m->v[i])) {
            lqr_fmt_double(b, sizeof b, m->v[i]);
            return lqr_fail(m, "%s: input '%s' must be finite, got %s at t=%s s", call,
                            LQR_VARS[i].name, b, tb);
        }
    return 0;
}

static int sample(lqr_model *m, const char *call, double t) {
    if (bad_inputs(m, call, t)) return 1;
    double tau, tau_lin;
    law(m->v, &tau, &tau_lin);
    if (!isfinite(tau) || !isfinite(tau_lin)) {
        char b[32], tb[32];
        lqr_fmt_double(b, sizeof b, isfinite(tau) ? tau_lin : tau);
        lqr_fmt_double(tb, sizeof tb, t);
        return lqr_fail(m, "%s: output '%s' would become %s at t=%s s from finite inputs "
                           "(check the gains)", call, isfinite(tau) ? "tau_lin" : "tau", b, tb);
    }
    m->v[VR_TAU] = tau;
    m->v[VR_TAU_LIN] = tau_lin;
    return 0;
}

int lqr_exit_init(lqr_model *m, const char *call) {
    if (m->state != ST_INIT)
        return lqr_fail(m, "%s in %s (allowed only in initialization mode)", call,
                        lqr_state_name(m->state));
    char b[32];
    for (int i = 0; i < LQR_NVARS; i++) {
        double x = m->v[i];
        if (LQR_VARS[i].kind != LQR_PARAMETER) continue;
        if (!isfinite(x) || (i == VR_TAU_MAX && x < 0.0)) {
            lqr_fmt_double(b, sizeof b, x);
            return lqr_fail(m, "%s: parameter '%s' must be finite%s, got %s", call,
                            LQR_VARS[i].name, i == VR_TAU_MAX ? " and >= 0" : "", b);
        }
    }
    if (sample(m, call, m->start_time)) return 1;
    m->initialized = 1;
    m->time = m->start_time;
    m->last_step = 0.0;
    m->state = ST_STEP;
    return 0;
}

int lqr_do_step(lqr_model *m, const char *call, double t, double h) {
    char b[32], tb[32], fb[32];
    lqr_fmt_double(tb, sizeof tb, t);
    if (m->state != ST_STEP)
        return lqr_fail(m, "%s at t=%s s in %s (allowed only between %sExitInitializationMode and "
                           "%sTerminate)", call, tb, lqr_state_name(m->state),
                        m->fmi3 ? "fmi3" : "fmi2", m->fmi3 ? "fmi3" : "fmi2");
    if (!(h > 0.0 && isfinite(h))) {
        lqr_fmt_double(b, sizeof b, h);
        return lqr_fail(m, "%s: communicationStepSize must be finite and > 0, got %s at t=%s s",
                        call, b, tb);
    }
    double ref = h > m->last_step ? h : m->last_step;
    if (!(fabs(t - m->time) <= STEP_RTOL * ref + 1e-12 * fabs(m->time))) {
        lqr_fmt_double(fb, sizeof fb, m->time);
        return lqr_fail(m, "%s: currentCommunicationPoint %s s differs from the FMU's time %s s "
                           "(the end of the last step)", call, tb, fb);
    }
    if (sample(m, call, t)) return 1;
    m->time = t + h;
    m->last_step = h;
    return 0;
}

int lqr_terminate(lqr_model *m, const char *call) {
    if (m->state != ST_STEP)
        return lqr_fail(m, "%s in %s (allowed only after initialization)", call,
                        lqr_state_name(m->state));
    m->state = ST_TERMINATED;
    return 0;
}

int lqr_unsupported(lqr_model *m, const char *call, const char *why) {
    return lqr_fail(m, "%s: not supported (%s)", call, why);
}
