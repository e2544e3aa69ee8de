/* LQRController: a linear state-feedback baseline for the IWIP, plain C, no Python inside.
 *
 * The law (docs/lqr.md):  tau_lin = k_theta1*theta1 + k_dtheta1*dtheta1 + k_dtheta2*dtheta2,
 *                         tau     = clamp(tau_lin, -tau_max, tau_max)   (tau_max = 0: none),
 * i.e. tau = -K x with x = (theta1, dtheta1, dtheta2) and K = -(k_theta1, k_dtheta1, k_dtheta2),
 * the LQR gain of the plant (12) linearised at the upright (gains: src/iwip_fmu/export/lqr.py).
 * Sampling as the STWController's: every step takes one sample of the inputs set before it
 * (fmi2DoStep / fmi3DoStep), the output is held until the next sample; Initialization Mode
 * shows the provisional first sample of the current inputs.
 *
 * This header is the model and the co-simulation state machine shared by the FMI 2.0
 * (lqr_fmi2.c) and FMI 3.0 (lqr_fmi3.c) API files: every call outside its states, every
 * unknown or wrongly typed value reference, every refused set, every bad step and every
 * non-finite input answers Error with a logged message naming the call and the variable.
 */
#ifndef IWIP_LQR_MODEL_H
#define IWIP_LQR_MODEL_H

#include <stddef.h>

#define LQR_MODEL_NAME "LQRController"

enum {
    VR_THETA1 = 0, VR_DTHETA1, VR_DTHETA2, VR_D1_HAT, VR_D2_HAT, VR_TAU_M,
    VR_TAU, VR_TAU_LIN,
    VR_K_THETA1, VR_K_DTHETA1, VR_K_DTHETA2, VR_TAU_MAX,
    LQR_NVARS
};

/* FMI 3.0 only: the independent variable time (read-only) */
#define LQR_VR_TIME LQR_NVARS

typedef enum { LQR_INPUT, LQR_OUTPUT, LQR_PARAMETER } lqr_kind;

typedef struct {
    const char *name;
    lqr_kind kind;
    double start;
} lqr_var;

extern const lqr_var LQR_VARS[LQR_NVARS];

typedef enum { ST_INSTANTIATED, ST_INIT, ST_STEP, ST_TERMINATED, ST_ERROR } lqr_state;

/* the types a setter/getter can name (FMI 2.0 / 3.0 names in lqr_model.c) */
typedef enum {
    T_REAL, T_INTEGER, T_BOOLEAN, T_STRING, T_BINARY, T_CLOCK, T_OTHER
} lqr_type;

typedef void (*lqr_log_fn)(void *env, const char *instance, int is_error, const char *msg);

typedef struct {
    int fmi3;               /* 0: FMI 2.0 names, 1: FMI 3.0 names */
    char *instance;
    lqr_log_fn log;
    void *env;
    int logging_on;
    lqr_state state;
    int initialized;        /* outputs hold a sample (after ExitInitializationMode) */
    double v[LQR_NVARS];
    double time, start_time, last_step;
} lqr_model;

/* all functions returning int: 0 = OK, 1 = Error (message logged, instance in error state) */
lqr_model *lqr_new(int fmi3, const char *instance, lqr_log_fn log, void *env, int logging_on);
void lqr_free(lqr_model *m);
void lqr_reset(lqr_model *m);
int lqr_fail(lqr_model *m, const char *fmt, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 2, 3)))
#endif
    ;
const char *lqr_state_name(lqr_state s);
const char *lqr_type_name(const lqr_model *m, lqr_type t);
int lqr_check_ref(lqr_model *m, const char *call, unsigned vr, lqr_type t);
int lqr_get_real(lqr_model *m, const char *call, const unsigned *vr, size_t n, double *out);
int lqr_set_real(lqr_model *m, const char *call, const unsigned *vr, size_t n, const double *val);
/* a getter/setter of a type this FMU has no variable of (every variable is Real) */
int lqr_wrong_type(lqr_model *m, const char *call, const unsigned *vr, size_t n, lqr_type t,
                   int setter);
int lqr_setup(lqr_model *m, const char *call, double start_time);
int lqr_enter_init(lqr_model *m, const char *call);
int lqr_exit_init(lqr_model *m, const char *call);
int lqr_do_step(lqr_model *m, const char *call, double t, double h);
int lqr_terminate(lqr_model *m, const char *call);
int lqr_unsupported(lqr_model *m, const char *call, const char *why);
/* shortest repr of a double, as Python's repr (nan, inf, -inf) */
void lqr_fmt_double(char *buf, size_t size, double x);

#endif
