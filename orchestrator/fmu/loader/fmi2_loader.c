/* The FMI 2.0 co-simulation binary of a flexcosim FMU: a loader in front of pythonfmu's own binary.
 *
 * Loading (loader_common.h): libpython is made available first, so that any FMI host loads the FMU
 * without preloading anything; pythonfmu's binary, <model>_pythonfmu.so beside this file, is then loaded and
 * every FMI 2.0 function it exports (all of the co-simulation API) is forwarded to it.
 *
 * Each instance the host creates is a struct of this loader, which keeps the host's callbacks and hands
 * pythonfmu a logger of its own whose componentEnvironment is that struct. So:
 *
 *  - every message reaches the logger, and the componentEnvironment, of the instance it concerns;
 *  - pythonfmu always has logging on (it drops every message otherwise, errors included); the loader
 *    passes a message on when the host's settings want it: with logging on, the categories it set (all if
 *    none); with logging off, warnings and worse; errors and fatal messages always;
 *  - '%' in a message is doubled: the FMI 2.0 logger takes a printf format, and pythonfmu passes the
 *    message itself as the format;
 *  - a call returns at least the status of the worst message logged during it, an error or fatal message
 *    giving fmi2Error. pythonfmu 0.7.0 cannot return fmi2Warning or fmi2Error from a Python slave (doStep
 *    gives fmi2OK or fmi2Discard, every other call fmi2OK), and the FMUs report what goes wrong through the
 *    logger (fmus/glue/calls.py): so a bad parameter makes fmi2ExitInitializationMode return fmi2Error, a
 *    refused fmi2DoStep or setter fmi2Error, and a step with a warning fmi2Warning.
 *
 * Define FC_STANDARD_HEADERS (with the FMI 2.0 headers on the include path) to compile against the
 * standard's own declarations, which checks every signature below.
 */
#include "loader_common.h"

#ifdef FC_STANDARD_HEADERS
#include "fmi2Functions.h"
#else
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
typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;
typedef enum { fmi2DoStepStatus, fmi2PendingStatus, fmi2LastSuccessfulTime, fmi2Terminated } fmi2StatusKind;
typedef void (*fmi2CallbackLogger)(fmi2ComponentEnvironment componentEnvironment, fmi2String instanceName,
                                   fmi2Status status, fmi2String category, fmi2String message, ...);
typedef void *(*fmi2CallbackAllocateMemory)(size_t nobj, size_t size);
typedef void (*fmi2CallbackFreeMemory)(void *obj);
typedef void (*fmi2StepFinished)(fmi2ComponentEnvironment componentEnvironment, fmi2Status status);
typedef struct {
    const fmi2CallbackLogger logger;
    const fmi2CallbackAllocateMemory allocateMemory;
    const fmi2CallbackFreeMemory freeMemory;
    const fmi2StepFinished stepFinished;
    const fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;
#define fmi2True 1
#define fmi2False 0
#endif

/* The instance-bound calls forwarded as they are: name, parameters, arguments for pythonfmu's function. */
#define FC_FORWARDED(X)                                                                                              \
    X(fmi2SetupExperiment, (fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance, fmi2Real startTime, \
                            fmi2Boolean stopTimeDefined, fmi2Real stopTime),                                        \
      (s->runtime, toleranceDefined, tolerance, startTime, stopTimeDefined, stopTime))                             \
    X(fmi2EnterInitializationMode, (fmi2Component c), (s->runtime))                                                 \
    X(fmi2ExitInitializationMode, (fmi2Component c), (s->runtime))                                                  \
    X(fmi2Terminate, (fmi2Component c), (s->runtime))                                                               \
    X(fmi2Reset, (fmi2Component c), (s->runtime))                                                                   \
    X(fmi2GetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]),                 \
      (s->runtime, vr, nvr, value))                                                                                 \
    X(fmi2GetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]),           \
      (s->runtime, vr, nvr, value))                                                                                 \
    X(fmi2GetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]),           \
      (s->runtime, vr, nvr, value))                                                                                 \
    X(fmi2GetString, (fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]),             \
      (s->runtime, vr, nvr, value))                                                                                 \
    X(fmi2SetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]),           \
      (s->runtime, vr, nvr, value))                                                                                 \
    X(fmi2SetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]),     \
      (s->runtime, vr, nvr, value))                                                                                 \
    X(fmi2SetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]),     \
      (s->runtime, vr, nvr, value))                                                                                 \
    X(fmi2SetString, (fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]),       \
      (s->runtime, vr, nvr, value))                                                                                 \
    X(fmi2GetFMUstate, (fmi2Component c, fmi2FMUstate * FMUstate), (s->runtime, FMUstate))                          \
    X(fmi2SetFMUstate, (fmi2Component c, fmi2FMUstate FMUstate), (s->runtime, FMUstate))                            \
    X(fmi2FreeFMUstate, (fmi2Component c, fmi2FMUstate * FMUstate), (s->runtime, FMUstate))                         \
    X(fmi2SerializedFMUstateSize, (fmi2Component c, fmi2FMUstate FMUstate, size_t *size),                          \
      (s->runtime, FMUstate, size))                                                                                 \
    X(fmi2SerializeFMUstate, (fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size),    \
      (s->runtime, FMUstate, serializedState, size))                                                                \
    X(fmi2GetDirectionalDerivative,                                                                                 \
      (fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,                                  \
       const fmi2ValueReference vKnown_ref[], size_t nKnown, const fmi2Real dvKnown[], fmi2Real dvUnknown[]),      \
      (s->runtime, vUnknown_ref, nUnknown, vKnown_ref, nKnown, dvKnown, dvUnknown))                                 \
    X(fmi2SetRealInputDerivatives,                                                                                  \
      (fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer order[],                      \
       const fmi2Real value[]),                                                                                     \
      (s->runtime, vr, nvr, order, value))                                                                          \
    X(fmi2GetRealOutputDerivatives,                                                                                 \
      (fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer order[], fmi2Real value[]),   \
      (s->runtime, vr, nvr, order, value))                                                                          \
    X(fmi2DoStep,                                                                                                   \
      (fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,                        \
       fmi2Boolean noSetFMUStatePriorToCurrentPoint),                                                               \
      (s->runtime, currentCommunicationPoint, communicationStepSize, noSetFMUStatePriorToCurrentPoint))             \
    X(fmi2CancelStep, (fmi2Component c), (s->runtime))                                                              \
    X(fmi2GetStatus, (fmi2Component c, const fmi2StatusKind s_, fmi2Status * value), (s->runtime, s_, value))      \
    X(fmi2GetRealStatus, (fmi2Component c, const fmi2StatusKind s_, fmi2Real * value), (s->runtime, s_, value))    \
    X(fmi2GetIntegerStatus, (fmi2Component c, const fmi2StatusKind s_, fmi2Integer * value),                       \
      (s->runtime, s_, value))                                                                                      \
    X(fmi2GetBooleanStatus, (fmi2Component c, const fmi2StatusKind s_, fmi2Boolean * value),                       \
      (s->runtime, s_, value))                                                                                      \
    X(fmi2GetStringStatus, (fmi2Component c, const fmi2StatusKind s_, fmi2String * value), (s->runtime, s_, value))

/* pythonfmu's functions. */
static struct {
#define FC_POINTER(name, params, args) fmi2Status(*name) params;
    FC_FORWARDED(FC_POINTER)
#undef FC_POINTER
    fmi2Status (*fmi2DeSerializeFMUstate)(fmi2Component c, const fmi2Byte[], size_t, fmi2FMUstate *);
    fmi2Component (*fmi2Instantiate)(fmi2String, fmi2Type, fmi2String, fmi2String, const fmi2CallbackFunctions *,
                                     fmi2Boolean, fmi2Boolean);
    void (*fmi2FreeInstance)(fmi2Component);
    fmi2Status (*fmi2SetDebugLogging)(fmi2Component, fmi2Boolean, size_t, const fmi2String[]);
} fc_fn;

static int fc_bind(void *runtime, char *error, size_t size) {
#define FC_RESOLVE(name, ...)                                                                                      \
    if (!(*(void **)&fc_fn.name = dlsym(runtime, #name))) {                                                         \
        snprintf(error, size, "the FMU's %s binary does not export %s", FC_RUNTIME, #name);                         \
        return 0;                                                                                                   \
    }
    FC_FORWARDED(FC_RESOLVE)
    FC_RESOLVE(fmi2DeSerializeFMUstate)
    FC_RESOLVE(fmi2Instantiate)
    FC_RESOLVE(fmi2FreeInstance)
    FC_RESOLVE(fmi2SetDebugLogging)
#undef FC_RESOLVE
    return 1;
}

/* One instance, as the host sees it. */
typedef struct {
    fmi2Component runtime;        /* pythonfmu's instance */
    fmi2CallbackFunctions host;   /* a copy of the host's callbacks */
    fmi2CallbackFunctions own;    /* what pythonfmu gets: componentEnvironment is this struct */
    int worst;                    /* the worst status logged during the current call, -1 for none */
    int logging_on;               /* the host's settings */
    char **categories;
    size_t n_categories;
} fc_instance;

static void fc_pass_on(const fmi2CallbackFunctions *host, fmi2String name, fmi2Status status, fmi2String category,
                       fmi2String message) {
    if (!host || !host->logger) {
        if (status >= fmi2Error) fprintf(stderr, "%s: %s\n", name ? name : "FMU", message ? message : "");
        return;
    }
    char *escaped = fc_escaped(message);
    host->logger(host->componentEnvironment, name ? name : "", status, category ? category : "",
                 escaped ? escaped : message ? message : "");
    free(escaped);
}

/* The logger pythonfmu calls, for every message of every instance: record it, pass it on to the host. */
static void fc_logger(fmi2ComponentEnvironment environment, fmi2String name, fmi2Status status, fmi2String category,
                      fmi2String message, ...) {
    fc_instance *s = environment;
    if (!s) return;
    if ((int)status > s->worst) s->worst = status;
    int wanted = status >= fmi2Error ||
                 (s->logging_on ? fc_category_wanted(s->categories, s->n_categories, category) : status >= fmi2Warning);
    if (wanted) fc_pass_on(&s->host, name, status, category, message);
}

static void fc_step_finished(fmi2ComponentEnvironment environment, fmi2Status status) {
    fc_instance *s = environment;
    if (s && s->host.stepFinished) s->host.stepFinished(s->host.componentEnvironment, status);
}

static fc_instance *fc_begin(fmi2Component c) {
    fc_instance *s = c;
    if (s) s->worst = -1;
    return s;
}

static fmi2Status fc_end(fc_instance *s, fmi2Status returned) {
    int worst = s->worst;
    s->worst = -1;
    return (fmi2Status)fc_settled(returned, worst);
}

#define FC_DEFINE(name, params, args)                                                                              \
    FC_EXPORT fmi2Status name params {                                                                              \
        fc_instance *s = fc_begin(c);                                                                               \
        if (!s) return fmi2Error;                                                                                   \
        return fc_end(s, fc_fn.name args);                                                                          \
    }
FC_FORWARDED(FC_DEFINE)
#undef FC_DEFINE

/* pythonfmu reads serialized bytes in a class method, without the instance or its logger, so bytes that
   are not a state would only be refused at the next set: set them on the instance here, then put the
   instance's own state back, and answer Error for bytes that are refused (the instance is unchanged). */
FC_EXPORT fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size, fmi2FMUstate *FMUState) {
    fc_instance *s = fc_begin(c);
    if (!s) return fmi2Error;
    fmi2Status status = fc_fn.fmi2DeSerializeFMUstate(s->runtime, serializedState, size, FMUState);
    fmi2FMUstate own = NULL;
    if (status > fmi2Warning || !FMUState || !*FMUState || fc_fn.fmi2GetFMUstate(s->runtime, &own) > fmi2Warning)
        return fc_end(s, status);
    if (fc_fn.fmi2SetFMUstate(s->runtime, *FMUState) <= fmi2Warning && s->worst < (int)fmi2Error) {
        fc_fn.fmi2SetFMUstate(s->runtime, own);
    } else {
        fc_fn.fmi2FreeFMUstate(s->runtime, FMUState);
        *FMUState = NULL;
        status = fmi2Error;
    }
    fc_fn.fmi2FreeFMUstate(s->runtime, &own);
    return fc_end(s, status);
}

FC_EXPORT const char *fmi2GetTypesPlatform(void) { return "default"; }

FC_EXPORT const char *fmi2GetVersion(void) { return "2.0"; }

FC_EXPORT fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                                        fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                                        fmi2Boolean visible, fmi2Boolean loggingOn) {
    char error[FC_ERROR_SIZE] = "";
    if (!fc_load(error, sizeof error)) {
        fc_pass_on(functions, instanceName, fmi2Error, "logStatusError", error);
        return NULL;
    }
    fc_instance *s = calloc(1, sizeof *s);
    if (!s) {
        fc_pass_on(functions, instanceName, fmi2Error, "logStatusError", "out of memory");
        return NULL;
    }
    if (functions) memcpy((void *)&s->host, functions, sizeof s->host);
    fmi2CallbackFunctions own = {fc_logger, s->host.allocateMemory, s->host.freeMemory,
                                 s->host.stepFinished ? fc_step_finished : NULL, s};
    memcpy((void *)&s->own, &own, sizeof own);
    s->logging_on = loggingOn;
    s->worst = -1;
    s->runtime = fc_fn.fmi2Instantiate(instanceName, fmuType, fmuGUID, fmuResourceLocation, &s->own, visible, fmi2True);
    if (!s->runtime) {
        free(s);
        return NULL;
    }
    s->worst = -1;
    char text[8600];
    if (fc_python_note(text, sizeof text)) {
        fc_logger(s, instanceName, fmi2OK, "logAll", text);
        s->worst = -1;
    }
    return s;
}

FC_EXPORT void fmi2FreeInstance(fmi2Component c) {
    fc_instance *s = c;
    if (!s) return;
    fc_fn.fmi2FreeInstance(s->runtime);
    fc_free_categories(&s->categories, &s->n_categories);
    free(s);
}

FC_EXPORT fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                                         const fmi2String categories[]) {
    fc_instance *s = fc_begin(c);
    if (!s) return fmi2Error;
    s->logging_on = loggingOn;
    fc_set_categories(&s->categories, &s->n_categories, nCategories, categories);
    return fc_end(s, fc_fn.fmi2SetDebugLogging(s->runtime, fmi2True, 0, NULL));
}

/* pythonfmu's finalizePythonInterpreter(), for hosts that call it (it also runs at exit, see loader_common.h). */
FC_EXPORT void finalizePythonInterpreter(void) { fc_release(); }
