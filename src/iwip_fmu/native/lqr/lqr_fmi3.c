/* LQRController: the FMI 3.0 co-simulation API over lqr_model.c (standard headers only). */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "lqr_model.h"

#define LQR_TOKEN "{5b0f7a52-27c4-4b1e-9a2f-1c9e0d27a0b1}"

typedef struct {
    lqr_model *m;
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback log;
} inst3;

static void log_fmi3(void *env, const char *instance, int is_error, const char *msg) {
    (void)instance;
    inst3 *c = env;
    if (c->log) c->log(c->env, is_error ? fmi3Error : fmi3OK, is_error ? "logStatusError" : "logAll", msg);
}

#define M(c) (((inst3 *)(c))->m)
#define ST(x) ((x) ? fmi3Error : fmi3OK)
#define CHECK(c)                                                                                   \
    if (!(c)) return fmi3Error

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    (void)nCategories;
    (void)categories;
    CHECK(instance);
    M(instance)->logging_on = loggingOn;
    return fmi3OK;
}

static void refuse_instantiate(const char *name, fmi3InstanceEnvironment env,
                               fmi3LogMessageCallback log, const char *call, const char *why) {
    char line[512];
    snprintf(line, sizeof line, LQR_MODEL_NAME " '%s': %s: %s", name ? name : "", call, why);
    if (log) log(env, fmi3Error, "logStatusError", line);
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible,
                                          fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    (void)instantiationToken, (void)resourcePath, (void)visible, (void)loggingOn;
    refuse_instantiate(instanceName, instanceEnvironment, logMessage,
                       "fmi3InstantiateModelExchange", "not supported (Co-Simulation only)");
    return NULL;
}

fmi3Instance fmi3InstantiateScheduledExecution(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
    fmi3LockPreemptionCallback lockPreemption, fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instantiationToken, (void)resourcePath, (void)visible, (void)loggingOn;
    (void)clockUpdate, (void)lockPreemption, (void)unlockPreemption;
    refuse_instantiate(instanceName, instanceEnvironment, logMessage,
                       "fmi3InstantiateScheduledExecution", "not supported (Co-Simulation only)");
    return NULL;
}

fmi3Instance fmi3InstantiateCoSimulation(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
    fmi3Boolean earlyReturnAllowed, const fmi3ValueReference requiredIntermediateVariables[],
    size_t nRequiredIntermediateVariables, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3IntermediateUpdateCallback intermediateUpdate) {
    (void)resourcePath, (void)visible, (void)earlyReturnAllowed;
    (void)requiredIntermediateVariables, (void)intermediateUpdate;
    const char *why = NULL;
    if (!instantiationToken || strcmp(instantiationToken, LQR_TOKEN) != 0)
        why = "instantiationToken differs from the modelDescription's";
    else if (!instanceName || !*instanceName) why = "instanceName is empty";
    else if (eventModeUsed) why = "eventModeUsed = true, but hasEventMode=\"false\"";
    else if (nRequiredIntermediateVariables > 0)
        why = "requiredIntermediateVariables given, but providesIntermediateUpdate=\"false\"";
    if (why) {
        refuse_instantiate(instanceName, instanceEnvironment, logMessage,
                           "fmi3InstantiateCoSimulation", why);
        return NULL;
    }
    inst3 *c = calloc(1, sizeof *c);
    if (!c) return NULL;
    c->env = instanceEnvironment;
    c->log = logMessage;
    c->m = lqr_new(1, instanceName, log_fmi3, c, loggingOn);
    if (!c->m) {
        free(c);
        return NULL;
    }
    return c;
}

void fmi3FreeInstance(fmi3Instance instance) {
    if (!instance) return;
    lqr_free(M(instance));
    free(instance);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    (void)toleranceDefined, (void)tolerance, (void)stopTimeDefined, (void)stopTime;
    CHECK(instance);
    lqr_model *m = M(instance);
    if (m->state != ST_INSTANTIATED) return ST(lqr_enter_init(m, "fmi3EnterInitializationMode"));
    if (lqr_setup(m, "fmi3EnterInitializationMode", startTime)) return fmi3Error;
    return ST(lqr_enter_init(m, "fmi3EnterInitializationMode"));
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    CHECK(instance);
    return ST(lqr_exit_init(M(instance), "fmi3ExitInitializationMode"));
}

fmi3Status fmi3Terminate(fmi3Instance instance) {
    CHECK(instance);
    return ST(lqr_terminate(M(instance), "fmi3Terminate"));
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    CHECK(instance);
    lqr_reset(M(instance));
    return fmi3OK;
}

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Float64 values[], size_t nValues) {
    CHECK(instance);
    if (nValues != nValueReferences)
        return ST(lqr_fail(M(instance), "fmi3GetFloat64: nValues %zu differs from nValueReferences "
                                        "%zu (every variable is a scalar)", nValues, nValueReferences));
    return ST(lqr_get_real(M(instance), "fmi3GetFloat64", valueReferences, nValueReferences, values));
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Float64 values[], size_t nValues) {
    CHECK(instance);
    if (nValues != nValueReferences)
        return ST(lqr_fail(M(instance), "fmi3SetFloat64: nValues %zu differs from nValueReferences "
                                        "%zu (every variable is a scalar)", nValues, nValueReferences));
    return ST(lqr_set_real(M(instance), "fmi3SetFloat64", valueReferences, nValueReferences, values));
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    (void)noSetFMUStatePriorToCurrentPoint;
    CHECK(instance);
    lqr_model *m = M(instance);
    int bad = lqr_do_step(m, "fmi3DoStep", currentCommunicationPoint, communicationStepSize);
    if (eventHandlingNeeded) *eventHandlingNeeded = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (earlyReturn) *earlyReturn = fmi3False;
    if (lastSuccessfulTime) *lastSuccessfulTime = m->time;
    return ST(bad);
}

#include "lqr_fmi3_stubs.inc"
