/*
 * fmi2_status_shim.c - the FMI 2.0 co-simulation binary of jetcub's FMUs.
 *
 * pythonfmu 0.7's binary cannot return fmi2Error: a Python exception becomes fmi2Fatal (and the
 * instance's Python objects are released, so a later call crashes), a rejected fmi2DoStep can only
 * return fmi2Discard, and fmi2Set* always returns fmi2OK. jetcub's slaves never raise; they log a
 * message with status fmi2Error and leave the instance unchanged (fmus/fmi_layer.py). This shim
 * forwards every FMI 2.0 CS function to pythonfmu's library (loaded from the same directory,
 * INNER_LIBRARY) and returns fmi2Error for every call during which the instance logged an
 * fmi2Error message (FMI 2.0 section 2.1.3: "fmi2Error - the FMU encountered an error"), which is
 * what a master expects of a rejected call. Every other status passes through unchanged; log
 * messages are filtered as described at shim_logger.
 *
 * Built by fmus/build.py:  cc -shared -fPIC -O2 -I<fmpy/c-code> -DINNER_LIBRARY='"X_pythonfmu.so"'
 *                          fmi2_status_shim.c -o X.so -ldl
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#ifndef INNER_LIBRARY
#error "define INNER_LIBRARY, the file name of pythonfmu's library next to this one"
#endif

#define MAX_CATEGORIES 16

typedef struct {
    fmi2Component inner;              /* pythonfmu's instance */
    fmi2CallbackFunctions master;     /* the master's callbacks */
    fmi2CallbackFunctions to_inner;   /* ours: logger = shim_logger, componentEnvironment = this */
    volatile int error_logged;        /* an fmi2Error message was logged during the current call */
    int debug_logging;                /* the master's loggingOn / fmi2SetDebugLogging */
    size_t n_categories;              /* the master's categories (0: all) */
    char categories[MAX_CATEGORIES][64];
} Wrapper;

/* pythonfmu's functions */
static struct {
    void* handle;
    char error[1024];
    fmi2InstantiateTYPE* Instantiate;
    fmi2FreeInstanceTYPE* FreeInstance;
    fmi2SetDebugLoggingTYPE* SetDebugLogging;
    fmi2SetupExperimentTYPE* SetupExperiment;
    fmi2EnterInitializationModeTYPE* EnterInitializationMode;
    fmi2ExitInitializationModeTYPE* ExitInitializationMode;
    fmi2TerminateTYPE* Terminate;
    fmi2ResetTYPE* Reset;
    fmi2GetRealTYPE* GetReal;
    fmi2GetIntegerTYPE* GetInteger;
    fmi2GetBooleanTYPE* GetBoolean;
    fmi2GetStringTYPE* GetString;
    fmi2SetRealTYPE* SetReal;
    fmi2SetIntegerTYPE* SetInteger;
    fmi2SetBooleanTYPE* SetBoolean;
    fmi2SetStringTYPE* SetString;
    fmi2GetFMUstateTYPE* GetFMUstate;
    fmi2SetFMUstateTYPE* SetFMUstate;
    fmi2FreeFMUstateTYPE* FreeFMUstate;
    fmi2SerializedFMUstateSizeTYPE* SerializedFMUstateSize;
    fmi2SerializeFMUstateTYPE* SerializeFMUstate;
    fmi2DeSerializeFMUstateTYPE* DeSerializeFMUstate;
    fmi2GetDirectionalDerivativeTYPE* GetDirectionalDerivative;
    fmi2SetRealInputDerivativesTYPE* SetRealInputDerivatives;
    fmi2GetRealOutputDerivativesTYPE* GetRealOutputDerivatives;
    fmi2DoStepTYPE* DoStep;
    fmi2CancelStepTYPE* CancelStep;
    fmi2GetStatusTYPE* GetStatus;
    fmi2GetRealStatusTYPE* GetRealStatus;
    fmi2GetIntegerStatusTYPE* GetIntegerStatus;
    fmi2GetBooleanStatusTYPE* GetBooleanStatus;
    fmi2GetStringStatusTYPE* GetStringStatus;
} inner;

static pthread_once_t load_once = PTHREAD_ONCE_INIT;

#define LOAD(name)                                                                           \
    inner.name = (fmi2##name##TYPE*)dlsym(inner.handle, "fmi2" #name);                      \
    if (!inner.name) {                                                                       \
        snprintf(inner.error, sizeof inner.error, "%s has no symbol fmi2" #name, path);      \
        inner.handle = NULL;                                                                 \
        return;                                                                              \
    }

static void load_inner(void)
{
    Dl_info info;
    char path[4096];
    if (!dladdr((void*)&load_inner, &info) || !info.dli_fname) {
        snprintf(inner.error, sizeof inner.error, "fmi2_status_shim: cannot locate its own library");
        return;
    }
    snprintf(path, sizeof path, "%s", info.dli_fname);
    char* slash = strrchr(path, '/');
    size_t dir = slash ? (size_t)(slash - path + 1) : 0;
    snprintf(path + dir, sizeof path - dir, "%s", INNER_LIBRARY);
    inner.handle = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!inner.handle) {
        snprintf(inner.error, sizeof inner.error, "fmi2_status_shim: %s", dlerror());
        return;
    }
    LOAD(Instantiate) LOAD(FreeInstance) LOAD(SetDebugLogging) LOAD(SetupExperiment)
    LOAD(EnterInitializationMode) LOAD(ExitInitializationMode) LOAD(Terminate) LOAD(Reset)
    LOAD(GetReal) LOAD(GetInteger) LOAD(GetBoolean) LOAD(GetString)
    LOAD(SetReal) LOAD(SetInteger) LOAD(SetBoolean) LOAD(SetString)
    LOAD(GetFMUstate) LOAD(SetFMUstate) LOAD(FreeFMUstate) LOAD(SerializedFMUstateSize)
    LOAD(SerializeFMUstate) LOAD(DeSerializeFMUstate) LOAD(GetDirectionalDerivative)
    LOAD(SetRealInputDerivatives) LOAD(GetRealOutputDerivatives) LOAD(DoStep) LOAD(CancelStep)
    LOAD(GetStatus) LOAD(GetRealStatus) LOAD(GetIntegerStatus) LOAD(GetBooleanStatus) LOAD(GetStringStatus)
}

/* when the master unloads this library, unload pythonfmu's too (as without the shim) */
__attribute__((destructor)) static void unload_inner(void)
{
    if (inner.handle) dlclose(inner.handle);
    inner.handle = NULL;
}

/* pythonfmu 0.7 forwards Python log messages only while debug logging is on, so the inner instance
 * always logs (see fmi2Instantiate / fmi2SetDebugLogging) and the shim filters for the master:
 * warnings and errors always reach it (FMI 2.0 section 2.1.5 makes only debug logging optional),
 * other messages when the master enabled debug logging for their category. pythonfmu passes the
 * Python message as the format, without arguments: it is forwarded as is. */
static void shim_logger(fmi2ComponentEnvironment env, fmi2String instanceName, fmi2Status status,
                        fmi2String category, fmi2String message, ...)
{
    Wrapper* w = (Wrapper*)env;
    if (status == fmi2Error) w->error_logged = 1;
    int wanted = status >= fmi2Warning;
    if (!wanted && w->debug_logging) {
        wanted = w->n_categories == 0;
        for (size_t i = 0; i < w->n_categories && !wanted; ++i)
            wanted = category && strcmp(category, w->categories[i]) == 0;
    }
    if (wanted && w->master.logger)
        w->master.logger(w->master.componentEnvironment, instanceName, status, category, message);
}

static fmi2Status result(Wrapper* w, fmi2Status status)
{
    return (w->error_logged && status < fmi2Error) ? fmi2Error : status;
}

#define W ((Wrapper*)c)
#define FORWARD(name, ...)                                                 \
    if (!c) return fmi2Error;                                              \
    W->error_logged = 0;                                                   \
    return result(W, inner.name(W->inner, __VA_ARGS__))
#define FORWARD0(name)                                                     \
    if (!c) return fmi2Error;                                              \
    W->error_logged = 0;                                                   \
    return result(W, inner.name(W->inner))

const char* fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char* fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions* functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn)
{
    pthread_once(&load_once, load_inner);
    if (!inner.handle) {
        if (functions && functions->logger)
            functions->logger(functions->componentEnvironment, instanceName, fmi2Fatal, "logStatusFatal",
                              inner.error);
        return NULL;
    }
    Wrapper* w = (Wrapper*)calloc(1, sizeof(Wrapper));
    if (!w) return NULL;
    w->master = *functions;
    w->to_inner = *functions;
    w->to_inner.logger = shim_logger;
    w->to_inner.stepFinished = NULL; /* pythonfmu never steps asynchronously */
    w->to_inner.componentEnvironment = w;
    w->debug_logging = loggingOn == fmi2True;
    w->inner = inner.Instantiate(instanceName, fmuType, fmuGUID, fmuResourceLocation, &w->to_inner, visible,
                                 fmi2True);
    if (!w->inner) {
        free(w);
        return NULL;
    }
    return w;
}

void fmi2FreeInstance(fmi2Component c)
{
    if (!c) return;
    inner.FreeInstance(W->inner);
    free(c);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t n, const fmi2String categories[])
{
    if (!c) return fmi2Error;
    if (n > MAX_CATEGORIES) n = MAX_CATEGORIES;
    W->debug_logging = loggingOn == fmi2True;
    W->n_categories = 0;
    for (size_t i = 0; i < n; ++i)
        if (categories && categories[i]) snprintf(W->categories[W->n_categories++], 64, "%s", categories[i]);
    W->error_logged = 0;
    return result(W, inner.SetDebugLogging(W->inner, fmi2True, 0, NULL)); /* the inner keeps logging all */
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    FORWARD(SetupExperiment, toleranceDefined, tolerance, startTime, stopTimeDefined, stopTime);
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) { FORWARD0(EnterInitializationMode); }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) { FORWARD0(ExitInitializationMode); }
fmi2Status fmi2Terminate(fmi2Component c) { FORWARD0(Terminate); }
fmi2Status fmi2Reset(fmi2Component c) { FORWARD0(Reset); }

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    FORWARD(GetReal, vr, nvr, value);
}
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[])
{
    FORWARD(GetInteger, vr, nvr, value);
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[])
{
    FORWARD(GetBoolean, vr, nvr, value);
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[])
{
    FORWARD(GetString, vr, nvr, value);
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[])
{
    FORWARD(SetReal, vr, nvr, value);
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[])
{
    FORWARD(SetInteger, vr, nvr, value);
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[])
{
    FORWARD(SetBoolean, vr, nvr, value);
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[])
{
    FORWARD(SetString, vr, nvr, value);
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate* s) { FORWARD(GetFMUstate, s); }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { FORWARD(SetFMUstate, s); }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate* s) { FORWARD(FreeFMUstate, s); }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t* size)
{
    FORWARD(SerializedFMUstateSize, s, size);
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte bytes[], size_t size)
{
    FORWARD(SerializeFMUstate, s, bytes, size);
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size, fmi2FMUstate* s)
{
    FORWARD(DeSerializeFMUstate, bytes, size, s);
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference k[], size_t nk, const fmi2Real dk[],
                                        fmi2Real du[])
{
    FORWARD(GetDirectionalDerivative, u, nu, k, nk, dk, du);
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[])
{
    FORWARD(SetRealInputDerivatives, vr, nvr, order, value);
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[])
{
    FORWARD(GetRealOutputDerivatives, vr, nvr, order, value);
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    FORWARD(DoStep, t, h, noSetFMUStatePriorToCurrentPoint);
}
fmi2Status fmi2CancelStep(fmi2Component c) { FORWARD0(CancelStep); }

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status* v) { FORWARD(GetStatus, s, v); }
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real* v) { FORWARD(GetRealStatus, s, v); }
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer* v)
{
    FORWARD(GetIntegerStatus, s, v);
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean* v)
{
    FORWARD(GetBooleanStatus, s, v);
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String* v)
{
    FORWARD(GetStringStatus, s, v);
}
