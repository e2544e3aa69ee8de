/* The simulated IWIP plant: eq. (12) of the paper with the disturbances of eq. (29).
 *
 * A C mirror of the Python core (src/iwip_fmu/model/plant.py): the same equations, bounds
 * and floating-point operation order (RK4 stages, friction, saturation, encoder
 * quantisation, velocity noise from Python's Mersenne Twister and Box-Muller, measurement
 * delay), so that with -ffp-contract=off on IEEE-754 doubles a lockstep run is bit-identical
 * to the plant FMU. No dynamic memory: the delay line is a fixed ring of
 * IWIP_PLANT_MAX_DELAY + 1 samples.
 *
 * Used only by a *simulated* bench (the Linux port); a physical bench reads its sensors.
 */
#ifndef IWIP_PLANT_H
#define IWIP_PLANT_H

#include <stddef.h>
#include <stdint.h>

#include "iwip/config.h"

#ifndef IWIP_PLANT_MAX_DELAY
#define IWIP_PLANT_MAX_DELAY 10000u /* largest delay_steps (IWGP/2 bound) */
#endif
#define IWIP_PLANT_TORQUE_BOUND 1000.0 /* |tau| after saturation, |d1|, |d2| per step [N.m] */
#define IWIP_PLANT_STEP_BOUND 1.0      /* largest h [s] */
#define IWIP_PLANT_STATE_BOUND 1.0e6   /* largest |x0| */
#define IWIP_PLANT_MAX_STEP_MIN 1e-6   /* shortest max_step [s] */
#define IWIP_MOTOR_KT_MAX 1000.0       /* largest motor_kt [N.m/A] */
#define IWIP_MOTOR_R_MIN 1e-6          /* smallest motor_R with a voltage limit [Ohm] */
#ifndef IWIP_PLANT_MAX_SUBSTEPS
#define IWIP_PLANT_MAX_SUBSTEPS 1000u /* largest substeps (IWGP/2 bound) */
#endif

/* Python's random.Random: MT19937 with init_by_array seeding, random() of 53 bits, gauss(). */
typedef struct {
    uint32_t mt[624];
    int index;
    int has_gauss_next;
    double gauss_next;
} iwip_mt;

typedef struct {
    iwip_plant_config cfg;
    double x[4]; /* theta1, dtheta1, theta2, dtheta2 */
    iwip_mt rng;
    double ring[IWIP_PLANT_MAX_DELAY + 1][4];
    uint32_t head;  /* index of the oldest sample (the measurement) */
    uint32_t count; /* samples in the ring, <= delay_steps + 1 */
} iwip_plant;

/* The core defaults: Table I, every option off, one sub-step. */
void iwip_plant_default_config(iwip_plant_config *c);
/* Check every option like PlantConfig.validated() and the initial state; 0 if valid, else -1
 * with a message naming the parameter and its value in err (NUL-terminated, may be NULL). */
int iwip_plant_validate(const iwip_plant_config *c, const double x0[4], char *err, size_t errlen);
/* Validate, then reset the plant to x0; 0 on success, -1 (plant untouched) otherwise. */
int iwip_plant_init(iwip_plant *pl, const iwip_plant_config *c, const double x0[4], char *err, size_t errlen);
/* One communication step h with tau, d1, d2 held (Plant.step); y = the new measurement.
 * Returns -1 and leaves the plant untouched unless 0 < h <= 1 and |tau| after the tau_max
 * saturation, |d1|, |d2| <= 1000 (NaN included), as the Python core. */
int iwip_plant_step(iwip_plant *pl, double tau, double d1, double d2, double h, double y[4]);
/* The current (quantised, noisy, delayed) measurement (Plant.measurement). */
void iwip_plant_measurement(const iwip_plant *pl, double y[4]);
/* n_substeps of the Python core: max(substeps, ceil(h / max_step)) (substeps if max_step = 0). */
uint32_t iwip_n_substeps(double h, const iwip_plant_config *c);
/* motor_current of the Python core: the current a current-controlled DC drive delivers [A]. */
double iwip_motor_current(double tau, double dtheta2, double kt, double R, double V_max, double I_max);
/* rk4_step of the Python core: x advanced over h with iwip_n_substeps equal sub-steps. */
void iwip_rk4_step(double x[4], double tau, double d1, double d2, double h, const iwip_plant_config *c);
/* The quantised angle of an encoder with cpr counts per revolution (quantise()). */
double iwip_quantise(double angle, uint32_t cpr);

void iwip_mt_seed(iwip_mt *r, int32_t seed); /* random.Random(seed): init_by_array with |seed| */
double iwip_mt_random(iwip_mt *r);
double iwip_mt_gauss(iwip_mt *r, double mu, double sigma);

#endif
