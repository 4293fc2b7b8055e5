/* The FMI 3.0 binary of a flexcosim FMU: a loader in front of pythonfmu3's own binary.
 *
 * As fmi2_loader.c, for FMI 3.0: libpython is made available first (loader_common.h), pythonfmu3's binary
 * <model>_pythonfmu.so is loaded, and every FMI 3.0 function is exported. Each instance is a struct of
 * this loader that keeps the host's instanceEnvironment and callbacks; pythonfmu3 gets callbacks of the
 * loader whose instanceEnvironment is that struct, so:
 *
 *  - every message reaches the logMessage, and the instanceEnvironment, of the instance it concerns;
 *  - the host's log categories are applied here (errors always pass): pythonfmu3 gets none, so that every
 *    message reaches the loader; its debug logging follows the host's loggingOn;
 *  - a call returns at least the status of the worst message logged during it, an error or fatal message
 *    giving fmi3Error (a bad parameter makes fmi3ExitInitializationMode return fmi3Error; pythonfmu3 would
 *    return fmi3OK).
 *
 * pythonfmu3 0.3.4 implements some functions by throwing a C++ exception through the C interface, which
 * aborts the host process (std::terminate): fmi3InstantiateScheduledExecution, the getters and setters of
 * Float32, Int8, UInt8, Int16, UInt16, UInt32, Binary and Clock, the variable dependencies, the adjoint
 * derivative, the clock intervals and shifts, fmi3EvaluateDiscreteStates and fmi3ActivateModelPartition.
 * The loader answers those itself: it logs that the FMU does not support the function and returns fmi3Error
 * (NULL for the instantiation). Every other function is forwarded.
 *
 * Define FC_STANDARD_HEADERS (with the FMI 3.0 headers on the include path) to compile against the
 * standard's own declarations, which checks every signature below.
 */
#include "loader_common.h"

#ifdef FC_STANDARD_HEADERS
#include "fmi3Functions.h"
#else
#include <stdbool.h>
#include <stdint.h>
typedef void *fmi3Instance;
typedef void *fmi3InstanceEnvironment;
typedef void *fmi3FMUState;
typedef uint32_t fmi3ValueReference;
typedef float fmi3Float32;
typedef double fmi3Float64;
typedef int8_t fmi3Int8;
typedef uint8_t fmi3UInt8;
typedef int16_t fmi3Int16;
typedef uint16_t fmi3UInt16;
typedef int32_t fmi3Int32;
typedef uint32_t fmi3UInt32;
typedef int64_t fmi3Int64;
typedef uint64_t fmi3UInt64;
typedef bool fmi3Boolean;
typedef char fmi3Char;
typedef const fmi3Char *fmi3String;
typedef uint8_t fmi3Byte;
typedef const fmi3Byte *fmi3Binary;
typedef bool fmi3Clock;
typedef enum { fmi3OK, fmi3Warning, fmi3Discard, fmi3Error, fmi3Fatal } fmi3Status;
typedef enum { fmi3Independent, fmi3Constant, fmi3Fixed, fmi3Tunable, fmi3Discrete, fmi3Dependent } fmi3DependencyKind;
typedef enum { fmi3IntervalNotYetKnown, fmi3IntervalUnchanged, fmi3IntervalChanged } fmi3IntervalQualifier;
typedef void (*fmi3LogMessageCallback)(fmi3InstanceEnvironment instanceEnvironment, fmi3Status status,
                                       fmi3String category, fmi3String message);
typedef void (*fmi3ClockUpdateCallback)(fmi3InstanceEnvironment instanceEnvironment);
typedef void (*fmi3IntermediateUpdateCallback)(fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3Float64 intermediateUpdateTime,
                                               fmi3Boolean intermediateVariableSetRequested,
                                               fmi3Boolean intermediateVariableGetAllowed,
                                               fmi3Boolean intermediateStepFinished, fmi3Boolean canReturnEarly,
                                               fmi3Boolean *earlyReturnRequested, fmi3Float64 *earlyReturnTime);
typedef void (*fmi3LockPreemptionCallback)(void);
typedef void (*fmi3UnlockPreemptionCallback)(void);
#endif

/* The getter and setter parameters of one type. */
#define FC_GETTER(T) (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, \
                      T values[], size_t nValues)
#define FC_SETTER(T) (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, \
                      const T values[], size_t nValues)
#define FC_VALUES (s->runtime, valueReferences, nValueReferences, values, nValues)

/* The instance-bound calls forwarded as they are: name, parameters, arguments for pythonfmu3's function. */
#define FC_FORWARDED(X)                                                                                              \
    X(fmi3EnterInitializationMode,                                                                                  \
      (fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance, fmi3Float64 startTime,          \
       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime),                                                          \
      (s->runtime, toleranceDefined, tolerance, startTime, stopTimeDefined, stopTime))                             \
    X(fmi3ExitInitializationMode, (fmi3Instance instance), (s->runtime))                                            \
    X(fmi3EnterEventMode, (fmi3Instance instance), (s->runtime))                                                    \
    X(fmi3Terminate, (fmi3Instance instance), (s->runtime))                                                         \
    X(fmi3Reset, (fmi3Instance instance), (s->runtime))                                                             \
    X(fmi3GetFloat64, FC_GETTER(fmi3Float64), FC_VALUES)                                                            \
    X(fmi3GetInt32, FC_GETTER(fmi3Int32), FC_VALUES)                                                                \
    X(fmi3GetInt64, FC_GETTER(fmi3Int64), FC_VALUES)                                                                \
    X(fmi3GetUInt64, FC_GETTER(fmi3UInt64), FC_VALUES)                                                              \
    X(fmi3GetBoolean, FC_GETTER(fmi3Boolean), FC_VALUES)                                                            \
    X(fmi3GetString, FC_GETTER(fmi3String), FC_VALUES)                                                              \
    X(fmi3SetFloat64, FC_SETTER(fmi3Float64), FC_VALUES)                                                            \
    X(fmi3SetInt32, FC_SETTER(fmi3Int32), FC_VALUES)                                                                \
    X(fmi3SetInt64, FC_SETTER(fmi3Int64), FC_VALUES)                                                                \
    X(fmi3SetUInt64, FC_SETTER(fmi3UInt64), FC_VALUES)                                                              \
    X(fmi3SetBoolean, FC_SETTER(fmi3Boolean), FC_VALUES)                                                            \
    X(fmi3SetString, FC_SETTER(fmi3String), FC_VALUES)                                                              \
    X(fmi3GetFMUState, (fmi3Instance instance, fmi3FMUState * FMUState), (s->runtime, FMUState))                    \
    X(fmi3SetFMUState, (fmi3Instance instance, fmi3FMUState FMUState), (s->runtime, FMUState))                      \
    X(fmi3FreeFMUState, (fmi3Instance instance, fmi3FMUState * FMUState), (s->runtime, FMUState))                   \
    X(fmi3SerializedFMUStateSize, (fmi3Instance instance, fmi3FMUState FMUState, size_t * size),                   \
      (s->runtime, FMUState, size))                                                                                 \
    X(fmi3SerializeFMUState, (fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[], size_t size), \
      (s->runtime, FMUState, serializedState, size))                                                                \
    X(fmi3GetDirectionalDerivative,                                                                                 \
      (fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,                               \
       const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,                  \
       fmi3Float64 sensitivity[], size_t nSensitivity),                                                             \
      (s->runtime, unknowns, nUnknowns, knowns, nKnowns, seed, nSeed, sensitivity, nSensitivity))                   \
    X(fmi3EnterConfigurationMode, (fmi3Instance instance), (s->runtime))                                            \
    X(fmi3ExitConfigurationMode, (fmi3Instance instance), (s->runtime))                                             \
    X(fmi3UpdateDiscreteStates,                                                                                     \
      (fmi3Instance instance, fmi3Boolean * discreteStatesNeedUpdate, fmi3Boolean * terminateSimulation,           \
       fmi3Boolean * nominalsOfContinuousStatesChanged, fmi3Boolean * valuesOfContinuousStatesChanged,             \
       fmi3Boolean * nextEventTimeDefined, fmi3Float64 * nextEventTime),                                            \
      (s->runtime, discreteStatesNeedUpdate, terminateSimulation, nominalsOfContinuousStatesChanged,                \
       valuesOfContinuousStatesChanged, nextEventTimeDefined, nextEventTime))                                       \
    X(fmi3EnterContinuousTimeMode, (fmi3Instance instance), (s->runtime))                                           \
    X(fmi3CompletedIntegratorStep,                                                                                  \
      (fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint, fmi3Boolean * enterEventMode,          \
       fmi3Boolean * terminateSimulation),                                                                          \
      (s->runtime, noSetFMUStatePriorToCurrentPoint, enterEventMode, terminateSimulation))                          \
    X(fmi3SetTime, (fmi3Instance instance, fmi3Float64 time), (s->runtime, time))                                   \
    X(fmi3SetContinuousStates, (fmi3Instance instance, const fmi3Float64 continuousStates[], size_t nContinuousStates), \
      (s->runtime, continuousStates, nContinuousStates))                                                            \
    X(fmi3GetContinuousStateDerivatives, (fmi3Instance instance, fmi3Float64 derivatives[], size_t nContinuousStates), \
      (s->runtime, derivatives, nContinuousStates))                                                                 \
    X(fmi3GetEventIndicators, (fmi3Instance instance, fmi3Float64 eventIndicators[], size_t nEventIndicators),    \
      (s->runtime, eventIndicators, nEventIndicators))                                                              \
    X(fmi3GetContinuousStates, (fmi3Instance instance, fmi3Float64 continuousStates[], size_t nContinuousStates), \
      (s->runtime, continuousStates, nContinuousStates))                                                            \
    X(fmi3GetNominalsOfContinuousStates, (fmi3Instance instance, fmi3Float64 nominals[], size_t nContinuousStates), \
      (s->runtime, nominals, nContinuousStates))                                                                    \
    X(fmi3GetNumberOfEventIndicators, (fmi3Instance instance, size_t * nEventIndicators),                          \
      (s->runtime, nEventIndicators))                                                                               \
    X(fmi3GetNumberOfContinuousStates, (fmi3Instance instance, size_t * nContinuousStates),                        \
      (s->runtime, nContinuousStates))                                                                              \
    X(fmi3EnterStepMode, (fmi3Instance instance), (s->runtime))                                                     \
    X(fmi3GetOutputDerivatives,                                                                                     \
      (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,                 \
       const fmi3Int32 orders[], fmi3Float64 values[], size_t nValues),                                             \
      (s->runtime, valueReferences, nValueReferences, orders, values, nValues))                                     \
    X(fmi3DoStep,                                                                                                   \
      (fmi3Instance instance, fmi3Float64 currentCommunicationPoint, fmi3Float64 communicationStepSize,            \
       fmi3Boolean noSetFMUStatePriorToCurrentPoint, fmi3Boolean * eventHandlingNeeded,                            \
       fmi3Boolean * terminateSimulation, fmi3Boolean * earlyReturn, fmi3Float64 * lastSuccessfulTime),            \
      (s->runtime, currentCommunicationPoint, communicationStepSize, noSetFMUStatePriorToCurrentPoint,              \
       eventHandlingNeeded, terminateSimulation, earlyReturn, lastSuccessfulTime))

/* The instance-bound calls that pythonfmu3 0.3.4 would abort on (see the top): answered here. */
#define FC_UNSUPPORTED(X)                                                                                            \
    X(fmi3GetFloat32, FC_GETTER(fmi3Float32))                                                                       \
    X(fmi3GetInt8, FC_GETTER(fmi3Int8))                                                                             \
    X(fmi3GetUInt8, FC_GETTER(fmi3UInt8))                                                                           \
    X(fmi3GetInt16, FC_GETTER(fmi3Int16))                                                                           \
    X(fmi3GetUInt16, FC_GETTER(fmi3UInt16))                                                                         \
    X(fmi3GetUInt32, FC_GETTER(fmi3UInt32))                                                                         \
    X(fmi3SetFloat32, FC_SETTER(fmi3Float32))                                                                       \
    X(fmi3SetInt8, FC_SETTER(fmi3Int8))                                                                             \
    X(fmi3SetUInt8, FC_SETTER(fmi3UInt8))                                                                           \
    X(fmi3SetInt16, FC_SETTER(fmi3Int16))                                                                           \
    X(fmi3SetUInt16, FC_SETTER(fmi3UInt16))                                                                         \
    X(fmi3SetUInt32, FC_SETTER(fmi3UInt32))                                                                         \
    X(fmi3GetBinary, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,   \
                      size_t valueSizes[], fmi3Binary values[], size_t nValues))                                    \
    X(fmi3SetBinary, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,   \
                      const size_t valueSizes[], const fmi3Binary values[], size_t nValues))                        \
    X(fmi3GetClock, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,    \
                     fmi3Clock values[]))                                                                           \
    X(fmi3SetClock, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,    \
                     const fmi3Clock values[]))                                                                     \
    X(fmi3GetNumberOfVariableDependencies,                                                                          \
      (fmi3Instance instance, fmi3ValueReference valueReference, size_t * nDependencies))                          \
    X(fmi3GetVariableDependencies,                                                                                  \
      (fmi3Instance instance, fmi3ValueReference dependent, size_t elementIndicesOfDependent[],                    \
       fmi3ValueReference independents[], size_t elementIndicesOfIndependents[],                                   \
       fmi3DependencyKind dependencyKinds[], size_t nDependencies))                                                 \
    X(fmi3GetAdjointDerivative,                                                                                     \
      (fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,                               \
       const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,                  \
       fmi3Float64 sensitivity[], size_t nSensitivity))                                                             \
    X(fmi3GetIntervalDecimal, (fmi3Instance instance, const fmi3ValueReference valueReferences[],                  \
                               size_t nValueReferences, fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[])) \
    X(fmi3GetIntervalFraction,                                                                                      \
      (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,                 \
       fmi3UInt64 counters[], fmi3UInt64 resolutions[], fmi3IntervalQualifier qualifiers[]))                        \
    X(fmi3GetShiftDecimal, (fmi3Instance instance, const fmi3ValueReference valueReferences[],                     \
                            size_t nValueReferences, fmi3Float64 shifts[]))                                         \
    X(fmi3GetShiftFraction, (fmi3Instance instance, const fmi3ValueReference valueReferences[],                    \
                             size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[]))             \
    X(fmi3SetIntervalDecimal, (fmi3Instance instance, const fmi3ValueReference valueReferences[],                  \
                               size_t nValueReferences, const fmi3Float64 intervals[]))                             \
    X(fmi3SetIntervalFraction, (fmi3Instance instance, const fmi3ValueReference valueReferences[],                 \
                                size_t nValueReferences, const fmi3UInt64 counters[], const fmi3UInt64 resolutions[])) \
    X(fmi3SetShiftDecimal, (fmi3Instance instance, const fmi3ValueReference valueReferences[],                     \
                            size_t nValueReferences, const fmi3Float64 shifts[]))                                   \
    X(fmi3SetShiftFraction, (fmi3Instance instance, const fmi3ValueReference valueReferences[],                    \
                             size_t nValueReferences, const fmi3UInt64 counters[], const fmi3UInt64 resolutions[])) \
    X(fmi3EvaluateDiscreteStates, (fmi3Instance instance))                                                          \
    X(fmi3ActivateModelPartition,                                                                                   \
      (fmi3Instance instance, fmi3ValueReference clockReference, fmi3Float64 activationTime))

/* pythonfmu3's functions. */
static struct {
#define FC_POINTER(name, params, args) fmi3Status(*name) params;
    FC_FORWARDED(FC_POINTER)
#undef FC_POINTER
    fmi3Status (*fmi3DeserializeFMUState)(fmi3Instance instance, const fmi3Byte[], size_t, fmi3FMUState *);
    fmi3Instance (*fmi3InstantiateCoSimulation)(fmi3String, fmi3String, fmi3String, fmi3Boolean, fmi3Boolean,
                                                fmi3Boolean, fmi3Boolean, const fmi3ValueReference[], size_t,
                                                fmi3InstanceEnvironment, fmi3LogMessageCallback,
                                                fmi3IntermediateUpdateCallback);
    fmi3Instance (*fmi3InstantiateModelExchange)(fmi3String, fmi3String, fmi3String, fmi3Boolean, fmi3Boolean,
                                                 fmi3InstanceEnvironment, fmi3LogMessageCallback);
    void (*fmi3FreeInstance)(fmi3Instance);
    fmi3Status (*fmi3SetDebugLogging)(fmi3Instance, fmi3Boolean, size_t, const fmi3String[]);
} fc_fn;

static int fc_bind(void *runtime, char *error, size_t size) {
#define FC_RESOLVE(name, ...)                                                                                      \
    if (!(*(void **)&fc_fn.name = dlsym(runtime, #name))) {                                                         \
        snprintf(error, size, "the FMU's %s binary does not export %s", FC_RUNTIME, #name);                         \
        return 0;                                                                                                   \
    }
    FC_FORWARDED(FC_RESOLVE)
    FC_RESOLVE(fmi3DeserializeFMUState)
    FC_RESOLVE(fmi3InstantiateCoSimulation)
    FC_RESOLVE(fmi3InstantiateModelExchange)
    FC_RESOLVE(fmi3FreeInstance)
    FC_RESOLVE(fmi3SetDebugLogging)
#undef FC_RESOLVE
    return 1;
}

/* One instance, as the host sees it. */
typedef struct {
    fmi3Instance runtime;                          /* pythonfmu3's instance */
    fmi3InstanceEnvironment environment;           /* the host's */
    fmi3LogMessageCallback log_message;            /* the host's, may be NULL */
    fmi3IntermediateUpdateCallback intermediate;   /* the host's, may be NULL */
    int worst;                                     /* the worst status logged during the current call, -1 for none */
    char **categories;                             /* the host's log categories */
    size_t n_categories;
} fc_instance;

static void fc_pass_on(fmi3InstanceEnvironment environment, fmi3LogMessageCallback log_message, fmi3Status status,
                       fmi3String category, fmi3String message) {
    if (log_message) log_message(environment, status, category ? category : "", message ? message : "");
    else if (status >= fmi3Error) fprintf(stderr, "FMU: %s\n", message ? message : "");
}

/* The logMessage pythonfmu3 calls, for every message of every instance: record it, pass it on to the host. */
static void fc_log_message(fmi3InstanceEnvironment environment, fmi3Status status, fmi3String category,
                           fmi3String message) {
    fc_instance *s = environment;
    if (!s) return;
    if ((int)status > s->worst) s->worst = status;
    if (status >= fmi3Error || fc_category_wanted(s->categories, s->n_categories, category))
        fc_pass_on(s->environment, s->log_message, status, category, message);
}

static void fc_intermediate_update(fmi3InstanceEnvironment environment, fmi3Float64 intermediateUpdateTime,
                                   fmi3Boolean intermediateVariableSetRequested,
                                   fmi3Boolean intermediateVariableGetAllowed, fmi3Boolean intermediateStepFinished,
                                   fmi3Boolean canReturnEarly, fmi3Boolean *earlyReturnRequested,
                                   fmi3Float64 *earlyReturnTime) {
    fc_instance *s = environment;
    if (s && s->intermediate)
        s->intermediate(s->environment, intermediateUpdateTime, intermediateVariableSetRequested,
                        intermediateVariableGetAllowed, intermediateStepFinished, canReturnEarly, earlyReturnRequested,
                        earlyReturnTime);
}

static fc_instance *fc_begin(fmi3Instance instance) {
    fc_instance *s = instance;
    if (s) s->worst = -1;
    return s;
}

static fmi3Status fc_end(fc_instance *s, fmi3Status returned) {
    int worst = s->worst;
    s->worst = -1;
    return (fmi3Status)fc_settled(returned, worst);
}

#define FC_DEFINE(name, params, args)                                                                              \
    FC_EXPORT fmi3Status name params {                                                                              \
        fc_instance *s = fc_begin(instance);                                                                        \
        if (!s) return fmi3Error;                                                                                   \
        return fc_end(s, fc_fn.name args);                                                                          \
    }
FC_FORWARDED(FC_DEFINE)
#undef FC_DEFINE

/* pythonfmu reads serialized bytes in a class method, without the instance or its logger, so bytes that
   are not a state would only be refused at the next set: set them on the instance here, then put the
   instance's own state back, and answer Error for bytes that are refused (the instance is unchanged). */
FC_EXPORT fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size, fmi3FMUState *FMUState) {
    fc_instance *s = fc_begin(instance);
    if (!s) return fmi3Error;
    fmi3Status status = fc_fn.fmi3DeserializeFMUState(s->runtime, serializedState, size, FMUState);
    fmi3FMUState own = NULL;
    if (status > fmi3Warning || !FMUState || !*FMUState || fc_fn.fmi3GetFMUState(s->runtime, &own) > fmi3Warning)
        return fc_end(s, status);
    if (fc_fn.fmi3SetFMUState(s->runtime, *FMUState) <= fmi3Warning && s->worst < (int)fmi3Error) {
        fc_fn.fmi3SetFMUState(s->runtime, own);
    } else {
        fc_fn.fmi3FreeFMUState(s->runtime, FMUState);
        *FMUState = NULL;
        status = fmi3Error;
    }
    fc_fn.fmi3FreeFMUState(s->runtime, &own);
    return fc_end(s, status);
}

/* Their parameters go unused. */
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wunused-parameter"
#define FC_REFUSE(name, params)                                                                                    \
    FC_EXPORT fmi3Status name params {                                                                              \
        fc_instance *s = instance;                                                                                  \
        if (s) fc_log_message(s, fmi3Error, "logStatusError", "this FMU does not support " #name);                  \
        if (s) s->worst = -1;                                                                                       \
        return fmi3Error;                                                                                           \
    }
FC_UNSUPPORTED(FC_REFUSE)
#undef FC_REFUSE
#pragma GCC diagnostic pop

FC_EXPORT const char *fmi3GetVersion(void) { return "3.0"; }

/* A new instance struct, or NULL after logging why (libpython or pythonfmu3's binary missing, no memory). */
static fc_instance *fc_new(fmi3InstanceEnvironment environment, fmi3LogMessageCallback log_message) {
    char error[FC_ERROR_SIZE] = "";
    if (!fc_load(error, sizeof error)) {
        fc_pass_on(environment, log_message, fmi3Error, "logStatusError", error);
        return NULL;
    }
    fc_instance *s = calloc(1, sizeof *s);
    if (!s) {
        fc_pass_on(environment, log_message, fmi3Error, "logStatusError", "out of memory");
        return NULL;
    }
    s->environment = environment;
    s->log_message = log_message;
    s->worst = -1;
    return s;
}

/* The new instance for the host, or NULL (and `s` freed) if pythonfmu3 made none. */
static fmi3Instance fc_made(fc_instance *s) {
    if (!s->runtime) {
        free(s);
        return NULL;
    }
    char text[8600];
    if (fc_python_note(text, sizeof text)) fc_log_message(s, fmi3OK, "logAll", text);
    s->worst = -1;
    return s;
}

FC_EXPORT fmi3Instance fmi3InstantiateCoSimulation(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath, fmi3Boolean visible,
    fmi3Boolean loggingOn, fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
    const fmi3ValueReference requiredIntermediateVariables[], size_t nRequiredIntermediateVariables,
    fmi3InstanceEnvironment instanceEnvironment, fmi3LogMessageCallback logMessage,
    fmi3IntermediateUpdateCallback intermediateUpdate) {
    fc_instance *s = fc_new(instanceEnvironment, logMessage);
    if (!s) return NULL;
    s->intermediate = intermediateUpdate;
    s->runtime = fc_fn.fmi3InstantiateCoSimulation(
        instanceName, instantiationToken, resourcePath, visible, loggingOn, eventModeUsed, earlyReturnAllowed,
        requiredIntermediateVariables, nRequiredIntermediateVariables, s, fc_log_message,
        intermediateUpdate ? fc_intermediate_update : NULL);
    return fc_made(s);
}

FC_EXPORT fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                                    fmi3String resourcePath, fmi3Boolean visible,
                                                    fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
                                                    fmi3LogMessageCallback logMessage) {
    fc_instance *s = fc_new(instanceEnvironment, logMessage);
    if (!s) return NULL;
    s->runtime = fc_fn.fmi3InstantiateModelExchange(instanceName, instantiationToken, resourcePath, visible, loggingOn,
                                                    s, fc_log_message);
    return fc_made(s);
}

FC_EXPORT fmi3Instance fmi3InstantiateScheduledExecution(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath, fmi3Boolean visible,
    fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment, fmi3LogMessageCallback logMessage,
    fmi3ClockUpdateCallback clockUpdate, fmi3LockPreemptionCallback lockPreemption,
    fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instanceName, (void)instantiationToken, (void)resourcePath, (void)visible, (void)loggingOn;
    (void)clockUpdate, (void)lockPreemption, (void)unlockPreemption;
    fc_pass_on(instanceEnvironment, logMessage, fmi3Error, "logStatusError",
               "this FMU does not support scheduled execution (co-simulation only)");
    return NULL;
}

FC_EXPORT void fmi3FreeInstance(fmi3Instance instance) {
    fc_instance *s = instance;
    if (!s) return;
    fc_fn.fmi3FreeInstance(s->runtime);
    fc_free_categories(&s->categories, &s->n_categories);
    free(s);
}

FC_EXPORT fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                                         const fmi3String categories[]) {
    fc_instance *s = fc_begin(instance);
    if (!s) return fmi3Error;
    fc_set_categories(&s->categories, &s->n_categories, nCategories, categories);
    return fc_end(s, fc_fn.fmi3SetDebugLogging(s->runtime, loggingOn, 0, NULL));
}

/* pythonfmu3's finalizePythonInterpreter(), for hosts that call it (it also runs at exit, see loader_common.h). */
FC_EXPORT void finalizePythonInterpreter(void) { fc_release(); }
