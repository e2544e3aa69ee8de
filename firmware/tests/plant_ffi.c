/* ctypes entry points to one static plant (tests/test_firmware_plant.py compares it with the Python core). */
#include "iwip/plant.h"

#include <string.h>

int ffi_plant_init(const double f[15], const uint32_t u[4], const double x[5], char *err, int errlen);
int ffi_plant_step(double tau, double d1, double d2, double h, double y[4]);
void ffi_plant_state(double x[4]);
double ffi_mt_gauss(int32_t seed, int n);

static iwip_plant the_plant;

/* f: i1 i2 l L m M g theta1_0 dtheta1_0 theta2_0 dtheta2_0 tau_max b_visc tau_coulomb noise_std (HELLO order);
 * u: substeps encoder_cpr seed delay_steps. 0 on success, else -1 and the message in err. */
int ffi_plant_init(const double f[15], const uint32_t u[4], const double x[5], char *err, int errlen)
{
    iwip_plant_config c;
    memset(&c, 0, sizeof c);
    /* x: max_step motor_kt motor_R motor_V_max motor_I_max (not in a HELLO) */
    c.max_step = x[0]; c.motor_kt = x[1]; c.motor_R = x[2]; c.motor_V_max = x[3]; c.motor_I_max = x[4];
    c.p.i1 = f[0]; c.p.i2 = f[1]; c.p.l = f[2]; c.p.L = f[3]; c.p.m = f[4]; c.p.M = f[5]; c.p.g = f[6];
    c.tau_max = f[11]; c.b_visc = f[12]; c.tau_coulomb = f[13]; c.noise_std = f[14];
    c.substeps = u[0]; c.encoder_cpr = u[1]; c.seed = (int32_t)u[2]; c.delay_steps = u[3];
    return iwip_plant_init(&the_plant, &c, f + 7, err, (size_t)errlen);
}

int ffi_plant_step(double tau, double d1, double d2, double h, double y[4])
{
    return iwip_plant_step(&the_plant, tau, d1, d2, h, y);
}

void ffi_plant_state(double x[4])
{
    memcpy(x, the_plant.x, sizeof the_plant.x);
}

double ffi_mt_gauss(int32_t seed, int n)
{
    static iwip_mt r;
    double z = 0.0;
    int i;
    iwip_mt_seed(&r, seed);
    for (i = 0; i < n; i++)
        z = iwip_mt_gauss(&r, 0.0, 1.0);
    return z;
}
