/* fmu_fmi3.c - the FMI 3.0 co-simulation interface of either FMU, mapped onto its FMI 2.0 functions (same model code, same binary). */
/*
 * A thin adapter: each fmi3* call of a co-simulation instance becomes the fmi2* call of the
 * same wrapper (fmu_controller.c or fmu_plant.c, with fmu_common.c), compiled into the same
 * shared library. What FMI 3.0 changes is handled here:
 * - no memory callbacks: the adapter and the FMI 2.0 instance are allocated with calloc and
 *   freed with free (the FMI 3.0 way);
 * - the logger takes a formatted message: the FMI 2.0 printf-like messages are formatted
 *   with vsnprintf into the adapter's buffer (formatting only, no I/O);
 * - value references are unique over all types: Float64 keep the FMI 2.0 Real references
 *   0..FLEXBEAM_FMU_REALS-1, Int32 are FLEXBEAM_FMU_REALS + the Integer reference, and the
 *   independent variable `time` is FLEXBEAM_FMU_VR3_TIME;
 * - no event mode, no early return, no intermediate update, no clocks: refused or not
 *   offered (modelDescription.xml says so).
 */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>

#include "fmi2Functions.h"
#include "fmi3Functions.h"
#include "flexbeam_fmu_model.h"

/** The FMI 3.0 value reference of the independent variable `time`. */
#define FLEXBEAM_FMU_VR3_TIME (FLEXBEAM_FMU_REALS + FLEXBEAM_FMU_INTEGERS)

typedef struct {
    fmi2Component inner;                /* the FMI 2.0 instance */
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback log;
    char message[1024];                 /* the last message, formatted */
} fmu3_adapter;

static void log2to3(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                    fmi2String category, fmi2String format, ...)
{
    fmu3_adapter *a = (fmu3_adapter *)env;
    va_list args;
    (void)name;
    if (!a || !a->log) {
        return;
    }
    va_start(args, format);
    vsnprintf(a->message, sizeof a->message, format, args);
    va_end(args);
    a->log(a->env, (fmi3Status)(status == fmi2Pending ? fmi2Error : status), category,
           a->message);
}

static void *calloc2(size_t n, size_t size)
{
    return calloc(n, size);
}

static fmi3Status to3(fmi2Status s)
{
    return s == fmi2Pending ? fmi3Error : (fmi3Status)s;
}

static fmi3Status refuse(fmi3Instance instance, const char *what)
{
    fmu3_adapter *a = (fmu3_adapter *)instance;
    if (a && a->log) {
        snprintf(a->message, sizeof a->message, "%s: not supported by this FMU (see its "
                 "modelDescription.xml)", what);
        a->log(a->env, fmi3Error, "logStatusError", a->message);
    }
    return fmi3Error;
}

#define INNER(instance) (((fmu3_adapter *)(instance))->inner)

const char *fmi3GetVersion(void)
{
    return fmi3Version;
}

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[])
{
    if (!instance) {
        return fmi3Error;
    }
    return to3(fmi2SetDebugLogging(INNER(instance), loggingOn ? fmi2True : fmi2False,
                                   nCategories, categories));
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible,
                                         fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
                                         fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate)
{
    fmu3_adapter *a;
    fmi2CallbackFunctions cb;
    (void)earlyReturnAllowed;            /* never used: fmi3DoStep does not return early */
    (void)requiredIntermediateVariables;
    (void)intermediateUpdate;
    a = (fmu3_adapter *)calloc(1, sizeof *a);
    if (!a) {
        return NULL;
    }
    a->env = instanceEnvironment;
    a->log = logMessage;
    if (eventModeUsed || nRequiredIntermediateVariables > 0) {
        refuse(a, eventModeUsed ? "fmi3InstantiateCoSimulation: eventModeUsed (hasEventMode is "
               "false)" : "fmi3InstantiateCoSimulation: requiredIntermediateVariables "
               "(providesIntermediateUpdate is false)");
        free(a);
        return NULL;
    }
    cb.logger = log2to3;
    cb.allocateMemory = calloc2;
    cb.freeMemory = free;
    cb.stepFinished = NULL;
    cb.componentEnvironment = a;
    a->inner = fmi2Instantiate(instanceName, fmi2CoSimulation, instantiationToken,
                               resourcePath, &cb, visible ? fmi2True : fmi2False,
                               loggingOn ? fmi2True : fmi2False);
    if (!a->inner) {
        free(a);
        return NULL;
    }
    return a;
}

static fmi3Instance co_simulation_only(fmi3InstanceEnvironment env, fmi3LogMessageCallback log,
                                       const char *message)
{
    if (log) {
        log(env, fmi3Error, "logStatusError", message);
    }
    return NULL;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName,
                                          fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible,
                                          fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage)
{
    (void)instanceName;
    (void)instantiationToken;
    (void)resourcePath;
    (void)visible;
    (void)loggingOn;
    return co_simulation_only(instanceEnvironment, logMessage, "fmi3InstantiateModelExchange: "
                              "this FMU is for co-simulation only");
}

void fmi3FreeInstance(fmi3Instance instance)
{
    if (instance) {
        fmi2FreeInstance(INNER(instance));
        free(instance);
    }
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime)
{
    fmi2Status s;
    if (!instance) {
        return fmi3Error;
    }
    s = fmi2SetupExperiment(INNER(instance), toleranceDefined ? fmi2True : fmi2False,
                            tolerance, startTime, stopTimeDefined ? fmi2True : fmi2False,
                            stopTime);
    if (s != fmi2OK) {
        return to3(s);
    }
    return to3(fmi2EnterInitializationMode(INNER(instance)));
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance)
{
    return instance ? to3(fmi2ExitInitializationMode(INNER(instance))) : fmi3Error;
}

fmi3Status fmi3Terminate(fmi3Instance instance)
{
    return instance ? to3(fmi2Terminate(INNER(instance))) : fmi3Error;
}

fmi3Status fmi3Reset(fmi3Instance instance)
{
    return instance ? to3(fmi2Reset(INNER(instance))) : fmi3Error;
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime)
{
    fmi2Status s;
    fmi2Real t = currentCommunicationPoint;
    if (!instance) {
        return fmi3Error;
    }
    s = fmi2DoStep(INNER(instance), currentCommunicationPoint, communicationStepSize,
                   noSetFMUStatePriorToCurrentPoint ? fmi2True : fmi2False);
    fmi2GetRealStatus(INNER(instance), fmi2LastSuccessfulTime, &t);
    if (eventHandlingNeeded) {
        *eventHandlingNeeded = fmi3False;
    }
    if (terminateSimulation) {
        *terminateSimulation = fmi3False;
    }
    if (earlyReturn) {
        *earlyReturn = fmi3False;
    }
    if (lastSuccessfulTime) {
        *lastSuccessfulTime = t;
    }
    return to3(s);
}

/* Check that every reference is in [first, first + count) (or `time`, when allowed). */
static int refs_in(const fmi3ValueReference vr[], size_t n, unsigned first, unsigned count,
                   int time_ok)
{
    size_t i;
    for (i = 0; i < n; ++i) {
        if (!((vr[i] >= first && vr[i] < first + count)
              || (time_ok && vr[i] == FLEXBEAM_FMU_VR3_TIME))) {
            return 0;
        }
    }
    return 1;
}

static fmi3Status bad_refs(fmi3Instance instance, const char *function, const char *kind)
{
    fmu3_adapter *a = (fmu3_adapter *)instance;
    if (a && a->log) {
        snprintf(a->message, sizeof a->message, "%s: a value reference is not a %s variable of "
                 "this FMU", function, kind);
        a->log(a->env, fmi3Error, "logStatusError", a->message);
    }
    return fmi3Error;
}

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Float64 values[], size_t nValues)
{
    size_t i;
    if (!instance || nValues != nValueReferences) {
        return fmi3Error;
    }
    if (!refs_in(valueReferences, nValueReferences, 0, FLEXBEAM_FMU_REALS, 1)) {
        return bad_refs(instance, "fmi3GetFloat64", "Float64");
    }
    for (i = 0; i < nValueReferences; ++i) {
        fmi2Status s;
        if (valueReferences[i] == FLEXBEAM_FMU_VR3_TIME) {
            s = fmi2GetRealStatus(INNER(instance), fmi2LastSuccessfulTime, &values[i]);
        } else {
            s = fmi2GetReal(INNER(instance), &valueReferences[i], 1, &values[i]);
        }
        if (s != fmi2OK) {
            return to3(s);
        }
    }
    return fmi3OK;
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Float64 values[], size_t nValues)
{
    if (!instance || nValues != nValueReferences) {
        return fmi3Error;
    }
    if (!refs_in(valueReferences, nValueReferences, 0, FLEXBEAM_FMU_REALS, 0)) {
        return bad_refs(instance, "fmi3SetFloat64", "settable Float64");
    }
    return to3(fmi2SetReal(INNER(instance), valueReferences, nValueReferences, values));
}

fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3Int32 values[], size_t nValues)
{
    size_t i;
    if (!instance || nValues != nValueReferences) {
        return fmi3Error;
    }
    if (!refs_in(valueReferences, nValueReferences, FLEXBEAM_FMU_REALS, FLEXBEAM_FMU_INTEGERS,
                 0)) {
        return bad_refs(instance, "fmi3GetInt32", "Int32");
    }
    for (i = 0; i < nValueReferences; ++i) {
        fmi2ValueReference vr = valueReferences[i] - FLEXBEAM_FMU_REALS;
        fmi2Integer v = 0;
        fmi2Status s = fmi2GetInteger(INNER(instance), &vr, 1, &v);
        if (s != fmi2OK) {
            return to3(s);
        }
        values[i] = v;
    }
    return fmi3OK;
}

fmi3Status fmi3SetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, const fmi3Int32 values[], size_t nValues)
{
    (void)valueReferences;
    (void)values;
    (void)nValues;
    return nValueReferences == 0 ? fmi3OK
        : refuse(instance, "fmi3SetInt32 (the Int32 variables are outputs)");
}

/* ------------------------------------------------- what this FMU does not offer */
#define NO_GET(function, type)                                                             \
    fmi3Status function(fmi3Instance instance, const fmi3ValueReference valueReferences[], \
                        size_t nValueReferences, type values[], size_t nValues)            \
    {                                                                                      \
        (void)valueReferences;                                                             \
        (void)values;                                                                      \
        (void)nValues;                                                                     \
        return nValueReferences == 0 ? fmi3OK : refuse(instance, #function " (no "         \
                                                       #type " variables)");               \
    }
#define NO_SET(function, type) NO_GET(function, const type)

NO_GET(fmi3GetFloat32, fmi3Float32)
NO_GET(fmi3GetInt8, fmi3Int8)
NO_GET(fmi3GetUInt8, fmi3UInt8)
NO_GET(fmi3GetInt16, fmi3Int16)
NO_GET(fmi3GetUInt16, fmi3UInt16)
NO_GET(fmi3GetUInt32, fmi3UInt32)
NO_GET(fmi3GetInt64, fmi3Int64)
NO_GET(fmi3GetUInt64, fmi3UInt64)
NO_GET(fmi3GetBoolean, fmi3Boolean)
NO_GET(fmi3GetString, fmi3String)
NO_SET(fmi3SetFloat32, fmi3Float32)
NO_SET(fmi3SetInt8, fmi3Int8)
NO_SET(fmi3SetUInt8, fmi3UInt8)
NO_SET(fmi3SetInt16, fmi3Int16)
NO_SET(fmi3SetUInt16, fmi3UInt16)
NO_SET(fmi3SetUInt32, fmi3UInt32)
NO_SET(fmi3SetInt64, fmi3Int64)
NO_SET(fmi3SetUInt64, fmi3UInt64)
NO_SET(fmi3SetBoolean, fmi3Boolean)
NO_SET(fmi3SetString, fmi3String)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, size_t valueSizes[], fmi3Binary values[],
                         size_t nValues)
{
    (void)valueReferences;
    (void)valueSizes;
    (void)values;
    (void)nValues;
    return nValueReferences == 0 ? fmi3OK : refuse(instance, "fmi3GetBinary (no Binary)");
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, const size_t valueSizes[],
                         const fmi3Binary values[], size_t nValues)
{
    (void)valueReferences;
    (void)valueSizes;
    (void)values;
    (void)nValues;
    return nValueReferences == 0 ? fmi3OK : refuse(instance, "fmi3SetBinary (no Binary)");
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3Clock values[])
{
    (void)valueReferences;
    (void)values;
    return nValueReferences == 0 ? fmi3OK : refuse(instance, "fmi3GetClock (no clocks)");
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, const fmi3Clock values[])
{
    (void)valueReferences;
    (void)values;
    return nValueReferences == 0 ? fmi3OK : refuse(instance, "fmi3SetClock (no clocks)");
}

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance,
                                               fmi3ValueReference valueReference,
                                               size_t *nDependencies)
{
    (void)valueReference;
    (void)nDependencies;
    return refuse(instance, "fmi3GetNumberOfVariableDependencies (see ModelStructure)");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[],
                                       fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[],
                                       fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies)
{
    (void)dependent;
    (void)elementIndicesOfDependent;
    (void)independents;
    (void)elementIndicesOfIndependents;
    (void)dependencyKinds;
    (void)nDependencies;
    return refuse(instance, "fmi3GetVariableDependencies (see ModelStructure)");
}

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    (void)FMUState;
    return refuse(instance, "fmi3GetFMUState");
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState)
{
    (void)FMUState;
    return refuse(instance, "fmi3SetFMUState");
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    (void)FMUState;
    return refuse(instance, "fmi3FreeFMUState");
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState,
                                      size_t *size)
{
    (void)FMUState;
    (void)size;
    return refuse(instance, "fmi3SerializedFMUStateSize");
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState,
                                 fmi3Byte serializedState[], size_t size)
{
    (void)FMUState;
    (void)serializedState;
    (void)size;
    return refuse(instance, "fmi3SerializeFMUState");
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[],
                                   size_t size, fmi3FMUState *FMUState)
{
    (void)serializedState;
    (void)size;
    (void)FMUState;
    return refuse(instance, "fmi3DeserializeFMUState");
}

#define NO_DERIVATIVE(function)                                                              \
    fmi3Status function(fmi3Instance instance, const fmi3ValueReference unknowns[],          \
                        size_t nUnknowns, const fmi3ValueReference knowns[], size_t nKnowns, \
                        const fmi3Float64 seed[], size_t nSeed, fmi3Float64 sensitivity[],   \
                        size_t nSensitivity)                                                 \
    {                                                                                        \
        (void)unknowns;                                                                      \
        (void)nUnknowns;                                                                     \
        (void)knowns;                                                                        \
        (void)nKnowns;                                                                       \
        (void)seed;                                                                          \
        (void)nSeed;                                                                         \
        (void)sensitivity;                                                                   \
        (void)nSensitivity;                                                                  \
        return refuse(instance, #function);                                                  \
    }

NO_DERIVATIVE(fmi3GetDirectionalDerivative)
NO_DERIVATIVE(fmi3GetAdjointDerivative)

#define NO_MODE(function)                   \
    fmi3Status function(fmi3Instance instance) \
    {                                       \
        return refuse(instance, #function); \
    }

NO_MODE(fmi3EnterConfigurationMode)
NO_MODE(fmi3ExitConfigurationMode)
NO_MODE(fmi3EnterEventMode)
NO_MODE(fmi3EvaluateDiscreteStates)
NO_MODE(fmi3EnterStepMode)

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation,
                                    fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged,
                                    fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime)
{
    (void)discreteStatesNeedUpdate;
    (void)terminateSimulation;
    (void)nominalsOfContinuousStatesChanged;
    (void)valuesOfContinuousStatesChanged;
    (void)nextEventTimeDefined;
    (void)nextEventTime;
    return refuse(instance, "fmi3UpdateDiscreteStates (no event mode)");
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance,
                                    const fmi3ValueReference valueReferences[],
                                    size_t nValueReferences, const fmi3Int32 orders[],
                                    fmi3Float64 values[], size_t nValues)
{
    (void)valueReferences;
    (void)nValueReferences;
    (void)orders;
    (void)values;
    (void)nValues;
    return refuse(instance, "fmi3GetOutputDerivatives (maxOutputDerivativeOrder is 0)");
}

/* Below: the clocks' intervals and shifts (the FMU has no clocks), Model Exchange and
 * Scheduled Execution (co-simulation only): refused, their parameters unused. */
#if defined(__GNUC__)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wunused-parameter"
#endif
#define NO_CLOCK(function, ...)                                                           \
    fmi3Status function(fmi3Instance instance, const fmi3ValueReference valueReferences[], \
                        size_t nValueReferences, __VA_ARGS__)                              \
    {                                                                                      \
        return refuse(instance, #function " (no clocks)");                                 \
    }

NO_CLOCK(fmi3GetIntervalDecimal, fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[])
NO_CLOCK(fmi3GetIntervalFraction, fmi3UInt64 counters[], fmi3UInt64 resolutions[],
         fmi3IntervalQualifier qualifiers[])
NO_CLOCK(fmi3GetShiftDecimal, fmi3Float64 shifts[])
NO_CLOCK(fmi3GetShiftFraction, fmi3UInt64 counters[], fmi3UInt64 resolutions[])
NO_CLOCK(fmi3SetIntervalDecimal, const fmi3Float64 intervals[])
NO_CLOCK(fmi3SetIntervalFraction, const fmi3UInt64 counters[], const fmi3UInt64 resolutions[])
NO_CLOCK(fmi3SetShiftDecimal, const fmi3Float64 shifts[])
NO_CLOCK(fmi3SetShiftFraction, const fmi3UInt64 counters[], const fmi3UInt64 resolutions[])

/* Model Exchange and Scheduled Execution: not offered (FMPy binds every FMI 3.0 function). */
#define NO_ARRAY(function, type, values, count)                              \
    fmi3Status function(fmi3Instance instance, type values[], size_t count) \
    {                                                                       \
        return refuse(instance, #function " (co-simulation only)");         \
    }

NO_MODE(fmi3EnterContinuousTimeMode)
NO_ARRAY(fmi3SetContinuousStates, const fmi3Float64, continuousStates, nContinuousStates)
NO_ARRAY(fmi3GetContinuousStateDerivatives, fmi3Float64, derivatives, nContinuousStates)
NO_ARRAY(fmi3GetEventIndicators, fmi3Float64, eventIndicators, nEventIndicators)
NO_ARRAY(fmi3GetContinuousStates, fmi3Float64, continuousStates, nContinuousStates)
NO_ARRAY(fmi3GetNominalsOfContinuousStates, fmi3Float64, nominals, nContinuousStates)

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance,
                                       fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode,
                                       fmi3Boolean *terminateSimulation)
{
    return refuse(instance, "fmi3CompletedIntegratorStep (co-simulation only)");
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time)
{
    return refuse(instance, "fmi3SetTime (co-simulation only)");
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators)
{
    return refuse(instance, "fmi3GetNumberOfEventIndicators (co-simulation only)");
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates)
{
    return refuse(instance, "fmi3GetNumberOfContinuousStates (co-simulation only)");
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName,
                                               fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible,
                                               fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage,
                                               fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption)
{
    return co_simulation_only(instanceEnvironment, logMessage,
                              "fmi3InstantiateScheduledExecution: this FMU is for co-simulation "
                              "only");
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime)
{
    return refuse(instance, "fmi3ActivateModelPartition (co-simulation only)");
}
#if defined(__GNUC__)
#pragma GCC diagnostic pop
#endif
