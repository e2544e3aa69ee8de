/* The FMU floor of benchmarks/cosim_throughput.py: the FMI calls of the master's loop on the
   FMUs alone, called from C (compiled by the benchmark, loaded with ctypes.PyDLL so the GIL is
   held as in the master's native loop). Units are the master's (iwip_fmu/native/cstep.h). */
#include "cstep.h"

/* One FMU alone: for k in 0..n-1, with mode bits 1 = fmi2SetReal of row k of rows (n_in
   values), 2 = fmi2DoStep(k*h, h), 4 = fmi2GetReal. Returns n, or the failing k. */
IWIP_EXPORT long iwip_replay(iwip_unit_t *p, const double *rows, long n, double h, int mode)
{
    for (long k = 0; k < n; k++) {
        if ((mode & 1) && p->n_in && ((iwip_sr_t)p->sr)(p->c, p->in_vr, (size_t)p->n_in, rows + k * p->n_in) > 1) return k;
        if ((mode & 2) && ((iwip_ds_t)p->ds)(p->c, (double)k * h, h, 1) > 1) return k;
        if ((mode & 4) && p->n_out && ((iwip_gr_t)p->gr)(p->c, p->out_vr, (size_t)p->n_out, p->out) > 1) return k;
    }
    return n;
}

/* The same calls for several FMUs in turn per step (the loop's order, no coupling): unit i
   sets row k of rows[i]. Returns n, or the failing k. */
IWIP_EXPORT long iwip_replay_all(iwip_unit_t *u, int nu, const double **rows, long n, double h)
{
    for (long k = 0; k < n; k++) {
        double t = (double)k * h;
        for (int i = 0; i < nu; i++) {
            iwip_unit_t *p = u + i;
            if (p->n_in && ((iwip_sr_t)p->sr)(p->c, p->in_vr, (size_t)p->n_in, rows[i] + k * p->n_in) > 1) return k;
            if (((iwip_ds_t)p->ds)(p->c, t, h, 1) > 1) return k;
            if (p->n_out && ((iwip_gr_t)p->gr)(p->c, p->out_vr, (size_t)p->n_out, p->out) > 1) return k;
        }
    }
    return n;
}
