/* FMI 3.0 functions this FMU refuses (generated once from fmi3FunctionTypes.h; included by
 * lqr_fmi3.c): wrong-type getters/setters and calls outside its capabilities answer fmi3Error
 * with a logged message naming the call. */

fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    
    CHECK(instance);
    return ST(lqr_unsupported(M(instance), "fmi3EnterEventMode", "hasEventMode=\"false\""));
}

fmi3Status fmi3GetFloat32(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Float32 values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues;
    CHECK(instance);
    return ST(lqr_wrong_type(M(instance), "fmi3GetFloat32", valueReferences, nValueReferences, T_OTHER, 0));
}

fmi3Status fmi3GetInt8(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Int8 values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues;
    CHECK(instance);
    return ST(lqr_wrong_type(M(instance), "fmi3GetInt8", valueReferences, nValueReferences, T_OTHER, 0));
}

fmi3Status fmi3GetUInt8(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3UInt8 values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues;
    CHECK(instance);
    return ST(lqr_wrong_type(M(instance), "fmi3GetUInt8", valueReferences, nValueReferences, T_OTHER, 0));
}

fmi3Status fmi3GetInt16(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Int16 values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues;
    CHECK(instance);
    return ST(lqr_wrong_type(M(instance), "fmi3GetInt16", valueReferences, nValueReferences, T_OTHER, 0));
}

fmi3Status fmi3GetUInt16(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3UInt16 values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues;
    CHECK(instance);
    return ST(lqr_wrong_type(M(instance), "fmi3GetUInt16", valueReferences, nValueReferences, T_OTHER, 0));
}

fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Int32 values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues;
    CHECK(instance);
    return ST(lqr_wrong_type(M(instance), "fmi3GetInt32", valueReferences, nValueReferences, T_INTEGER, 0));
}

fmi3Status fmi3GetUInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3UInt32 values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues;
    CHECK(instance);
    return ST(lqr_wrong_type(M(instance), "fmi3GetUInt32", valueReferences, nValueReferences, T_OTHER, 0));
}

fmi3Status fmi3GetInt64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Int64 values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues;
    CHECK(instance);
    return ST(lqr_wrong_type(M(instance), "fmi3GetInt64", valueReferences, nValueReferences, T_OTHER, 0));
}

fmi3Status fmi3GetUInt64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3UInt64 values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues;
    CHECK(instance);
    return ST(lqr_wrong_type(M(instance), "fmi3GetUInt64", valueReferences, nValueReferences, T_OTHER, 0));
}

fmi3Status fmi3GetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Boolean values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues;
    CHECK(instance);
    return ST(lqr_wrong_type(M(instance), "fmi3GetBoolean", valueReferences, nValueReferences, T_BOOLEAN, 0));
}

fmi3Status fmi3GetString(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3String values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues;
    CHECK(instance);
    return ST(lqr_wrong_type(M(instance), "fmi3GetString", valueReferences, nValueReferences, T_STRING, 0));
}

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, size_t valueSizes[], fmi3Binary values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)valueSizes; (void)values; (void)nValues;
    CHECK(instance);
    return ST(lqr_wrong_type(M(instance), "fmi3GetBinary", valueReferences, nValueReferences, T_BINARY, 0));
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Clock values[]) {
    (void)valueReferences; (void)nValueReferences; (void)values;
    CHECK(instance);
    return ST(lqr_wrong_type(M(instance), "fmi3GetClock", valueReferences, nValueReferences, T_CLOCK, 0));
}

fmi3Status fmi3SetFloat32(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Float32 values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues;
    CHECK(instance);
    return ST(lqr_wrong_type(M(instance), "fmi3SetFloat32", valueReferences, nValueReferences, T_OTHER, 1));
}

fmi3Status fmi3SetInt8(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Int8 values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues;
    CHECK(instance);
    return ST(lqr_wrong_type(M(instance), "fmi3SetInt8", valueReferences, nValueReferences, T_OTHER, 1));
}

fmi3Status fmi3SetUInt8(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3UInt8 values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues;
    CHECK(instance);
    return ST(lqr_wrong_type(M(instance), "fmi3SetUInt8", valueReferences, nValueReferences, T_OTHER, 1));
}

fmi3Status fmi3SetInt16(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Int16 values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues;
    CHECK(instance);
    return ST(lqr_wrong_type(M(instance), "fmi3SetInt16", valueReferences, nValueReferences, T_OTHER, 1));
}

fmi3Status fmi3SetUInt16(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3UInt16 values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues;
    CHECK(instance);
    return ST(lqr_wrong_type(M(instance), "fmi3SetUInt16", valueReferences, nValueReferences, T_OTHER, 1));
}

fmi3Status fmi3SetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Int32 values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues;
    CHECK(instance);
    return ST(lqr_wrong_type(M(instance), "fmi3SetInt32", valueReferences, nValueReferences, T_INTEGER, 1));
}

fmi3Status fmi3SetUInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3UInt32 values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues;
    CHECK(instance);
    return ST(lqr_wrong_type(M(instance), "fmi3SetUInt32", valueReferences, nValueReferences, T_OTHER, 1));
}

fmi3Status fmi3SetInt64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Int64 values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues;
    CHECK(instance);
    return ST(lqr_wrong_type(M(instance), "fmi3SetInt64", valueReferences, nValueReferences, T_OTHER, 1));
}

fmi3Status fmi3SetUInt64(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3UInt64 values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues;
    CHECK(instance);
    return ST(lqr_wrong_type(M(instance), "fmi3SetUInt64", valueReferences, nValueReferences, T_OTHER, 1));
}

fmi3Status fmi3SetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Boolean values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues;
    CHECK(instance);
    return ST(lqr_wrong_type(M(instance), "fmi3SetBoolean", valueReferences, nValueReferences, T_BOOLEAN, 1));
}

fmi3Status fmi3SetString(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3String values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)values; (void)nValues;
    CHECK(instance);
    return ST(lqr_wrong_type(M(instance), "fmi3SetString", valueReferences, nValueReferences, T_STRING, 1));
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const size_t valueSizes[], const fmi3Binary values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)valueSizes; (void)values; (void)nValues;
    CHECK(instance);
    return ST(lqr_wrong_type(M(instance), "fmi3SetBinary", valueReferences, nValueReferences, T_BINARY, 1));
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Clock values[]) {
    (void)valueReferences; (void)nValueReferences; (void)values;
    CHECK(instance);
    return ST(lqr_wrong_type(M(instance), "fmi3SetClock", valueReferences, nValueReferences, T_CLOCK, 1));
}

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference valueReference, size_t* nDependencies) {
    (void)valueReference; (void)nDependencies;
    CHECK(instance);
    return ST(lqr_unsupported(M(instance), "fmi3GetNumberOfVariableDependencies", "not a capability of this FMU"));
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent, size_t elementIndicesOfDependent[], fmi3ValueReference independents[], size_t elementIndicesOfIndependents[], fmi3DependencyKind dependencyKinds[], size_t nDependencies) {
    (void)dependent; (void)elementIndicesOfDependent; (void)independents; (void)elementIndicesOfIndependents; (void)dependencyKinds; (void)nDependencies;
    CHECK(instance);
    return ST(lqr_unsupported(M(instance), "fmi3GetVariableDependencies", "not a capability of this FMU"));
}

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState* FMUState) {
    (void)FMUState;
    CHECK(instance);
    return ST(lqr_unsupported(M(instance), "fmi3GetFMUState", "canGetAndSetFMUState=\"false\""));
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    (void)FMUState;
    CHECK(instance);
    return ST(lqr_unsupported(M(instance), "fmi3SetFMUState", "canGetAndSetFMUState=\"false\""));
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState* FMUState) {
    (void)FMUState;
    CHECK(instance);
    return ST(lqr_unsupported(M(instance), "fmi3FreeFMUState", "canGetAndSetFMUState=\"false\""));
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t* size) {
    (void)FMUState; (void)size;
    CHECK(instance);
    return ST(lqr_unsupported(M(instance), "fmi3SerializedFMUStateSize", "canSerializeFMUState=\"false\""));
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[], size_t size) {
    (void)FMUState; (void)serializedState; (void)size;
    CHECK(instance);
    return ST(lqr_unsupported(M(instance), "fmi3SerializeFMUState", "canSerializeFMUState=\"false\""));
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size, fmi3FMUState* FMUState) {
    (void)serializedState; (void)size; (void)FMUState;
    CHECK(instance);
    return ST(lqr_unsupported(M(instance), "fmi3DeserializeFMUState", "canSerializeFMUState=\"false\""));
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns, const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[], size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed; (void)sensitivity; (void)nSensitivity;
    CHECK(instance);
    return ST(lqr_unsupported(M(instance), "fmi3GetDirectionalDerivative", "providesDirectionalDerivatives=\"false\""));
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns, const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[], size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed; (void)sensitivity; (void)nSensitivity;
    CHECK(instance);
    return ST(lqr_unsupported(M(instance), "fmi3GetAdjointDerivative", "providesAdjointDerivatives=\"false\""));
}

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) {
    
    CHECK(instance);
    return ST(lqr_unsupported(M(instance), "fmi3EnterConfigurationMode", "not a capability of this FMU"));
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) {
    
    CHECK(instance);
    return ST(lqr_unsupported(M(instance), "fmi3ExitConfigurationMode", "not a capability of this FMU"));
}

fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[]) {
    (void)valueReferences; (void)nValueReferences; (void)intervals; (void)qualifiers;
    CHECK(instance);
    return ST(lqr_unsupported(M(instance), "fmi3GetIntervalDecimal", "not a capability of this FMU"));
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[], fmi3IntervalQualifier qualifiers[]) {
    (void)valueReferences; (void)nValueReferences; (void)counters; (void)resolutions; (void)qualifiers;
    CHECK(instance);
    return ST(lqr_unsupported(M(instance), "fmi3GetIntervalFraction", "not a capability of this FMU"));
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3Float64 shifts[]) {
    (void)valueReferences; (void)nValueReferences; (void)shifts;
    CHECK(instance);
    return ST(lqr_unsupported(M(instance), "fmi3GetShiftDecimal", "not a capability of this FMU"));
}

fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[]) {
    (void)valueReferences; (void)nValueReferences; (void)counters; (void)resolutions;
    CHECK(instance);
    return ST(lqr_unsupported(M(instance), "fmi3GetShiftFraction", "not a capability of this FMU"));
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Float64 intervals[]) {
    (void)valueReferences; (void)nValueReferences; (void)intervals;
    CHECK(instance);
    return ST(lqr_unsupported(M(instance), "fmi3SetIntervalDecimal", "not a capability of this FMU"));
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)valueReferences; (void)nValueReferences; (void)counters; (void)resolutions;
    CHECK(instance);
    return ST(lqr_unsupported(M(instance), "fmi3SetIntervalFraction", "not a capability of this FMU"));
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Float64 shifts[]) {
    (void)valueReferences; (void)nValueReferences; (void)shifts;
    CHECK(instance);
    return ST(lqr_unsupported(M(instance), "fmi3SetShiftDecimal", "not a capability of this FMU"));
}

fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)valueReferences; (void)nValueReferences; (void)counters; (void)resolutions;
    CHECK(instance);
    return ST(lqr_unsupported(M(instance), "fmi3SetShiftFraction", "not a capability of this FMU"));
}

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) {
    
    CHECK(instance);
    return ST(lqr_unsupported(M(instance), "fmi3EvaluateDiscreteStates", "not a capability of this FMU"));
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean* discreteStatesNeedUpdate, fmi3Boolean* terminateSimulation, fmi3Boolean* nominalsOfContinuousStatesChanged, fmi3Boolean* valuesOfContinuousStatesChanged, fmi3Boolean* nextEventTimeDefined, fmi3Float64* nextEventTime) {
    (void)discreteStatesNeedUpdate; (void)terminateSimulation; (void)nominalsOfContinuousStatesChanged; (void)valuesOfContinuousStatesChanged; (void)nextEventTimeDefined; (void)nextEventTime;
    CHECK(instance);
    return ST(lqr_unsupported(M(instance), "fmi3UpdateDiscreteStates", "not a capability of this FMU"));
}

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    
    CHECK(instance);
    return ST(lqr_unsupported(M(instance), "fmi3EnterContinuousTimeMode", "not a capability of this FMU"));
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint, fmi3Boolean* enterEventMode, fmi3Boolean* terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint; (void)enterEventMode; (void)terminateSimulation;
    CHECK(instance);
    return ST(lqr_unsupported(M(instance), "fmi3CompletedIntegratorStep", "not a capability of this FMU"));
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    (void)time;
    CHECK(instance);
    return ST(lqr_unsupported(M(instance), "fmi3SetTime", "not a capability of this FMU"));
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[], size_t nContinuousStates) {
    (void)continuousStates; (void)nContinuousStates;
    CHECK(instance);
    return ST(lqr_unsupported(M(instance), "fmi3SetContinuousStates", "not a capability of this FMU"));
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[], size_t nContinuousStates) {
    (void)derivatives; (void)nContinuousStates;
    CHECK(instance);
    return ST(lqr_unsupported(M(instance), "fmi3GetContinuousStateDerivatives", "not a capability of this FMU"));
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[], size_t nEventIndicators) {
    (void)eventIndicators; (void)nEventIndicators;
    CHECK(instance);
    return ST(lqr_unsupported(M(instance), "fmi3GetEventIndicators", "not a capability of this FMU"));
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[], size_t nContinuousStates) {
    (void)continuousStates; (void)nContinuousStates;
    CHECK(instance);
    return ST(lqr_unsupported(M(instance), "fmi3GetContinuousStates", "not a capability of this FMU"));
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[], size_t nContinuousStates) {
    (void)nominals; (void)nContinuousStates;
    CHECK(instance);
    return ST(lqr_unsupported(M(instance), "fmi3GetNominalsOfContinuousStates", "not a capability of this FMU"));
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t* nEventIndicators) {
    (void)nEventIndicators;
    CHECK(instance);
    return ST(lqr_unsupported(M(instance), "fmi3GetNumberOfEventIndicators", "not a capability of this FMU"));
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t* nContinuousStates) {
    (void)nContinuousStates;
    CHECK(instance);
    return ST(lqr_unsupported(M(instance), "fmi3GetNumberOfContinuousStates", "not a capability of this FMU"));
}

fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    
    CHECK(instance);
    return ST(lqr_unsupported(M(instance), "fmi3EnterStepMode", "hasEventMode=\"false\""));
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, const fmi3Int32 orders[], fmi3Float64 values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)orders; (void)values; (void)nValues;
    CHECK(instance);
    return ST(lqr_unsupported(M(instance), "fmi3GetOutputDerivatives", "maxOutputDerivativeOrder=\"0\""));
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference, fmi3Float64 activationTime) {
    (void)clockReference; (void)activationTime;
    CHECK(instance);
    return ST(lqr_unsupported(M(instance), "fmi3ActivateModelPartition", "not a capability of this FMU"));
}
