/*
 * pyhost_fmi3.c - the FMI 3.0 side of the loader (the core is pyhost_core.c): the exported
 * fmi3* functions, forwarded to pythonfmu3's binary.
 *
 * pythonfmu3 0.3.4 turns a Python exception into fmi3Fatal and ignores what every Python
 * method but do_step returns; the core's instance record makes a slave's logged error an
 * fmi3Error (FMI 3.0 section 2.3.1).  fmi3GetVersion answers without Python.  Also:
 * pythonfmu3 drops fmi3EnterInitializationMode's startTime; the loader hands it to the slave
 * with the real binary's fmi3SetTime first (AdapterSlave3.set_time), and refuses fmi3SetTime
 * from the host (a Model Exchange function), as it refuses Model Exchange and Scheduled
 * Execution instantiation (the FMUs are co-simulation only).  fmi3FunctionTypes.h is the
 * Modelica Association's header (fmi3/, 2-Clause BSD).
 */
#ifndef _WIN32
#define _GNU_SOURCE
#endif
#include "pyhost_core.h"

#include <stdio.h>

#include "fmi3/fmi3FunctionTypes.h"

/* Recognised by iwip_fmu.export.loader (bump when the loader changes). */
__attribute__((used)) static const char iwip_loader_id[] = "iwip pyhost_loader3 2";

typedef struct {
    IwipRecord core; /* first: the handle is a record */
    fmi3InstanceEnvironment host_env;
    fmi3LogMessageCallback host_log;
} Instance;

/* FMI 3.0 messages are plain text (no printf format). */
static void emit(IwipRecord *r, const char *name, int status, const char *category, const char *text)
{
    Instance *in = (Instance *)r;
    (void)name;
    if (in->host_log) in->host_log(in->host_env, (fmi3Status)status, category, text);
}

static void loader_logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message)
{
    IwipRecord *r = iwip_rec(env);
    if (r) iwip_note(r, NULL, status, category, message ? message : "");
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
    Instance *in;
    fmi3InstantiateCoSimulationTYPE *fn = (fmi3InstantiateCoSimulationTYPE *)iwip_real_sym("fmi3InstantiateCoSimulation");
    (void)intermediateUpdate;
    if (!fn) {
        const char *why = iwip_no_python(instanceName, "fmi3InstantiateCoSimulation", "pythonfmu3");
        if (logMessage) logMessage(instanceEnvironment, fmi3Error, "logStatusError", why);
        return NULL;
    }
    in = (Instance *)iwip_record_new(sizeof *in, instanceName, emit);
    if (!in) {
        if (logMessage) logMessage(instanceEnvironment, fmi3Fatal, "logStatusFatal", "pyhost_loader3: out of memory");
        return NULL;
    }
    in->host_env = instanceEnvironment;
    in->host_log = logMessage;
    in->core.logging_on = loggingOn != 0;
    iwip_thread_enter();
    in->core.real = fn(instanceName, instantiationToken, resourcePath, visible, fmi3True, eventModeUsed,
                       earlyReturnAllowed, requiredIntermediateVariables, nRequiredIntermediateVariables,
                       (fmi3InstanceEnvironment)in, loader_logger, NULL);
    if (!in->core.real) {
        iwip_instantiate_failed(&in->core, "fmi3InstantiateCoSimulation", "pythonfmu3");
        iwip_record_free(&in->core);
        return NULL;
    }
    iwip_forward(&in->core, fmi3OK, "logAll", iwip_python_text());
    return (fmi3Instance)in;
}

EXPORT fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                                 fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                                 fmi3InstanceEnvironment instanceEnvironment,
                                                 fmi3LogMessageCallback logMessage)
{
    (void)instanceName; (void)instantiationToken; (void)resourcePath; (void)visible; (void)loggingOn;
    if (logMessage)
        logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                   "fmi3InstantiateModelExchange: this FMU supports co-simulation only");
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

EXPORT void fmi3FreeInstance(fmi3Instance c)
{
    IwipRecord *r = iwip_rec(c);
    fmi3FreeInstanceTYPE *fn = (fmi3FreeInstanceTYPE *)iwip_real_sym("fmi3FreeInstance");
    if (!r) return;
    iwip_thread_enter();
    if (fn && !r->fatal) fn(r->real);
    iwip_record_free(r);
}

EXPORT fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean on, size_t n, const fmi3String cat[])
{
    return (fmi3Status)iwip_set_debug_logging(iwip_rec(c), on, n, cat);
}

EXPORT fmi3Status fmi3Reset(fmi3Instance c)
{
    static fmi3ResetTYPE *fn = NULL;
    IwipRecord *r = iwip_rec(c);
    int st = iwip_begin(r, GETTER, "fmi3Reset", (void **)&fn);
    unsigned n0;
    if (st >= 0) return (fmi3Status)st;
    n0 = r->n_errors;
    return (fmi3Status)iwip_after_reset(r, fn(r->real), n0);
}

/* startTime goes to the slave through the real fmi3SetTime (pythonfmu3 drops it). */
EXPORT fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean tolDef, fmi3Float64 tol, fmi3Float64 t0,
                                              fmi3Boolean stopDef, fmi3Float64 t1)
{
    static fmi3EnterInitializationModeTYPE *fn = NULL;
    static fmi3SetTimeTYPE *set_time = NULL;
    IwipRecord *r = iwip_rec(c);
    int st = iwip_begin(r, STATEFUL, "fmi3EnterInitializationMode", (void **)&fn);
    unsigned n0;
    if (st >= 0) return (fmi3Status)st;
    if (!set_time && !(set_time = (fmi3SetTimeTYPE *)iwip_real_sym("fmi3SetTime"))) return fmi3Error;
    n0 = r->n_errors;
    st = iwip_after(r, set_time(r->real, t0), n0);
    if (st >= fmi3Error) return (fmi3Status)st;
    return (fmi3Status)iwip_after(r, fn(r->real, tolDef, tol, t0, stopDef, t1), n0);
}

EXPORT fmi3Status fmi3SetTime(fmi3Instance c, fmi3Float64 time)
{
    IwipRecord *r = iwip_rec(c);
    char buf[IWIP_MSG];
    if (!r) return fmi3Error;
    snprintf(buf, sizeof buf, "fmi3SetTime(%.17g): a Model Exchange function; this FMU supports co-simulation only", time);
    iwip_forward(r, fmi3Error, "logStatusError", buf);
    return fmi3Error;
}

#define VR const fmi3ValueReference vr[], size_t nvr
#define FWD(kind, name, params, args) IWIP_FWD(fmi3Status, kind, name, params, args)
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
FWD(PURE, fmi3GetFMUState, (fmi3Instance c, fmi3FMUState *s), (r->real, s))
FWD(RESTORE, fmi3SetFMUState, (fmi3Instance c, fmi3FMUState s), (r->real, s))
FWD(PURE, fmi3FreeFMUState, (fmi3Instance c, fmi3FMUState *s), (r->real, s))
FWD(PURE, fmi3SerializedFMUStateSize, (fmi3Instance c, fmi3FMUState s, size_t *n), (r->real, s, n))
FWD(PURE, fmi3SerializeFMUState, (fmi3Instance c, fmi3FMUState s, fmi3Byte b[], size_t n), (r->real, s, b, n))
FWD(PURE, fmi3DeserializeFMUState, (fmi3Instance c, const fmi3Byte b[], size_t n, fmi3FMUState *s), (r->real, b, n, s))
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
