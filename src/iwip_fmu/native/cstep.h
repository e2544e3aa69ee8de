/* The master's native stepper: one FMU as the step loop sees it (iwip_fmu.host.native.Unit). */
#ifndef IWIP_CSTEP_H
#define IWIP_CSTEP_H

#include <stddef.h>

#ifdef _WIN32
#define IWIP_EXPORT __declspec(dllexport)
#else
#define IWIP_EXPORT
#endif

typedef int (*iwip_sr_t)(void *, const unsigned int *, size_t, const double *);  /* fmi2SetReal */
typedef int (*iwip_ds_t)(void *, double, double, int);                            /* fmi2DoStep */
typedef int (*iwip_gr_t)(void *, const unsigned int *, size_t, double *);        /* fmi2GetReal */

typedef struct {
    void *c; void *sr; void *ds; void *gr;
    const unsigned int *in_vr; long n_in; double *in_buf; const long *gather;
    const unsigned int *out_vr; long n_out; double *out;
} iwip_unit_t;

#endif
