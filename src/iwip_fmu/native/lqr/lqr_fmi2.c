/* LQRController: the FMI 2.0 co-simulation API over lqr_model.c (standard headers only). */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "lqr_model.h"

#define LQR_GUID "{5b0f7a52-27c4-4b1e-9a2f-1c9e0d27a0b1}"

typedef struct {
    lqr_model *m;
    fmi2CallbackFunctions cb;
} inst2;

static void log_fmi2(void *env, const char *instance, int is_error, const char *msg) {
    inst2 *c = env;
    if (!c->cb.logger) return;
    /* the message is a format string for the master's logger: escape '%' */
    char buf[1024];
    size_t j = 0;
    for (size_t i = 0; msg[i] && j + 2 < sizeof buf; i++) {
        if (msg[i] == '%') buf[j++] = '%';
        buf[j++] = msg[i];
    }
    buf[j] = 0;
    c->cb.logger(c->cb.componentEnvironment, instance, is_error ? fmi2Error : fmi2OK,
                 is_error ? "logStatusError" : "logAll", buf);
}

#define M(c) (((inst2 *)(c))->m)
#define ST(x) ((x) ? fmi2Error : fmi2OK)
#define CHECK(c)                                                                                   \
    if (!(c)) return fmi2Error

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    (void)fmuResourceLocation;
    (void)visible;
    const char *name = instanceName ? instanceName : "";
    const char *why = NULL;
    if (fmuType != fmi2CoSimulation) why = "fmuType is not fmi2CoSimulation (no Model Exchange)";
    else if (!fmuGUID || strcmp(fmuGUID, LQR_GUID) != 0)
        why = "fmuGUID differs from the modelDescription's guid";
    else if (!instanceName || !*instanceName) why = "instanceName is empty";
    if (why) {
        if (functions && functions->logger) {
            inst2 tmp = {NULL, *functions}; /* formatted here, '%' escaped: no varargs passed */
            char line[512];
            snprintf(line, sizeof line, LQR_MODEL_NAME " '%s': fmi2Instantiate: %s", name, why);
            log_fmi2(&tmp, name, 1, line);
        }
        return NULL;
    }
    inst2 *c = calloc(1, sizeof *c);
    if (!c) return NULL;
    if (functions) c->cb = *functions;
    c->m = lqr_new(0, name, log_fmi2, c, loggingOn);
    if (!c->m) {
        free(c);
        return NULL;
    }
    return c;
}

void fmi2FreeInstance(fmi2Component c) {
    if (!c) return;
    lqr_free(M(c));
    free(c);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    (void)nCategories;
    (void)categories;
    CHECK(c);
    M(c)->logging_on = loggingOn;
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    CHECK(c);
    return ST(lqr_setup(M(c), "fmi2SetupExperiment", startTime));
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    CHECK(c);
    return ST(lqr_enter_init(M(c), "fmi2EnterInitializationMode"));
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    CHECK(c);
    return ST(lqr_exit_init(M(c), "fmi2ExitInitializationMode"));
}

fmi2Status fmi2Terminate(fmi2Component c) {
    CHECK(c);
    return ST(lqr_terminate(M(c), "fmi2Terminate"));
}

fmi2Status fmi2Reset(fmi2Component c) {
    CHECK(c);
    lqr_reset(M(c));
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[]) {
    CHECK(c);
    return ST(lqr_get_real(M(c), "fmi2GetReal", vr, nvr, value));
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    CHECK(c);
    return ST(lqr_set_real(M(c), "fmi2SetReal", vr, nvr, value));
}

#define WRONG(fn, call, T, setter, ...)                                                            \
    fmi2Status fn(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, __VA_ARGS__) {       \
        (void)value;                                                                               \
        CHECK(c);                                                                                  \
        return ST(lqr_wrong_type(M(c), call, vr, nvr, T, setter));                                 \
    }

WRONG(fmi2GetInteger, "fmi2GetInteger", T_INTEGER, 0, fmi2Integer value[])
WRONG(fmi2GetBoolean, "fmi2GetBoolean", T_BOOLEAN, 0, fmi2Boolean value[])
WRONG(fmi2GetString, "fmi2GetString", T_STRING, 0, fmi2String value[])
WRONG(fmi2SetInteger, "fmi2SetInteger", T_INTEGER, 1, const fmi2Integer value[])
WRONG(fmi2SetBoolean, "fmi2SetBoolean", T_BOOLEAN, 1, const fmi2Boolean value[])
WRONG(fmi2SetString, "fmi2SetString", T_STRING, 1, const fmi2String value[])

#define NO_STATE "canGetAndSetFMUstate=\"false\""
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) {
    (void)s;
    CHECK(c);
    return ST(lqr_unsupported(M(c), "fmi2GetFMUstate", NO_STATE));
}
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) {
    (void)s;
    CHECK(c);
    return ST(lqr_unsupported(M(c), "fmi2SetFMUstate", NO_STATE));
}
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) {
    (void)s;
    CHECK(c);
    return ST(lqr_unsupported(M(c), "fmi2FreeFMUstate", NO_STATE));
}
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) {
    (void)s;
    (void)n;
    CHECK(c);
    return ST(lqr_unsupported(M(c), "fmi2SerializedFMUstateSize", "canSerializeFMUstate=\"false\""));
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) {
    (void)s;
    (void)b;
    (void)n;
    CHECK(c);
    return ST(lqr_unsupported(M(c), "fmi2SerializeFMUstate", "canSerializeFMUstate=\"false\""));
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n,
                                   fmi2FMUstate *s) {
    (void)s;
    (void)b;
    (void)n;
    CHECK(c);
    return ST(lqr_unsupported(M(c), "fmi2DeSerializeFMUstate", "canSerializeFMUstate=\"false\""));
}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz,
                                        const fmi2Real du[], fmi2Real dz[]) {
    (void)u, (void)nu, (void)z, (void)nz, (void)du, (void)dz;
    CHECK(c);
    return ST(lqr_unsupported(M(c), "fmi2GetDirectionalDerivative",
                              "providesDirectionalDerivative=\"false\""));
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[]) {
    (void)vr, (void)nvr, (void)order, (void)value;
    CHECK(c);
    return ST(lqr_unsupported(M(c), "fmi2SetRealInputDerivatives", "canInterpolateInputs=\"false\""));
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[],
                                        fmi2Real value[]) {
    (void)vr, (void)nvr, (void)order, (void)value;
    CHECK(c);
    return ST(lqr_unsupported(M(c), "fmi2GetRealOutputDerivatives",
                              "maxOutputDerivativeOrder=\"0\""));
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    (void)noSetFMUStatePriorToCurrentPoint;
    CHECK(c);
    return ST(lqr_do_step(M(c), "fmi2DoStep", currentCommunicationPoint, communicationStepSize));
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    CHECK(c);
    return ST(lqr_unsupported(M(c), "fmi2CancelStep", "fmi2DoStep never returns fmi2Pending"));
}

#define STATUS(fn, T)                                                                              \
    fmi2Status fn(fmi2Component c, const fmi2StatusKind s, T *value) {                             \
        (void)s;                                                                                   \
        (void)value;                                                                               \
        CHECK(c);                                                                                  \
        return ST(lqr_unsupported(M(c), #fn, "fmi2DoStep never returns fmi2Pending"));             \
    }
STATUS(fmi2GetStatus, fmi2Status)
STATUS(fmi2GetRealStatus, fmi2Real)
STATUS(fmi2GetIntegerStatus, fmi2Integer)
STATUS(fmi2GetBooleanStatus, fmi2Boolean)
STATUS(fmi2GetStringStatus, fmi2String)
