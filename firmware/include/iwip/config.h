/* The plant configuration a HELLO carries (Table I of the paper and the plant options). */
#ifndef IWIP_CONFIG_H
#define IWIP_CONFIG_H

#include <stdint.h>

/* Table I of the paper, SI units. */
typedef struct {
    double i1, i2, l, L, m, M, g;
} iwip_params;

/* PlantConfig of the Python core; every non-ideal effect is off when zero. */
typedef struct {
    iwip_params p;
    uint32_t substeps;    /* RK4 sub-steps per communication step, >= 1 */
    double tau_max;       /* motor saturation [N.m], 0 = none */
    double b_visc;        /* wheel viscous friction [N.m.s/rad] */
    double tau_coulomb;   /* wheel Coulomb friction [N.m] */
    uint32_t encoder_cpr; /* encoder counts per revolution, 0 = ideal */
    double noise_std;     /* velocity noise [rad/s], 0 = none */
    int32_t seed;         /* noise seed (i32 on the wire; Python's Random seeds with |seed|) */
    uint32_t delay_steps; /* measurement delay [steps] */
    /* not carried by an IWGP/2 HELLO (0 there): */
    double max_step;      /* longest RK4 sub-step [s], 0 = no limit (n = substeps) */
    double motor_kt;      /* DC motor torque = back-EMF constant [N.m/A], 0 = ideal actuator */
    double motor_R;       /* winding resistance [Ohm] */
    double motor_V_max;   /* supply voltage limit [V], 0 = none */
    double motor_I_max;   /* drive current limit [A], 0 = none */
} iwip_plant_config;

#endif
