/*
 * pyhost_fmi2.c - the FMI 2.0 side of the loader (the core is pyhost_core.c): the exported
 * fmi2* functions, forwarded to pythonfmu's binary.
 *
 * fmi2GetVersion and fmi2GetTypesPlatform answer without Python.  pythonfmu gets `mine`:
 * the host's callbacks with the loader's logger and the record as componentEnvironment
 * (pythonfmu 0.7.0 keeps a pointer to that struct, so it lives in the record).
 */
#ifndef _WIN32
#define _GNU_SOURCE
#endif
#include "pyhost_core.h"

#include <stdarg.h>
#include <stdio.h>
#include <string.h>

/* Recognised by iwip_fmu.export.loader (bump when the loader changes). */
__attribute__((used)) static const char iwip_loader_id[] = "iwip pyhost_loader 6";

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

typedef struct {
    IwipRecord core;             /* first: the handle is a record */
    fmi2CallbackFunctions host;  /* the host's callbacks (copied) */
    fmi2CallbackFunctions mine;  /* what pythonfmu gets */
} Instance;

/* The text goes as the format with every '%' doubled: a host that formats (C hosts, fmpy's
 * logger proxy) prints it exactly, one that does not (a plain ctypes callback) still gets
 * the text; no conversion is left for a host to misread. */
static void emit(IwipRecord *r, const char *name, int status, const char *category, const char *text)
{
    Instance *in = (Instance *)r;
    char esc[2 * IWIP_MSG];
    size_t i, j;
    if (!in->host.logger) return;
    for (i = j = 0; text[i] && j + 2 < sizeof esc; i++) {
        esc[j++] = text[i];
        if (text[i] == '%') esc[j++] = '%';
    }
    esc[j] = 0;
    in->host.logger(in->host.componentEnvironment, name, status, category, esc);
}

/* pythonfmu passes every message as the format string with no arguments (PyLogger ->
 * debugLog(..., message.c_str())), so a conversion in it has no argument to read: format
 * with vsnprintf when the message holds no conversion other than "%%", else take it as
 * it is. */
static void loader_logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                          fmi2String message, ...)
{
    IwipRecord *r = iwip_rec(env);
    char buf[IWIP_MSG];
    const char *p;
    int plain = 1;
    va_list ap;
    if (!r) return;
    for (p = message ? strchr(message, '%') : NULL; p; p = strchr(p + 2, '%'))
        if (p[1] != '%') {
            plain = 0;
            break;
        }
    va_start(ap, message);
    if (!message)
        buf[0] = 0;
    else if (plain)
        vsnprintf(buf, sizeof buf, message, ap);
    else
        snprintf(buf, sizeof buf, "%s", message);
    va_end(ap);
    iwip_note(r, name, status, category, buf);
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

typedef fmi2Component (*Instantiate)(fmi2String, fmi2Type, fmi2String, fmi2String, const fmi2CallbackFunctions *,
                                     fmi2Boolean, fmi2Boolean);

EXPORT fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String guid,
                                     fmi2String resourceLocation, const fmi2CallbackFunctions *functions,
                                     fmi2Boolean visible, fmi2Boolean loggingOn)
{
    Instance *in;
    Instantiate fn = (Instantiate)iwip_real_sym("fmi2Instantiate");
    if (!fn) {
        const char *why = iwip_no_python(instanceName, "fmi2Instantiate", "pythonfmu");
        if (functions && functions->logger)
            functions->logger(functions->componentEnvironment, instanceName, 3, "logStatusError", "%s", why);
        return NULL;
    }
    in = (Instance *)iwip_record_new(sizeof *in, instanceName, emit);
    if (!in) {
        if (functions && functions->logger)
            functions->logger(functions->componentEnvironment, instanceName, 4, "logStatusFatal",
                              "pyhost_loader: out of memory");
        return NULL;
    }
    if (functions) in->host = *functions;
    in->mine = in->host;
    in->mine.logger = loader_logger;
    in->mine.componentEnvironment = in;
    in->core.logging_on = loggingOn != 0;
    iwip_thread_enter();
    /* pythonfmu forwards messages only with loggingOn: always on, the loader filters */
    in->core.real = fn(instanceName, fmuType, guid, resourceLocation, &in->mine, visible, 1);
    if (!in->core.real) {
        iwip_instantiate_failed(&in->core, "fmi2Instantiate", "pythonfmu");
        iwip_record_free(&in->core);
        return NULL;
    }
    iwip_forward(&in->core, 0, "logAll", iwip_python_text()); /* with the host's loggingOn only */
    return in;
}

EXPORT void fmi2FreeInstance(fmi2Component c)
{
    IwipRecord *r = iwip_rec(c);
    void (*fn)(fmi2Component) = (void (*)(fmi2Component))iwip_real_sym("fmi2FreeInstance");
    if (!r) return;
    iwip_thread_enter();
    if (fn && !r->fatal) fn(r->real);
    iwip_record_free(r);
}

EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[])
{
    return iwip_set_debug_logging(iwip_rec(c), on, n, cat);
}

EXPORT fmi2Status fmi2Reset(fmi2Component c)
{
    static fmi2Status (*fn)(fmi2Component) = NULL;
    IwipRecord *r = iwip_rec(c);
    int st = iwip_begin(r, GETTER, "fmi2Reset", (void **)&fn);
    unsigned n0;
    if (st >= 0) return st;
    n0 = r->n_errors;
    return iwip_after_reset(r, fn(r->real), n0);
}

#define FWD(kind, name, params, args) IWIP_FWD(fmi2Status, kind, name, params, args)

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
FWD(PURE, fmi2GetFMUstate, (fmi2Component c, fmi2FMUstate *s), (r->real, s))
FWD(RESTORE, fmi2SetFMUstate, (fmi2Component c, fmi2FMUstate s), (r->real, s))
FWD(PURE, fmi2FreeFMUstate, (fmi2Component c, fmi2FMUstate *s), (r->real, s))
FWD(PURE, fmi2SerializedFMUstateSize, (fmi2Component c, fmi2FMUstate s, size_t *n), (r->real, s, n))
FWD(PURE, fmi2SerializeFMUstate, (fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n), (r->real, s, b, n))
FWD(PURE, fmi2DeSerializeFMUstate, (fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s), (r->real, b, n, s))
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
