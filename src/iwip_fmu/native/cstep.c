/* The master's native macro-step loop and the exact CSV formatter.

   Built at install time as the extension iwip_fmu.native._cstep (setup.py) and loaded with
   ctypes.PyDLL by iwip_fmu.host.native, so the GIL stays held across the FMI calls (the
   pythonfmu FMUs' PyGILState_Ensure is then cheap). The module object itself is empty. */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>

#include "cstep.h"

/* Steps k0..k1-1 as the generated Python step: record row k (t_k = k*h in sig[0]), then per
   FMU gather inputs, fmi2SetReal, fmi2DoStep, fmi2GetReal into sig, finiteness check; Gauss-
   Seidel interleaved per FMU, Jacobi gather-all / set+step-all / get-all. Returns k1, or the
   failing step with fail = {unit, call (0 set, 1 step, 2 get, 3 non-finite, 4 terminateSimulation), status}.
   A unit with fmi3 set is called with FMI 3.0's signatures (fmi3SetFloat64, fmi3DoStep, fmi3GetFloat64). */
IWIP_EXPORT int iwip_abi(void) { return IWIP_CSTEP_ABI; }

IWIP_EXPORT long iwip_run(iwip_unit_t *u, int nu, int gs, double *sig, long ncol, double *data, long k0, long k1,
                          double h, int *fail)
{
    for (long k = k0; k < k1; k++) {
        double t = (double)k * h;
        sig[0] = t;
        memcpy(data + k * ncol, sig, (size_t)ncol * sizeof(double));
        for (int pass = 0; pass < (gs ? 1 : 3); pass++) {
            for (int i = 0; i < nu; i++) {
                iwip_unit_t *p = u + i;
                int st;
                if (gs || pass == 0)
                    for (long j = 0; j < p->n_in; j++) p->in_buf[j] = sig[p->gather[j]];
                if (gs || pass == 1) {
                    if (p->n_in) {
                        st = p->fmi3 ? ((iwip_sr3_t)p->sr)(p->c, p->in_vr, (size_t)p->n_in, p->in_buf, (size_t)p->n_in)
                                     : ((iwip_sr_t)p->sr)(p->c, p->in_vr, (size_t)p->n_in, p->in_buf);
                        if (st > 1) { fail[0] = i; fail[1] = 0; fail[2] = st; return k; }
                    }
                    if (p->fmi3) {
                        _Bool ev = 0, term = 0, early = 0;
                        double last = 0.0;
                        st = ((iwip_ds3_t)p->ds)(p->c, t, h, 1, &ev, &term, &early, &last);
                        if (st <= 1 && term) { fail[0] = i; fail[1] = 4; fail[2] = st; return k; }
                    } else {
                        st = ((iwip_ds_t)p->ds)(p->c, t, h, 1);
                    }
                    if (st > 1) { fail[0] = i; fail[1] = 1; fail[2] = st; return k; }
                }
                if ((gs || pass == 2) && p->n_out) {
                    st = p->fmi3 ? ((iwip_gr3_t)p->gr)(p->c, p->out_vr, (size_t)p->n_out, p->out, (size_t)p->n_out)
                                 : ((iwip_gr_t)p->gr)(p->c, p->out_vr, (size_t)p->n_out, p->out);
                    if (st > 1) { fail[0] = i; fail[1] = 2; fail[2] = st; return k; }
                    for (long j = 0; j < p->n_out; j++)
                        if (!isfinite(p->out[j])) { fail[0] = i; fail[1] = 3; fail[2] = 0; return k; }
                }
            }
        }
    }
    return k1;
}

/* Rows a..b-1 of data (ncol columns) as CSV lines of Python repr floats
   (PyOS_double_to_string(x, 'r', 0, Py_DTSF_ADD_DOT_0, NULL)) into out; returns the length,
   -1 on an allocation failure, -2 if out is too small. Needs the GIL. */
IWIP_EXPORT long iwip_format(const double *data, long a, long b, long ncol, char *out, long cap)
{
    char *p = out, *end = out + cap;
    for (long k = a; k < b; k++) {
        for (long j = 0; j < ncol; j++) {
            char *s = PyOS_double_to_string(data[k * ncol + j], 'r', 0, Py_DTSF_ADD_DOT_0, NULL);
            if (!s) return -1;
            size_t n = strlen(s);
            if (p + n + 1 > end) { PyMem_Free(s); return -2; }
            memcpy(p, s, n);
            p += n;
            *p++ = (j == ncol - 1) ? '\n' : ',';
            PyMem_Free(s);
        }
    }
    return (long)(p - out);
}

static struct PyModuleDef cstep_module = {
    PyModuleDef_HEAD_INIT, "_cstep",
    "Native step loop and CSV formatter of the iwip-fmu master (C functions loaded with ctypes).", -1, NULL,
};

PyMODINIT_FUNC PyInit__cstep(void) { return PyModule_Create(&cstep_module); }
