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
/* FMI 3.0 (fmi3 != 0): fmi3SetFloat64 / fmi3GetFloat64 take nValues, fmi3DoStep four out-arguments */
typedef int (*iwip_sr3_t)(void *, const unsigned int *, size_t, const double *, size_t);
typedef int (*iwip_ds3_t)(void *, double, double, _Bool, _Bool *, _Bool *, _Bool *, double *);
typedef int (*iwip_gr3_t)(void *, const unsigned int *, size_t, double *, size_t);
/* iwip_abi(): bumped when iwip_unit_t changes (iwip_fmu.host.native checks it) */
#define IWIP_CSTEP_ABI 2

typedef struct {
    void *c; void *sr; void *ds; void *gr;
    const unsigned int *in_vr; long n_in; double *in_buf; const long *gather;
    const unsigned int *out_vr; long n_out; double *out;
    int fmi3;
} iwip_unit_t;

#endif
