/*
 * pyhost_loader.c - FMI 2.0 binary that makes a pythonfmu FMU run in any host that has a
 * CPython 3.10-3.13 within reach, found at run time.
 *
 * pythonfmu's Linux binary uses the Python C API but does not link libpython
 * (PythonFMU #192/#187/#202).  In a Python host (fmpy, libcosimpy) the symbols are
 * already in the process; in a native host (ecos, FMU checkers, C/C++ tools) the
 * dlopen of the binary fails on an undefined symbol, and even with libpython as a
 * DT_NEEDED the Python extension modules (numpy, ...) that the FMU imports do not
 * find the C API, because those look in the process's *global* symbol scope.
 *
 * This file is compiled at FMU build time into binaries/linux64/<id>.so (with
 * pyfind_posix.c) and binaries/win64/<id>.dll (with pyfind_win32.c, mingw-w64); the
 * original pythonfmu binary is renamed <id>_pythonfmu.so / .dll next to it.  On the first
 * FMI call that needs Python (fmi2Instantiate) the platform part finds a CPython (the
 * order is in pyfind_posix.c / pyfind_win32.c and docs/portability.md), makes its C API
 * reachable, points a not yet started interpreter at its own standard library, and loads
 * the real binary; every fmi2* call is then forwarded (and pythonfmu's
 * finalizePythonInterpreter).  fmi2GetVersion and fmi2GetTypesPlatform answer without
 * Python.  Every instance is wrapped (see "the instance record" below) so that a slave's
 * logged error becomes a real fmi2Error, which pythonfmu 0.7.0 cannot return itself.
 * No Python found: fmi2Instantiate returns NULL after one message (stderr and the FMI
 * logger) saying what was searched, what was found and how to fix it.
 */
#ifndef _WIN32
#define _GNU_SOURCE
#endif
#include "pyhost.h"

#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* Recognised by iwip_fmu.export.loader (bump when the loader changes). */
__attribute__((used)) static const char iwip_loader_id[] = "iwip pyhost_loader 5";

typedef void *fmi2Component;
typedef void *fmi2ComponentEnvironment;
typedef void *fmi2FMUstate;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Integer;
typedef int fmi2Boolean;
typedef char fmi2Char;
typedef const fmi2Char *fmi2String;
typedef char fmi2Byte;
typedef int fmi2Status; /* 0 OK, 1 Warning, 2 Discard, 3 Error, 4 Fatal, 5 Pending */
typedef int fmi2Type;
typedef int fmi2StatusKind;

typedef void (*fmi2CallbackLogger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String, fmi2String, ...);
typedef struct {
    fmi2CallbackLogger logger;
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(fmi2ComponentEnvironment, fmi2Status);
    fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

static void *g_real = NULL;
static char g_error[16384] = "";
static IwipChoice g_choice;
static char g_python[16384] = ""; /* what iwip_loader_python() reports */

void iwip_append(char *buf, size_t n, const char *fmt, ...)
{
    size_t len = strlen(buf);
    va_list ap;
    if (len + 3 >= n) return;
    if (len) {
        memcpy(buf + len, "; ", 3);
        len += 2;
    }
    va_start(ap, fmt);
    vsnprintf(buf + len, n - len, fmt, ap);
    va_end(ap);
}

static void load_everything(void)
{
    g_real = iwip_load(&g_choice, g_error, sizeof g_error);
    if (g_real)
        snprintf(g_python, sizeof g_python, "CPython %s from %s (found via %s)%s%s%s%s", g_choice.version,
                 g_choice.lib[0] ? g_choice.lib : "the host process", g_choice.via,
                 g_choice.program[0] ? ", program name " : "", g_choice.program,
                 g_choice.home[0] ? ", home " : "", g_choice.home);
}

static void *sym(const char *name)
{
    iwip_once(load_everything);
    return iwip_sym(g_real, name);
}

/* The Python this FMU runs in, once loaded ("" before the first fmi2Instantiate). */
EXPORT const char *iwip_loader_python(void)
{
    return g_python;
}

/* `iwip-fmu doctor`: the same search, loading nothing. Writes "key=value" lines (found,
 * version, lib, via, program, home, searched) into `out`; returns 1 if a Python was found. */
EXPORT int iwip_loader_probe(char *out, size_t n)
{
    IwipChoice c;
    static char report[16384];
    int found = iwip_probe(&c, report, sizeof report);
    snprintf(out, n, "found=%d\nversion=%s\nlib=%s\nvia=%s\nprogram=%s\nhome=%s\nrange=%s\nsearched=%s\n", found,
             found ? c.version : "", found ? c.lib : "", found ? c.via : "", found ? c.program : "",
             found ? c.home : "", IWIP_RANGE, report);
    return found;
}

/* ------------------------------------------------------------------ the instance record
 * fmi2Instantiate returns an Instance, not pythonfmu's component.  pythonfmu gets `mine`:
 * the host's callbacks with our logger and the record as componentEnvironment (pythonfmu
 * 0.7.0 keeps a pointer to that struct, so it lives in the record).  Our logger formats
 * the message, forwards it to the host, and counts messages of status fmi2Error with
 * category "logStatusError" (iwip_fmu.slave.fmi2.AdapterSlave.fail): a call during which
 * one arrives returns fmi2Error, and the instance stays in the error state (FMI 2.0:
 * then only getters, fmi2Reset and fmi2FreeInstance are allowed; the others return
 * fmi2Error without reaching pythonfmu).  After fmi2Fatal (a Python exception: pythonfmu's
 * handler has already released the Python instance, its destructor would release it a
 * second time) nothing is forwarded any more, fmi2FreeInstance included: the dead C++
 * instance is left allocated instead of being freed twice. */
#define IWIP_MAGIC 0x1d3f5a77u
#define IWIP_MAX_CATEGORIES 64
#define IWIP_MSG 8192

typedef struct {
    unsigned magic;
    fmi2Component real;
    fmi2CallbackFunctions host; /* the host's callbacks (copied) */
    fmi2CallbackFunctions mine; /* what pythonfmu gets */
    char *name;
    int logging_on; /* host's loggingOn / fmi2SetDebugLogging */
    size_t n_categories;
    char *categories[IWIP_MAX_CATEGORIES];
    unsigned n_errors; /* logStatusError messages so far */
    int in_error;
    int fatal;
    char first_error[2048];
    char last_problem[2048]; /* last message of status Error or Fatal (any category) */
} Instance;

static Instance *rec(fmi2Component c)
{
    Instance *r = (Instance *)c;
    return (r && r->magic == IWIP_MAGIC) ? r : NULL;
}

/* pythonfmu passes every message as the format string with no arguments (PyLogger ->
 * debugLog(..., message.c_str())), so a conversion in it has no argument to read: format
 * with vsnprintf when the message holds no conversion other than "%%", else take it as
 * it is. */
static void format_message(char *buf, size_t n, const char *fmt, va_list ap)
{
    const char *p;
    int plain = 1;
    if (!fmt) {
        buf[0] = 0;
        return;
    }
    for (p = strchr(fmt, '%'); p; p = strchr(p, '%')) {
        if (p[1] != '%') {
            plain = 0;
            break;
        }
        p += 2;
    }
    if (plain)
        vsnprintf(buf, n, fmt, ap);
    else
        snprintf(buf, n, "%s", fmt);
}

static int category_enabled(const Instance *r, const char *category)
{
    size_t i;
    if (r->n_categories == 0) return 1;
    for (i = 0; i < r->n_categories; i++)
        if (category && strcmp(r->categories[i], category) == 0) return 1;
    return 0;
}

/* To the host: Warning and worse always, the rest when the host enabled (debug) logging
 * for the category.  The text goes as the format with every '%' doubled: a host that
 * formats (C hosts, fmpy's logger proxy) prints it exactly, one that does not (a plain
 * ctypes callback) still gets the text; no conversion is left for a host to misread. */
static void forward(Instance *r, const char *name, fmi2Status status, const char *category, const char *text)
{
    char esc[2 * IWIP_MSG];
    size_t i, j;
    if (!r->host.logger) return;
    if (status < 1 && !(r->logging_on && category_enabled(r, category))) return;
    for (i = j = 0; text[i] && j + 2 < sizeof esc; i++) {
        esc[j++] = text[i];
        if (text[i] == '%') esc[j++] = '%';
    }
    esc[j] = 0;
    r->host.logger(r->host.componentEnvironment, name ? name : r->name, status, category, esc);
}

static void loader_logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                          fmi2String message, ...)
{
    Instance *r = rec(env);
    char buf[IWIP_MSG];
    va_list ap;
    va_start(ap, message);
    format_message(buf, sizeof buf, message, ap);
    va_end(ap);
    if (!r) return;
    if (status >= 3) snprintf(r->last_problem, sizeof r->last_problem, "%s", buf);
    if (status == 3 && category && strcmp(category, "logStatusError") == 0) {
        r->n_errors++;
        if (!r->in_error) {
            r->in_error = 1;
            snprintf(r->first_error, sizeof r->first_error, "%s", buf);
        }
    }
    forward(r, name, status, category, buf);
}

static fmi2Status refuse(Instance *r, const char *fn)
{
    char buf[IWIP_MSG];
    snprintf(buf, sizeof buf, "%s: instance is in error state after: %s", fn, r->first_error);
    forward(r, r->name, 3, "logStatusError", buf);
    return 3;
}

static fmi2Status after(Instance *r, fmi2Status st, unsigned n0)
{
    if (st == 4) {
        r->fatal = 1;
        return 4;
    }
    if (r->n_errors != n0 && st < 3) return 3;
    return st;
}

static void free_record(Instance *r)
{
    size_t i;
    r->magic = 0;
    for (i = 0; i < r->n_categories; i++) free(r->categories[i]);
    free(r->name);
    free(r);
}

/* The constants of fmi2TypesPlatform.h / fmi2Functions.h (what pythonfmu returns too):
 * asking them needs no Python. */
EXPORT const char *fmi2GetTypesPlatform(void)
{
    return "default";
}

EXPORT const char *fmi2GetVersion(void)
{
    return "2.0";
}

EXPORT fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String guid,
                                     fmi2String resourceLocation, const fmi2CallbackFunctions *functions,
                                     fmi2Boolean visible, fmi2Boolean loggingOn)
{
    Instance *r;
    fmi2Component (*fn)(fmi2String, fmi2Type, fmi2String, fmi2String, const fmi2CallbackFunctions *,
                        fmi2Boolean, fmi2Boolean) =
        (fmi2Component(*)(fmi2String, fmi2Type, fmi2String, fmi2String, const fmi2CallbackFunctions *,
                          fmi2Boolean, fmi2Boolean))sym("fmi2Instantiate");
    if (!fn) {
        if (!g_error[0]) snprintf(g_error, sizeof g_error, "pyhost_loader: fmi2Instantiate missing in the pythonfmu binary");
        /* stderr too: not every host shows FMI log messages (ecos does not) */
        fprintf(stderr, "[%s] fmi2Instantiate failed: %s\n", instanceName ? instanceName : "FMU", g_error);
        if (functions && functions->logger)
            functions->logger(functions->componentEnvironment, instanceName, 3, "logStatusError", "%s", g_error);
        return NULL;
    }
    r = (Instance *)calloc(1, sizeof *r);
    if (!r || !(r->name = strdup(instanceName ? instanceName : ""))) {
        free(r);
        if (functions && functions->logger)
            functions->logger(functions->componentEnvironment, instanceName, 4, "logStatusFatal",
                              "pyhost_loader: out of memory");
        return NULL;
    }
    r->magic = IWIP_MAGIC;
    if (functions) r->host = *functions;
    r->mine = r->host;
    r->mine.logger = loader_logger;
    r->mine.componentEnvironment = r;
    r->logging_on = loggingOn != 0;
    /* pythonfmu forwards messages only with loggingOn: always on, the loader filters */
    r->real = fn(instanceName, fmuType, guid, resourceLocation, &r->mine, visible, 1);
    if (!r->real) { /* Python was found, the FMU's Python code did not start in it */
        char buf[IWIP_MSG];
        snprintf(buf, sizeof buf, "fmi2Instantiate failed in %s: %s (can that Python import what the FMU imports? `iwip-fmu doctor FMU` checks)",
                 g_python, r->last_problem[0] ? r->last_problem : "pythonfmu gave no reason");
        fprintf(stderr, "[%s] %s\n", r->name, buf);
        forward(r, r->name, 3, "logStatusError", buf);
        free_record(r);
        return NULL;
    }
    forward(r, r->name, 0, "logAll", g_python); /* with the host's loggingOn only */
    return r;
}

/* pythonfmu's own export: iwip_fmu.fmi calls it from an atexit hook (PythonFMU #229). */
EXPORT void finalizePythonInterpreter(void)
{
    void (*fn)(void) = (void (*)(void))iwip_sym(g_real, "finalizePythonInterpreter");
    if (fn) fn();
}

EXPORT void fmi2FreeInstance(fmi2Component c)
{
    Instance *r = rec(c);
    void (*fn)(fmi2Component) = (void (*)(fmi2Component))sym("fmi2FreeInstance");
    if (!r) return;
    if (fn && !r->fatal) fn(r->real);
    free_record(r);
}

/* The host's logging settings are the loader's filter; pythonfmu keeps logging everything. */
EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[])
{
    Instance *r = rec(c);
    size_t i;
    if (!r) return 3;
    for (i = 0; i < r->n_categories; i++) free(r->categories[i]);
    r->n_categories = 0;
    r->logging_on = on != 0;
    for (i = 0; cat && i < n && i < IWIP_MAX_CATEGORIES; i++)
        if (cat[i] && (r->categories[r->n_categories] = strdup(cat[i]))) r->n_categories++;
    return 0;
}

EXPORT fmi2Status fmi2Reset(fmi2Component c)
{
    static fmi2Status (*fn)(fmi2Component) = NULL;
    Instance *r = rec(c);
    unsigned n0;
    fmi2Status st;
    if (!r) return 3;
    if (r->fatal) return 4;
    if (!fn) fn = (fmi2Status(*)(fmi2Component))sym("fmi2Reset");
    if (!fn) return 3;
    n0 = r->n_errors;
    st = after(r, fn(r->real), n0);
    if (st <= 1) { /* a fresh Python instance: out of the error state */
        r->in_error = 0;
        r->first_error[0] = 0;
    }
    return st;
}

/* GETTER: allowed in the error state; STATEFUL: refused there. */
#define GETTER 0
#define STATEFUL 1
#define FWD(kind, name, params, args)                                       \
    EXPORT fmi2Status name params                                           \
    {                                                                       \
        static fmi2Status(*fn) params = NULL;                               \
        Instance *r = rec(c);                                               \
        unsigned n0;                                                        \
        if (!r) return 3;                                                   \
        if (r->fatal) return 4;                                             \
        if (kind == STATEFUL && r->in_error) return refuse(r, #name);       \
        if (!fn) fn = (fmi2Status(*) params)sym(#name);                     \
        if (!fn) return 3;                                                  \
        n0 = r->n_errors;                                                   \
        return after(r, fn args, n0);                                       \
    }

FWD(STATEFUL, fmi2SetupExperiment, (fmi2Component c, fmi2Boolean tolDef, fmi2Real tol, fmi2Real t0, fmi2Boolean stopDef, fmi2Real t1), (r->real, tolDef, tol, t0, stopDef, t1))
FWD(STATEFUL, fmi2EnterInitializationMode, (fmi2Component c), (r->real))
FWD(STATEFUL, fmi2ExitInitializationMode, (fmi2Component c), (r->real))
FWD(STATEFUL, fmi2Terminate, (fmi2Component c), (r->real))
FWD(GETTER, fmi2GetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]), (r->real, vr, n, v))
FWD(GETTER, fmi2GetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]), (r->real, vr, n, v))
FWD(GETTER, fmi2GetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]), (r->real, vr, n, v))
FWD(GETTER, fmi2GetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]), (r->real, vr, n, v))
FWD(STATEFUL, fmi2SetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]), (r->real, vr, n, v))
FWD(STATEFUL, fmi2SetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]), (r->real, vr, n, v))
FWD(STATEFUL, fmi2SetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]), (r->real, vr, n, v))
FWD(STATEFUL, fmi2SetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]), (r->real, vr, n, v))
FWD(GETTER, fmi2GetFMUstate, (fmi2Component c, fmi2FMUstate *s), (r->real, s))
FWD(STATEFUL, fmi2SetFMUstate, (fmi2Component c, fmi2FMUstate s), (r->real, s))
FWD(GETTER, fmi2FreeFMUstate, (fmi2Component c, fmi2FMUstate *s), (r->real, s))
FWD(GETTER, fmi2SerializedFMUstateSize, (fmi2Component c, fmi2FMUstate s, size_t *n), (r->real, s, n))
FWD(GETTER, fmi2SerializeFMUstate, (fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n), (r->real, s, b, n))
FWD(STATEFUL, fmi2DeSerializeFMUstate, (fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s), (r->real, b, n, s))
FWD(GETTER, fmi2GetDirectionalDerivative, (fmi2Component c, const fmi2ValueReference u[], size_t nu, const fmi2ValueReference z[], size_t nz, const fmi2Real dv[], fmi2Real dz[]), (r->real, u, nu, z, nz, dv, dz))
FWD(STATEFUL, fmi2SetRealInputDerivatives, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer order[], const fmi2Real v[]), (r->real, vr, n, order, v))
FWD(GETTER, fmi2GetRealOutputDerivatives, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer order[], fmi2Real v[]), (r->real, vr, n, order, v))
FWD(STATEFUL, fmi2DoStep, (fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noPrior), (r->real, t, h, noPrior))
FWD(STATEFUL, fmi2CancelStep, (fmi2Component c), (r->real))
FWD(GETTER, fmi2GetStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Status *v), (r->real, k, v))
FWD(GETTER, fmi2GetRealStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Real *v), (r->real, k, v))
FWD(GETTER, fmi2GetIntegerStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Integer *v), (r->real, k, v))
FWD(GETTER, fmi2GetBooleanStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v), (r->real, k, v))
FWD(GETTER, fmi2GetStringStatus, (fmi2Component c, const fmi2StatusKind k, fmi2String *v), (r->real, k, v))
