/* The simulated IWIP plant, eq. (12) with the disturbances of eq. (29): a C mirror of
 * src/iwip_fmu/model/plant.py, operation for operation (see plant.h). Build with
 * -ffp-contract=off and without -ffast-math: a fused multiply-add or a reassociation
 * changes the last bit and breaks the bit-identical lockstep guarantee. */
#include "iwip/plant.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define IWIP_PI 3.141592653589793 /* math.pi */

/* ---------------------------------------------------------------- Python's random.Random */

static void mt_init_genrand(iwip_mt *r, uint32_t s)
{
    int i;
    r->mt[0] = s;
    for (i = 1; i < 624; i++)
        r->mt[i] = 1812433253u * (r->mt[i - 1] ^ (r->mt[i - 1] >> 30)) + (uint32_t)i;
    r->index = 624;
}

/* random.Random(seed) for an int32 seed: init_by_array with the one 32-bit word of |seed|. */
void iwip_mt_seed(iwip_mt *r, int32_t seed)
{
    const uint32_t key[1] = {seed < 0 ? 0u - (uint32_t)seed : (uint32_t)seed};
    const int n = 624, klen = 1;
    int i = 1, j = 0, k;
    mt_init_genrand(r, 19650218u);
    for (k = n > klen ? n : klen; k; k--) {
        r->mt[i] = (r->mt[i] ^ ((r->mt[i - 1] ^ (r->mt[i - 1] >> 30)) * 1664525u)) + key[j] + (uint32_t)j;
        i++;
        j++;
        if (i >= n) {
            r->mt[0] = r->mt[n - 1];
            i = 1;
        }
        if (j >= klen)
            j = 0;
    }
    for (k = n - 1; k; k--) {
        r->mt[i] = (r->mt[i] ^ ((r->mt[i - 1] ^ (r->mt[i - 1] >> 30)) * 1566083941u)) - (uint32_t)i;
        i++;
        if (i >= n) {
            r->mt[0] = r->mt[n - 1];
            i = 1;
        }
    }
    r->mt[0] = 0x80000000u;
    r->index = 624;
    r->has_gauss_next = 0;
    r->gauss_next = 0.0;
}

static uint32_t mt_next(iwip_mt *r)
{
    uint32_t y;
    if (r->index >= 624) {
        int k;
        for (k = 0; k < 624; k++) {
            y = (r->mt[k] & 0x80000000u) | (r->mt[(k + 1) % 624] & 0x7fffffffu);
            r->mt[k] = r->mt[(k + 397) % 624] ^ (y >> 1) ^ ((y & 1u) ? 0x9908b0dfu : 0u);
        }
        r->index = 0;
    }
    y = r->mt[r->index++];
    y ^= y >> 11;
    y ^= (y << 7) & 0x9d2c5680u;
    y ^= (y << 15) & 0xefc60000u;
    y ^= y >> 18;
    return y;
}

double iwip_mt_random(iwip_mt *r)
{
    uint32_t a = mt_next(r) >> 5, b = mt_next(r) >> 6;
    return (a * 67108864.0 + b) * (1.0 / 9007199254740992.0);
}

/* random.gauss (CPython 3.x): Box-Muller, the second value kept for the next call. */
double iwip_mt_gauss(iwip_mt *r, double mu, double sigma)
{
    double z;
    if (r->has_gauss_next) {
        z = r->gauss_next;
        r->has_gauss_next = 0;
    } else {
        const double twopi = 2.0 * IWIP_PI;
        double x2pi = iwip_mt_random(r) * twopi;
        double g2rad = sqrt(-2.0 * log(1.0 - iwip_mt_random(r)));
        z = cos(x2pi) * g2rad;
        r->gauss_next = sin(x2pi) * g2rad;
        r->has_gauss_next = 1;
    }
    return mu + z * sigma;
}

/* ---------------------------------------------------------------- configuration */

void iwip_plant_default_config(iwip_plant_config *c)
{
    memset(c, 0, sizeof *c);
    c->p.i1 = 0.031468;
    c->p.i2 = 4.176e-4;
    c->p.l = 0.06;
    c->p.L = 0.044;
    c->p.m = 3.228;
    c->p.M = 0.86422;
    c->p.g = 9.8;
    c->substeps = 1;
}

/* Shortest repr-like text of v (as Python prints it in its ParameterError messages). */
static void fmt_real(char *out, size_t n, double v)
{
    int p;
    if (isnan(v)) {
        snprintf(out, n, "nan");
        return;
    }
    if (isinf(v)) {
        snprintf(out, n, v > 0 ? "inf" : "-inf");
        return;
    }
    for (p = 1; p <= 17; p++) {
        char buf[32];
        snprintf(buf, sizeof buf, "%.*g", p, v);
        if (strtod(buf, NULL) == v) {
            snprintf(out, n, "%s%s", buf, strpbrk(buf, ".e") ? "" : ".0");
            return;
        }
    }
    snprintf(out, n, "%.17g", v);
}

static int fail(char *err, size_t errlen, const char *name, const char *what, double v)
{
    if (err && errlen) {
        char num[40];
        fmt_real(num, sizeof num, v);
        snprintf(err, errlen, "parameter '%s' must be %s, got %s", name, what, num);
    }
    return -1;
}

int iwip_plant_validate(const iwip_plant_config *c, const double x0[4], char *err, size_t errlen)
{
    static const char *pnames[7] = {"i1", "i2", "l", "L", "m", "M", "g"};
    static const char *xnames[4] = {"theta1_0", "dtheta1_0", "theta2_0", "dtheta2_0"};
    const double pv[7] = {c->p.i1, c->p.i2, c->p.l, c->p.L, c->p.m, c->p.M, c->p.g};
    const char *nn_names[8] = {"tau_max", "b_visc", "tau_coulomb", "noise_std",
                               "motor_kt", "motor_R", "motor_V_max", "motor_I_max"};
    const double nn[8] = {c->tau_max, c->b_visc, c->tau_coulomb, c->noise_std,
                          c->motor_kt, c->motor_R, c->motor_V_max, c->motor_I_max};
    int i;
    for (i = 0; i < 7; i++)
        if (!(isfinite(pv[i]) && pv[i] > 0.0))
            return fail(err, errlen, pnames[i], "finite and > 0", pv[i]);
    if (c->substeps < 1 || c->substeps > IWIP_PLANT_MAX_SUBSTEPS) {
        if (err && errlen)
            snprintf(err, errlen, "parameter 'substeps' must be an integer in 1..%u, got %lu",
                     (unsigned)IWIP_PLANT_MAX_SUBSTEPS, (unsigned long)c->substeps);
        return -1;
    }
    if (!(c->max_step == 0.0 || (IWIP_PLANT_MAX_STEP_MIN <= c->max_step && c->max_step <= IWIP_PLANT_STEP_BOUND)))
        return fail(err, errlen, "max_step", "0 (no limit) or in [1e-06, 1] s", c->max_step);
    for (i = 0; i < 8; i++)
        if (!(isfinite(nn[i]) && nn[i] >= 0.0))
            return fail(err, errlen, nn_names[i], "finite and >= 0", nn[i]);
    if (c->motor_kt > IWIP_MOTOR_KT_MAX)
        return fail(err, errlen, "motor_kt", "<= 1000 N.m/A", c->motor_kt);
    if (c->motor_kt > 0.0 && c->motor_V_max > 0.0 && !(c->motor_R >= IWIP_MOTOR_R_MIN))
        return fail(err, errlen, "motor_R", ">= 1e-06 Ohm when motor_V_max > 0", c->motor_R);
    if (c->delay_steps > IWIP_PLANT_MAX_DELAY) {
        if (err && errlen)
            snprintf(err, errlen, "parameter 'delay_steps' must be an integer in 0..%u, got %lu",
                     (unsigned)IWIP_PLANT_MAX_DELAY, (unsigned long)c->delay_steps);
        return -1;
    }
    for (i = 0; x0 && i < 4; i++) {
        if (!isfinite(x0[i]))
            return fail(err, errlen, xnames[i], "finite", x0[i]);
        if (fabs(x0[i]) > IWIP_PLANT_STATE_BOUND)
            return fail(err, errlen, xnames[i], "within +-1e+06", x0[i]);
    }
    return 0;
}

/* ---------------------------------------------------------------- dynamics */

double iwip_quantise(double angle, uint32_t cpr)
{
    double q, r;
    if (cpr == 0)
        return angle;
    q = 2.0 * IWIP_PI / (double)cpr;
    /* Python's round() is half-to-even, as rint in the default rounding mode, and returns an int:
     * an int has no sign of zero, so round(-0.3) * q is +0.0, not -0.0 */
    r = rint(angle / q);
    if (r == 0.0)
        r = 0.0;
    return r * q;
}

/* Python's min(max(t, -m), m): the first argument wins ties and NaN. */
static double clamp_py(double t, double m)
{
    double lo = -m;
    t = (lo > t) ? lo : t;
    return (m < t) ? m : t;
}

/* Python's min(a, b) and max(a, b): the first argument unless the second compares smaller/larger. */
static double py_min(double a, double b) { return b < a ? b : a; }
static double py_max(double a, double b) { return b > a ? b : a; }

/* motor_current (issue 14, docs/actuator.md): i* = tau / kt clamped to the current limit and to
 * the voltage limit left by the back-EMF kt*dtheta2; V_max = 0 / I_max = 0: no such limit. */
double iwip_motor_current(double tau, double dtheta2, double kt, double R, double V_max, double I_max)
{
    double i = tau / kt, lo = -INFINITY, hi = INFINITY;
    if (I_max > 0.0) {
        lo = -I_max;
        hi = I_max;
    }
    if (V_max > 0.0) {
        double emf = kt * dtheta2;
        hi = py_min(hi, (V_max - emf) / R);
        lo = py_max(lo, (-V_max - emf) / R);
    }
    return py_min(py_max(i, lo), hi);
}

/* Constants of the right-hand side, computed once per step as rk4_step does. */
typedef struct {
    double mg, inv_I, inv_i2, bv, tc, km, rm, vm, im;
    int friction, motor;
} rhs_k;

/* The right-hand side of eq. (12) with eq. (29), the only copy: accelerations (a, b) =
 * (ddtheta1, ddtheta2) at pendulum angle th1 and wheel rate w2 for the (saturated) command tau.
 * The joint torque is the motor's delivered torque kt*i (issue 14; the command itself for the
 * ideal actuator) minus the wheel friction (joint_torque with tau_max = 0). */
static void rhs(const rhs_k *k, double th1, double w2, double tau, double d1, double d2, double *a, double *b)
{
    double tj = tau;
    if (k->motor)
        tj = k->km * iwip_motor_current(tau, w2, k->km, k->rm, k->vm, k->im);
    if (k->friction) {
        if (k->bv != 0.0)
            tj -= k->bv * w2;
        if (k->tc != 0.0 && w2 != 0.0) /* Python truthiness: NaN counts as non-zero */
            tj -= copysign(k->tc, w2);
    }
    *a = (k->mg * sin(th1) + d1 - tj - d2) * k->inv_I;
    *b = (tj + d2) * k->inv_i2 - *a;
}

uint32_t iwip_n_substeps(double h, const iwip_plant_config *c)
{
    double q, n;
    if (c->max_step <= 0.0)
        return c->substeps;
    q = h / c->max_step;
    n = ceil(q - 1e-9 * q); /* a quotient within 1e-9 above an integer counts as that integer */
    return n > (double)c->substeps ? (uint32_t)n : c->substeps; /* h <= 1, max_step >= 1e-6: n <= 1e6 */
}

void iwip_rk4_step(double x[4], double tau, double d1, double d2, double h, const iwip_plant_config *c)
{
    const iwip_params *p = &c->p;
    const uint32_t n = iwip_n_substeps(h, c);
    const double dt = h / (double)n;
    const double half = 0.5 * dt, sixth = dt / 6.0;
    /* I = m l^2 + M L^2 + i1, m0 = m l + M L (Sec. III); pow as Python's ** */
    const double I = p->m * pow(p->l, 2.0) + p->M * pow(p->L, 2.0) + p->i1;
    const double m0 = p->m * p->l + p->M * p->L;
    rhs_k k;
    double th1 = x[0], w1 = x[1], th2 = x[2], w2 = x[3];
    uint32_t s;
    k.inv_I = 1.0 / I;
    k.inv_i2 = 1.0 / p->i2;
    k.mg = m0 * p->g;
    k.bv = c->b_visc;
    k.tc = c->tau_coulomb;
    k.friction = (k.bv != 0.0 || k.tc != 0.0);
    k.motor = c->motor_kt > 0.0;
    k.km = c->motor_kt;
    k.rm = c->motor_R;
    k.vm = c->motor_V_max;
    k.im = c->motor_I_max;
    if (c->tau_max > 0.0)
        tau = clamp_py(tau, c->tau_max);
    for (s = 0; s < n; s++) {
        double a1, b1, a2, b2, a3, b3, a4, b4, t_, u_, v_, t3, u3, v3, t4, u4, v4;
        rhs(&k, th1, w2, tau, d1, d2, &a1, &b1);
        t_ = th1 + half * w1;
        u_ = w1 + half * a1;
        v_ = w2 + half * b1;
        rhs(&k, t_, v_, tau, d1, d2, &a2, &b2);
        t3 = th1 + half * u_;
        u3 = w1 + half * a2;
        v3 = w2 + half * b2;
        rhs(&k, t3, v3, tau, d1, d2, &a3, &b3);
        t4 = th1 + dt * u3;
        u4 = w1 + dt * a3;
        v4 = w2 + dt * b3;
        rhs(&k, t4, v4, tau, d1, d2, &a4, &b4);
        th1 += sixth * (w1 + 2.0 * u_ + 2.0 * u3 + u4);
        th2 += sixth * (w2 + 2.0 * v_ + 2.0 * v3 + v4);
        w1 += sixth * (a1 + 2.0 * a2 + 2.0 * a3 + a4);
        w2 += sixth * (b1 + 2.0 * b2 + 2.0 * b3 + b4);
    }
    x[0] = th1;
    x[1] = w1;
    x[2] = th2;
    x[3] = w2;
}

static void sense(iwip_plant *pl, double y[4])
{
    const iwip_plant_config *c = &pl->cfg;
    y[0] = iwip_quantise(pl->x[0], c->encoder_cpr);
    y[2] = iwip_quantise(pl->x[2], c->encoder_cpr);
    y[1] = pl->x[1];
    y[3] = pl->x[3];
    if (c->noise_std > 0.0) {
        y[1] += iwip_mt_gauss(&pl->rng, 0.0, c->noise_std);
        y[3] += iwip_mt_gauss(&pl->rng, 0.0, c->noise_std);
    }
}

/* deque(maxlen = delay_steps + 1).append */
static void push(iwip_plant *pl)
{
    const uint32_t cap = pl->cfg.delay_steps + 1;
    uint32_t slot;
    if (pl->count < cap) {
        slot = (pl->head + pl->count) % cap;
        pl->count++;
    } else {
        slot = pl->head;
        pl->head = (pl->head + 1) % cap;
    }
    sense(pl, pl->ring[slot]);
}

int iwip_plant_init(iwip_plant *pl, const iwip_plant_config *c, const double x0[4], char *err, size_t errlen)
{
    if (iwip_plant_validate(c, x0, err, errlen) != 0)
        return -1;
    pl->cfg = *c;
    memcpy(pl->x, x0, sizeof pl->x);
    iwip_mt_seed(&pl->rng, c->seed);
    pl->head = 0;
    pl->count = 0;
    push(pl);
    return 0;
}

void iwip_plant_measurement(const iwip_plant *pl, double y[4])
{
    memcpy(y, pl->ring[pl->head], 4 * sizeof(double));
}

int iwip_plant_step(iwip_plant *pl, double tau, double d1, double d2, double h, double y[4])
{
    const double b = IWIP_PLANT_TORQUE_BOUND, tm = pl->cfg.tau_max;
    const double ta = tm > 0.0 ? clamp_py(tau, tm) : tau;
    if (!(-b <= ta && ta <= b && -b <= d1 && d1 <= b && -b <= d2 && d2 <= b && 0.0 < h && h <= IWIP_PLANT_STEP_BOUND))
        return -1;
    iwip_rk4_step(pl->x, tau, d1, d2, h, &pl->cfg);
    push(pl);
    iwip_plant_measurement(pl, y);
    return 0;
}
