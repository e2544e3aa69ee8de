/*
 * pyhost_loader3.c - FMI 3.0 binary that makes a pythonfmu3 FMU run in any host that has a
 * CPython 3.10-3.13 within reach, found at run time (the FMI 3.0 twin of pyhost_loader.c).
 *
 * pythonfmu3 0.3.4's Linux binary, like pythonfmu's, uses the Python C API without linking
 * libpython: a native host's dlopen fails on an undefined symbol.  This file is compiled
 * at FMU build time (iwip_fmu.export.fmi3) with pyfind_posix.c into
 * binaries/x86_64-linux/<id>.so; pythonfmu3's binary becomes <id>_pythonfmu.so next to it
 * and is loaded on the first fmi3InstantiateCoSimulation, after the platform part found a
 * Python (search order: docs/portability.md).  fmi3GetVersion answers without Python.
 *
 * The instance record (as in pyhost_loader.c): pythonfmu3 turns a Python exception into
 * fmi3Fatal and ignores what every Python method but do_step returns, so the loader
 * counts the messages of status fmi3Error with category "logStatusError" that the slave
 * logs (iwip_fmu.slave.fmi3.AdapterSlave3.fail): a call during which one arrives
 * returns fmi3Error, and the instance stays in the error state (FMI 3.0 section 2.3.1:
 * then only getters, fmi3Reset and fmi3FreeInstance; the others return fmi3Error without
 * reaching Python).  After fmi3Fatal nothing is forwarded, fmi3FreeInstance included
 * (pythonfmu3's handler already released the Python instance).
 *
 * Also: pythonfmu3 0.3.4 drops fmi3EnterInitializationMode's startTime; the loader hands
 * it to the slave with the real binary's fmi3SetTime first (AdapterSlave3.set_time), and
 * refuses fmi3SetTime from the host (a Model Exchange function), as it refuses Model
 * Exchange and Scheduled Execution instantiation (the FMUs are co-simulation only).
 */
#ifndef _WIN32
#define _GNU_SOURCE
#endif
#include "pyhost.h"

#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3FunctionTypes.h"

/* Recognised by iwip_fmu.export.fmi3 (bump when the loader changes). */
__attribute__((used)) static const char iwip_loader_id[] = "iwip pyhost_loader3 1";

static void *g_real = NULL;
static char g_error[16384] = "";
static IwipChoice g_choice;
static char g_python[16384] = "";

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

EXPORT const char *iwip_loader_python(void)
{
    return g_python;
}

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

#define IWIP_MAGIC 0x1d3f5a73u
#define IWIP_MAX_CATEGORIES 64
#define IWIP_MSG 8192

typedef struct {
    unsigned magic;
    fmi3Instance real;
    fmi3InstanceEnvironment host_env;
    fmi3LogMessageCallback host_log;
    char *name;
    int logging_on;
    size_t n_categories;
    char *categories[IWIP_MAX_CATEGORIES];
    unsigned n_errors;
    int in_error;
    int fatal;
    char first_error[2048];
    char last_problem[2048];
} Instance;

static Instance *rec(fmi3Instance c)
{
    Instance *r = (Instance *)c;
    return (r && r->magic == IWIP_MAGIC) ? r : NULL;
}

static int category_enabled(const Instance *r, const char *category)
{
    size_t i;
    if (r->n_categories == 0) return 1;
    for (i = 0; i < r->n_categories; i++)
        if (category && strcmp(r->categories[i], category) == 0) return 1;
    return 0;
}

/* To the host: Warning and worse always, the rest with the host's logging on for the
 * category.  FMI 3.0 messages are plain text (no printf format). */
static void forward(Instance *r, fmi3Status status, const char *category, const char *text)
{
    if (!r->host_log) return;
    if (status < fmi3Warning && !(r->logging_on && category_enabled(r, category))) return;
    r->host_log(r->host_env, status, category, text);
}

static void loader_logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message)
{
    Instance *r = rec((fmi3Instance)env);
    const char *text = message ? message : "";
    if (!r) return;
    if (status >= fmi3Error) snprintf(r->last_problem, sizeof r->last_problem, "%s", text);
    if (status == fmi3Error && category && strcmp(category, "logStatusError") == 0) {
        r->n_errors++;
        if (!r->in_error) {
            r->in_error = 1;
            snprintf(r->first_error, sizeof r->first_error, "%s", text);
        }
    }
    forward(r, status, category, text);
}

static fmi3Status refuse(Instance *r, const char *fn)
{
    char buf[IWIP_MSG];
    snprintf(buf, sizeof buf, "%s: instance is in error state after: %s", fn, r->first_error);
    forward(r, fmi3Error, "logStatusError", buf);
    return fmi3Error;
}

static fmi3Status after(Instance *r, fmi3Status st, unsigned n0)
{
    if (st == fmi3Fatal) {
        r->fatal = 1;
        return fmi3Fatal;
    }
    if (r->n_errors != n0 && st < fmi3Error) return fmi3Error;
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

EXPORT const char *fmi3GetVersion(void)
{
    return "3.0";
}

EXPORT fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                                fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                                fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                                const fmi3ValueReference requiredIntermediateVariables[],
                                                size_t nRequiredIntermediateVariables,
                                                fmi3InstanceEnvironment instanceEnvironment,
                                                fmi3LogMessageCallback logMessage,
                                                fmi3IntermediateUpdateCallback intermediateUpdate)
{
    Instance *r;
    fmi3InstantiateCoSimulationTYPE *fn = (fmi3InstantiateCoSimulationTYPE *)sym("fmi3InstantiateCoSimulation");
    (void)intermediateUpdate;
    if (!fn) {
        if (!g_error[0]) snprintf(g_error, sizeof g_error, "pyhost_loader3: fmi3InstantiateCoSimulation missing in the pythonfmu3 binary");
        fprintf(stderr, "[%s] fmi3InstantiateCoSimulation failed: %s\n", instanceName ? instanceName : "FMU", g_error);
        if (logMessage) logMessage(instanceEnvironment, fmi3Error, "logStatusError", g_error);
        return NULL;
    }
    r = (Instance *)calloc(1, sizeof *r);
    if (!r || !(r->name = strdup(instanceName ? instanceName : ""))) {
        free(r);
        if (logMessage) logMessage(instanceEnvironment, fmi3Fatal, "logStatusFatal", "pyhost_loader3: out of memory");
        return NULL;
    }
    r->magic = IWIP_MAGIC;
    r->host_env = instanceEnvironment;
    r->host_log = logMessage;
    r->logging_on = loggingOn != 0;
    r->real = fn(instanceName, instantiationToken, resourcePath, visible, fmi3True, eventModeUsed, earlyReturnAllowed,
                 requiredIntermediateVariables, nRequiredIntermediateVariables, (fmi3InstanceEnvironment)r,
                 loader_logger, NULL);
    if (!r->real) {
        char buf[IWIP_MSG];
        snprintf(buf, sizeof buf, "fmi3InstantiateCoSimulation failed in %s: %s (can that Python import what the FMU imports? `iwip-fmu doctor FMU` checks)",
                 g_python, r->last_problem[0] ? r->last_problem : "pythonfmu3 gave no reason");
        fprintf(stderr, "[%s] %s\n", r->name, buf);
        forward(r, fmi3Error, "logStatusError", buf);
        free_record(r);
        return NULL;
    }
    forward(r, fmi3OK, "logAll", g_python);
    return (fmi3Instance)r;
}

EXPORT fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                                 fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                                 fmi3InstanceEnvironment instanceEnvironment,
                                                 fmi3LogMessageCallback logMessage)
{
    (void)instantiationToken; (void)resourcePath; (void)visible; (void)loggingOn;
    if (logMessage)
        logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                   "fmi3InstantiateModelExchange: this FMU supports co-simulation only");
    (void)instanceName;
    return NULL;
}

EXPORT fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                                      fmi3String resourcePath, fmi3Boolean visible,
                                                      fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
                                                      fmi3LogMessageCallback logMessage,
                                                      fmi3ClockUpdateCallback clockUpdate,
                                                      fmi3LockPreemptionCallback lockPreemption,
                                                      fmi3UnlockPreemptionCallback unlockPreemption)
{
    (void)instanceName; (void)instantiationToken; (void)resourcePath; (void)visible; (void)loggingOn;
    (void)clockUpdate; (void)lockPreemption; (void)unlockPreemption;
    if (logMessage)
        logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                   "fmi3InstantiateScheduledExecution: this FMU supports co-simulation only");
    return NULL;
}

EXPORT void finalizePythonInterpreter(void)
{
    void (*fn)(void) = (void (*)(void))iwip_sym(g_real, "finalizePythonInterpreter");
    if (fn) fn();
}

EXPORT void fmi3FreeInstance(fmi3Instance c)
{
    Instance *r = rec(c);
    fmi3FreeInstanceTYPE *fn = (fmi3FreeInstanceTYPE *)sym("fmi3FreeInstance");
    if (!r) return;
    if (fn && !r->fatal) fn(r->real);
    free_record(r);
}

EXPORT fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean on, size_t n, const fmi3String cat[])
{
    Instance *r = rec(c);
    size_t i;
    if (!r) return fmi3Error;
    for (i = 0; i < r->n_categories; i++) free(r->categories[i]);
    r->n_categories = 0;
    r->logging_on = on != 0;
    for (i = 0; cat && i < n && i < IWIP_MAX_CATEGORIES; i++)
        if (cat[i] && (r->categories[r->n_categories] = strdup(cat[i]))) r->n_categories++;
    return fmi3OK;
}

EXPORT fmi3Status fmi3Reset(fmi3Instance c)
{
    static fmi3ResetTYPE *fn = NULL;
    Instance *r = rec(c);
    unsigned n0;
    fmi3Status st;
    if (!r) return fmi3Error;
    if (r->fatal) return fmi3Fatal;
    if (!fn) fn = (fmi3ResetTYPE *)sym("fmi3Reset");
    if (!fn) return fmi3Error;
    n0 = r->n_errors;
    st = after(r, fn(r->real), n0);
    if (st <= fmi3Warning) {
        r->in_error = 0;
        r->first_error[0] = 0;
    }
    return st;
}

/* startTime goes to the slave through the real fmi3SetTime (pythonfmu3 drops it). */
EXPORT fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean tolDef, fmi3Float64 tol, fmi3Float64 t0,
                                              fmi3Boolean stopDef, fmi3Float64 t1)
{
    static fmi3EnterInitializationModeTYPE *fn = NULL;
    static fmi3SetTimeTYPE *set_time = NULL;
    Instance *r = rec(c);
    unsigned n0;
    fmi3Status st;
    if (!r) return fmi3Error;
    if (r->fatal) return fmi3Fatal;
    if (r->in_error) return refuse(r, "fmi3EnterInitializationMode");
    if (!fn) fn = (fmi3EnterInitializationModeTYPE *)sym("fmi3EnterInitializationMode");
    if (!set_time) set_time = (fmi3SetTimeTYPE *)sym("fmi3SetTime");
    if (!fn || !set_time) return fmi3Error;
    n0 = r->n_errors;
    st = after(r, set_time(r->real, t0), n0);
    if (st >= fmi3Error) return st;
    return after(r, fn(r->real, tolDef, tol, t0, stopDef, t1), n0);
}

EXPORT fmi3Status fmi3SetTime(fmi3Instance c, fmi3Float64 time)
{
    Instance *r = rec(c);
    char buf[IWIP_MSG];
    if (!r) return fmi3Error;
    snprintf(buf, sizeof buf, "fmi3SetTime(%.17g): a Model Exchange function; this FMU supports co-simulation only", time);
    forward(r, fmi3Error, "logStatusError", buf);
    return fmi3Error;
}

#define GETTER 0
#define STATEFUL 1
#define FWD(kind, name, params, args)                                       \
    EXPORT fmi3Status name params                                           \
    {                                                                       \
        static name##TYPE *fn = NULL;                                       \
        Instance *r = rec(c);                                               \
        unsigned n0;                                                        \
        if (!r) return fmi3Error;                                           \
        if (r->fatal) return fmi3Fatal;                                     \
        if (kind == STATEFUL && r->in_error) return refuse(r, #name);       \
        if (!fn) fn = (name##TYPE *)sym(#name);                             \
        if (!fn) return fmi3Error;                                          \
        n0 = r->n_errors;                                                   \
        return after(r, fn args, n0);                                       \
    }

#define VR const fmi3ValueReference vr[], size_t nvr
#define FWD_GET(name, T) FWD(GETTER, name, (fmi3Instance c, VR, T v[], size_t nv), (r->real, vr, nvr, v, nv))
#define FWD_SET(name, T) FWD(STATEFUL, name, (fmi3Instance c, VR, const T v[], size_t nv), (r->real, vr, nvr, v, nv))

FWD(STATEFUL, fmi3ExitInitializationMode, (fmi3Instance c), (r->real))
FWD(STATEFUL, fmi3EnterEventMode, (fmi3Instance c), (r->real))
FWD(STATEFUL, fmi3Terminate, (fmi3Instance c), (r->real))
FWD_GET(fmi3GetFloat32, fmi3Float32)
FWD_GET(fmi3GetFloat64, fmi3Float64)
FWD_GET(fmi3GetInt8, fmi3Int8)
FWD_GET(fmi3GetUInt8, fmi3UInt8)
FWD_GET(fmi3GetInt16, fmi3Int16)
FWD_GET(fmi3GetUInt16, fmi3UInt16)
FWD_GET(fmi3GetInt32, fmi3Int32)
FWD_GET(fmi3GetUInt32, fmi3UInt32)
FWD_GET(fmi3GetInt64, fmi3Int64)
FWD_GET(fmi3GetUInt64, fmi3UInt64)
FWD_GET(fmi3GetBoolean, fmi3Boolean)
FWD_GET(fmi3GetString, fmi3String)
FWD(GETTER, fmi3GetBinary, (fmi3Instance c, VR, size_t sizes[], fmi3Binary v[], size_t nv), (r->real, vr, nvr, sizes, v, nv))
FWD(GETTER, fmi3GetClock, (fmi3Instance c, VR, fmi3Clock v[]), (r->real, vr, nvr, v))
FWD_SET(fmi3SetFloat32, fmi3Float32)
FWD_SET(fmi3SetFloat64, fmi3Float64)
FWD_SET(fmi3SetInt8, fmi3Int8)
FWD_SET(fmi3SetUInt8, fmi3UInt8)
FWD_SET(fmi3SetInt16, fmi3Int16)
FWD_SET(fmi3SetUInt16, fmi3UInt16)
FWD_SET(fmi3SetInt32, fmi3Int32)
FWD_SET(fmi3SetUInt32, fmi3UInt32)
FWD_SET(fmi3SetInt64, fmi3Int64)
FWD_SET(fmi3SetUInt64, fmi3UInt64)
FWD_SET(fmi3SetBoolean, fmi3Boolean)
FWD_SET(fmi3SetString, fmi3String)
FWD(STATEFUL, fmi3SetBinary, (fmi3Instance c, VR, const size_t sizes[], const fmi3Binary v[], size_t nv), (r->real, vr, nvr, sizes, v, nv))
FWD(STATEFUL, fmi3SetClock, (fmi3Instance c, VR, const fmi3Clock v[]), (r->real, vr, nvr, v))
FWD(GETTER, fmi3GetNumberOfVariableDependencies, (fmi3Instance c, fmi3ValueReference vr, size_t *n), (r->real, vr, n))
FWD(GETTER, fmi3GetVariableDependencies, (fmi3Instance c, fmi3ValueReference dep, size_t ei[], fmi3ValueReference ind[], size_t ie[], fmi3DependencyKind k[], size_t n), (r->real, dep, ei, ind, ie, k, n))
FWD(GETTER, fmi3GetFMUState, (fmi3Instance c, fmi3FMUState *s), (r->real, s))
FWD(STATEFUL, fmi3SetFMUState, (fmi3Instance c, fmi3FMUState s), (r->real, s))
FWD(GETTER, fmi3FreeFMUState, (fmi3Instance c, fmi3FMUState *s), (r->real, s))
FWD(GETTER, fmi3SerializedFMUStateSize, (fmi3Instance c, fmi3FMUState s, size_t *n), (r->real, s, n))
FWD(GETTER, fmi3SerializeFMUState, (fmi3Instance c, fmi3FMUState s, fmi3Byte b[], size_t n), (r->real, s, b, n))
FWD(STATEFUL, fmi3DeserializeFMUState, (fmi3Instance c, const fmi3Byte b[], size_t n, fmi3FMUState *s), (r->real, b, n, s))
FWD(GETTER, fmi3GetDirectionalDerivative, (fmi3Instance c, const fmi3ValueReference u[], size_t nu, const fmi3ValueReference k[], size_t nk, const fmi3Float64 s[], size_t ns, fmi3Float64 o[], size_t no), (r->real, u, nu, k, nk, s, ns, o, no))
FWD(GETTER, fmi3GetAdjointDerivative, (fmi3Instance c, const fmi3ValueReference u[], size_t nu, const fmi3ValueReference k[], size_t nk, const fmi3Float64 s[], size_t ns, fmi3Float64 o[], size_t no), (r->real, u, nu, k, nk, s, ns, o, no))
FWD(STATEFUL, fmi3EnterConfigurationMode, (fmi3Instance c), (r->real))
FWD(STATEFUL, fmi3ExitConfigurationMode, (fmi3Instance c), (r->real))
FWD(GETTER, fmi3GetIntervalDecimal, (fmi3Instance c, VR, fmi3Float64 iv[], fmi3IntervalQualifier q[]), (r->real, vr, nvr, iv, q))
FWD(GETTER, fmi3GetIntervalFraction, (fmi3Instance c, VR, fmi3UInt64 cnt[], fmi3UInt64 res[], fmi3IntervalQualifier q[]), (r->real, vr, nvr, cnt, res, q))
FWD(GETTER, fmi3GetShiftDecimal, (fmi3Instance c, VR, fmi3Float64 sh[]), (r->real, vr, nvr, sh))
FWD(GETTER, fmi3GetShiftFraction, (fmi3Instance c, VR, fmi3UInt64 cnt[], fmi3UInt64 res[]), (r->real, vr, nvr, cnt, res))
FWD(STATEFUL, fmi3SetIntervalDecimal, (fmi3Instance c, VR, const fmi3Float64 iv[]), (r->real, vr, nvr, iv))
FWD(STATEFUL, fmi3SetIntervalFraction, (fmi3Instance c, VR, const fmi3UInt64 cnt[], const fmi3UInt64 res[]), (r->real, vr, nvr, cnt, res))
FWD(STATEFUL, fmi3SetShiftDecimal, (fmi3Instance c, VR, const fmi3Float64 sh[]), (r->real, vr, nvr, sh))
FWD(STATEFUL, fmi3SetShiftFraction, (fmi3Instance c, VR, const fmi3UInt64 cnt[], const fmi3UInt64 res[]), (r->real, vr, nvr, cnt, res))
FWD(STATEFUL, fmi3EvaluateDiscreteStates, (fmi3Instance c), (r->real))
FWD(STATEFUL, fmi3UpdateDiscreteStates, (fmi3Instance c, fmi3Boolean *a, fmi3Boolean *b, fmi3Boolean *d, fmi3Boolean *e, fmi3Boolean *f, fmi3Float64 *g), (r->real, a, b, d, e, f, g))
FWD(STATEFUL, fmi3EnterContinuousTimeMode, (fmi3Instance c), (r->real))
FWD(STATEFUL, fmi3CompletedIntegratorStep, (fmi3Instance c, fmi3Boolean np, fmi3Boolean *ev, fmi3Boolean *term), (r->real, np, ev, term))
FWD(STATEFUL, fmi3SetContinuousStates, (fmi3Instance c, const fmi3Float64 x[], size_t n), (r->real, x, n))
FWD(GETTER, fmi3GetContinuousStateDerivatives, (fmi3Instance c, fmi3Float64 d[], size_t n), (r->real, d, n))
FWD(GETTER, fmi3GetEventIndicators, (fmi3Instance c, fmi3Float64 e[], size_t n), (r->real, e, n))
FWD(GETTER, fmi3GetContinuousStates, (fmi3Instance c, fmi3Float64 x[], size_t n), (r->real, x, n))
FWD(GETTER, fmi3GetNominalsOfContinuousStates, (fmi3Instance c, fmi3Float64 x[], size_t n), (r->real, x, n))
FWD(GETTER, fmi3GetNumberOfEventIndicators, (fmi3Instance c, size_t *n), (r->real, n))
FWD(GETTER, fmi3GetNumberOfContinuousStates, (fmi3Instance c, size_t *n), (r->real, n))
FWD(STATEFUL, fmi3EnterStepMode, (fmi3Instance c), (r->real))
FWD(GETTER, fmi3GetOutputDerivatives, (fmi3Instance c, VR, const fmi3Int32 order[], fmi3Float64 v[], size_t nv), (r->real, vr, nvr, order, v, nv))
FWD(STATEFUL, fmi3DoStep, (fmi3Instance c, fmi3Float64 t, fmi3Float64 h, fmi3Boolean np, fmi3Boolean *ev, fmi3Boolean *term, fmi3Boolean *early, fmi3Float64 *last), (r->real, t, h, np, ev, term, early, last))
FWD(STATEFUL, fmi3ActivateModelPartition, (fmi3Instance c, fmi3ValueReference clk, fmi3Float64 t), (r->real, clk, t))
