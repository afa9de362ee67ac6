/*
 * status_shim.c - the Linux binary of the piezofmu FMUs: a thin layer over pythonfmu's.
 *
 * Why: pythonfmu 0.7 turns every Python exception into fmi2Fatal, which tells a master the
 * FMU is unusable and nothing more can be called on it. A parameter out of range is an
 * ordinary error (FMI 2.0: fmi2Error), so our slaves never raise; they log the message with
 * status error and set the Boolean local variable `error_flag` (value reference 0, always
 * the first registered variable). pythonfmu itself cannot return fmi2Error for that, so this
 * shim does it: after fmi2EnterInitializationMode, fmi2ExitInitializationMode and fmi2DoStep
 * whose inner status is OK, Warning or Discard, it reads error_flag through the inner
 * fmi2GetBoolean and returns fmi2Error when it is set.
 *
 * How: piezofmu/packaging/build.py compiles this file into binaries/linux64/<modelIdentifier>.so
 * and stores pythonfmu's own library next to it as binaries/linux64/pythonfmu-export.so.
 * On fmi2Instantiate the shim finds its own file (dladdr), dlopens pythonfmu-export.so from
 * the same folder (RTLD_NOW | RTLD_LOCAL), resolves every FMI 2.0 co-simulation function
 * with dlsym and creates the inner component. Every other fmi2* function forwards to it.
 *
 *   - The inner library is never dlclosed: it holds the Python interpreter's objects, and
 *     unloading and reloading it in one process crashes.
 *   - Each FMU (each extracted copy) has its own shim file and thus its own inner library,
 *     and the function table lives in each instance, so several instances of the same or of
 *     different FMUs coexist in one process. There is no global mutable state.
 *   - Everything except the exported fmi2* functions is static, and the shim locates itself
 *     with the address of a static object: if a host loads several of these FMUs with
 *     RTLD_GLOBAL, the shims' like-named exports cannot be mixed up.
 *
 * The few FMI 2.0 types needed are declared below (same ABI as the standard's headers
 * fmi2TypesPlatform.h and fmi2FunctionTypes.h, which are not vendored here).
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* ---- FMI 2.0 types (standard ABI) ---------------------------------------------------- */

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

#define fmi2True 1
#define fmi2False 0

typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;
typedef enum {
    fmi2DoStepStatus, fmi2PendingStatus, fmi2LastSuccessfulTime, fmi2Terminated
} fmi2StatusKind;

typedef void (*fmi2CallbackLogger)(fmi2ComponentEnvironment, fmi2String instanceName,
                                   fmi2Status, fmi2String category, fmi2String message, ...);
typedef void *(*fmi2CallbackAllocateMemory)(size_t, size_t);
typedef void (*fmi2CallbackFreeMemory)(void *);
typedef void (*fmi2StepFinished)(fmi2ComponentEnvironment, fmi2Status);

typedef struct {
    const fmi2CallbackLogger logger;
    const fmi2CallbackAllocateMemory allocateMemory;
    const fmi2CallbackFreeMemory freeMemory;
    const fmi2StepFinished stepFinished;
    const fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

/* ---- The inner (pythonfmu) library ------------------------------------------------------ */

#define INNER_LIBRARY "pythonfmu-export.so"
#define ERROR_FLAG_VR 0u /* value reference of the Boolean local `error_flag` */

/* Function types of the FMI 2.0 co-simulation API. */
typedef const char *GetTypesPlatformT(void);
typedef const char *GetVersionT(void);
typedef fmi2Status SetDebugLoggingT(fmi2Component, fmi2Boolean, size_t, const fmi2String[]);
typedef fmi2Component InstantiateT(fmi2String, fmi2Type, fmi2String, fmi2String,
                                   const fmi2CallbackFunctions *, fmi2Boolean, fmi2Boolean);
typedef void FreeInstanceT(fmi2Component);
typedef fmi2Status SetupExperimentT(fmi2Component, fmi2Boolean, fmi2Real, fmi2Real,
                                    fmi2Boolean, fmi2Real);
typedef fmi2Status ComponentOnlyT(fmi2Component); /* Enter/ExitInit, Terminate, Reset, Cancel */
typedef fmi2Status GetRealT(fmi2Component, const fmi2ValueReference[], size_t, fmi2Real[]);
typedef fmi2Status GetIntegerT(fmi2Component, const fmi2ValueReference[], size_t, fmi2Integer[]);
typedef fmi2Status GetBooleanT(fmi2Component, const fmi2ValueReference[], size_t, fmi2Boolean[]);
typedef fmi2Status GetStringT(fmi2Component, const fmi2ValueReference[], size_t, fmi2String[]);
typedef fmi2Status SetRealT(fmi2Component, const fmi2ValueReference[], size_t, const fmi2Real[]);
typedef fmi2Status SetIntegerT(fmi2Component, const fmi2ValueReference[], size_t,
                               const fmi2Integer[]);
typedef fmi2Status SetBooleanT(fmi2Component, const fmi2ValueReference[], size_t,
                               const fmi2Boolean[]);
typedef fmi2Status SetStringT(fmi2Component, const fmi2ValueReference[], size_t,
                              const fmi2String[]);
typedef fmi2Status GetFMUstateT(fmi2Component, fmi2FMUstate *);
typedef fmi2Status SetFMUstateT(fmi2Component, fmi2FMUstate);
typedef fmi2Status FreeFMUstateT(fmi2Component, fmi2FMUstate *);
typedef fmi2Status SerializedFMUstateSizeT(fmi2Component, fmi2FMUstate, size_t *);
typedef fmi2Status SerializeFMUstateT(fmi2Component, fmi2FMUstate, fmi2Byte[], size_t);
typedef fmi2Status DeSerializeFMUstateT(fmi2Component, const fmi2Byte[], size_t,
                                        fmi2FMUstate *);
typedef fmi2Status GetDirectionalDerivativeT(fmi2Component, const fmi2ValueReference[], size_t,
                                             const fmi2ValueReference[], size_t,
                                             const fmi2Real[], fmi2Real[]);
typedef fmi2Status SetRealInputDerivativesT(fmi2Component, const fmi2ValueReference[], size_t,
                                            const fmi2Integer[], const fmi2Real[]);
typedef fmi2Status GetRealOutputDerivativesT(fmi2Component, const fmi2ValueReference[], size_t,
                                             const fmi2Integer[], fmi2Real[]);
typedef fmi2Status DoStepT(fmi2Component, fmi2Real, fmi2Real, fmi2Boolean);
typedef fmi2Status GetStatusT(fmi2Component, const fmi2StatusKind, fmi2Status *);
typedef fmi2Status GetRealStatusT(fmi2Component, const fmi2StatusKind, fmi2Real *);
typedef fmi2Status GetIntegerStatusT(fmi2Component, const fmi2StatusKind, fmi2Integer *);
typedef fmi2Status GetBooleanStatusT(fmi2Component, const fmi2StatusKind, fmi2Boolean *);
typedef fmi2Status GetStringStatusT(fmi2Component, const fmi2StatusKind, fmi2String *);

/* The inner library's functions: one table per instance, filled by load_api(). */
typedef struct {
    SetDebugLoggingT *SetDebugLogging;
    InstantiateT *Instantiate;
    FreeInstanceT *FreeInstance;
    SetupExperimentT *SetupExperiment;
    ComponentOnlyT *EnterInitializationMode;
    ComponentOnlyT *ExitInitializationMode;
    ComponentOnlyT *Terminate;
    ComponentOnlyT *Reset;
    GetRealT *GetReal;
    GetIntegerT *GetInteger;
    GetBooleanT *GetBoolean;
    GetStringT *GetString;
    SetRealT *SetReal;
    SetIntegerT *SetInteger;
    SetBooleanT *SetBoolean;
    SetStringT *SetString;
    GetFMUstateT *GetFMUstate;
    SetFMUstateT *SetFMUstate;
    FreeFMUstateT *FreeFMUstate;
    SerializedFMUstateSizeT *SerializedFMUstateSize;
    SerializeFMUstateT *SerializeFMUstate;
    DeSerializeFMUstateT *DeSerializeFMUstate;
    GetDirectionalDerivativeT *GetDirectionalDerivative;
    SetRealInputDerivativesT *SetRealInputDerivatives;
    GetRealOutputDerivativesT *GetRealOutputDerivatives;
    DoStepT *DoStep;
    ComponentOnlyT *CancelStep;
    GetStatusT *GetStatus;
    GetRealStatusT *GetRealStatus;
    GetIntegerStatusT *GetIntegerStatus;
    GetBooleanStatusT *GetBooleanStatus;
    GetStringStatusT *GetStringStatus;
} InnerApi;

/* What the host holds as fmi2Component. */
typedef struct {
    fmi2Component inner;
    InnerApi api;
} Shim;

/* Any static object of this library: dladdr on its address names this file. */
static const char shim_anchor = 0;

/* dlopen pythonfmu-export.so from this library's folder; NULL (and why in `why`) on failure. */
static void *open_inner_library(char *why, size_t why_size)
{
    Dl_info self;
    if (!dladdr(&shim_anchor, &self) || !self.dli_fname) {
        snprintf(why, why_size, "cannot locate the FMU's binary (dladdr failed)");
        return NULL;
    }
    const char *slash = strrchr(self.dli_fname, '/');
    size_t folder = slash ? (size_t)(slash - self.dli_fname) + 1 : 0;
    size_t size = folder + sizeof(INNER_LIBRARY);
    char *path = malloc(size);
    if (!path) {
        snprintf(why, why_size, "out of memory");
        return NULL;
    }
    memcpy(path, self.dli_fname, folder);
    memcpy(path + folder, INNER_LIBRARY, sizeof(INNER_LIBRARY));
    /* Never dlclosed (see the top of this file); dlopen of the same path only counts up. */
    void *library = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!library) {
        const char *error = dlerror();
        snprintf(why, why_size, "cannot load %s: %s", path, error ? error : "unknown error");
    }
    free(path);
    return library;
}

/* Resolve every function into `api`; 0 on success, else the name of the missing one. */
static const char *load_api(void *library, InnerApi *api)
{
#define RESOLVE(name)                                                    \
    do {                                                                 \
        *(void **)(&api->name) = dlsym(library, "fmi2" #name);           \
        if (!api->name)                                                  \
            return "fmi2" #name;                                         \
    } while (0)
    RESOLVE(SetDebugLogging);
    RESOLVE(Instantiate);
    RESOLVE(FreeInstance);
    RESOLVE(SetupExperiment);
    RESOLVE(EnterInitializationMode);
    RESOLVE(ExitInitializationMode);
    RESOLVE(Terminate);
    RESOLVE(Reset);
    RESOLVE(GetReal);
    RESOLVE(GetInteger);
    RESOLVE(GetBoolean);
    RESOLVE(GetString);
    RESOLVE(SetReal);
    RESOLVE(SetInteger);
    RESOLVE(SetBoolean);
    RESOLVE(SetString);
    RESOLVE(GetFMUstate);
    RESOLVE(SetFMUstate);
    RESOLVE(FreeFMUstate);
    RESOLVE(SerializedFMUstateSize);
    RESOLVE(SerializeFMUstate);
    RESOLVE(DeSerializeFMUstate);
    RESOLVE(GetDirectionalDerivative);
    RESOLVE(SetRealInputDerivatives);
    RESOLVE(GetRealOutputDerivatives);
    RESOLVE(DoStep);
    RESOLVE(CancelStep);
    RESOLVE(GetStatus);
    RESOLVE(GetRealStatus);
    RESOLVE(GetIntegerStatus);
    RESOLVE(GetBooleanStatus);
    RESOLVE(GetStringStatus);
#undef RESOLVE
    return NULL;
}

/* Report a failure of the shim itself through the host's logger. The message is passed as
 * the (printf-style) format with any '%' doubled: hosts that do not expand the format, such
 * as Python ones, then still show the text itself. */
static void log_error(const fmi2CallbackFunctions *callbacks, fmi2String instance_name,
                      const char *message)
{
    char format[8192];
    size_t n = 0;
    if (!callbacks || !callbacks->logger)
        return;
    for (const char *p = message; *p && n + 2 < sizeof format; ++p) {
        if (*p == '%')
            format[n++] = '%';
        format[n++] = *p;
    }
    format[n] = '\0';
    callbacks->logger(callbacks->componentEnvironment, instance_name, fmi2Error,
                      "logStatusError", format);
}

/* The status to return after a call that may have rejected parameters or failed a step. */
static fmi2Status with_error_flag(Shim *s, fmi2Status status)
{
    if (status != fmi2OK && status != fmi2Warning && status != fmi2Discard)
        return status;
    const fmi2ValueReference vr = ERROR_FLAG_VR;
    fmi2Boolean flag = fmi2False;
    fmi2Status read = s->api.GetBoolean(s->inner, &vr, 1, &flag);
    if (read != fmi2OK && read != fmi2Warning)
        return read > status ? read : status;
    return flag ? fmi2Error : status;
}

/* The inner library's version of a component-less function, or `fallback`. */
static const char *inner_string(const char *symbol, const char *fallback)
{
    char why[16];
    void *library = open_inner_library(why, sizeof why);
    const char *(*fn)(void) = NULL;
    if (library)
        *(void **)(&fn) = dlsym(library, symbol);
    return fn ? fn() : fallback;
}

#define SHIM_OR_ERROR(c)            \
    Shim *s = (Shim *)(c);          \
    if (!s)                         \
        return fmi2Error

/* ---- The FMI 2.0 co-simulation API ---------------------------------------------------- */

const char *fmi2GetTypesPlatform(void) { return inner_string("fmi2GetTypesPlatform", "default"); }

const char *fmi2GetVersion(void) { return inner_string("fmi2GetVersion", "2.0"); }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn)
{
    char why[4096];
    void *library = open_inner_library(why, sizeof why);
    if (!library) {
        log_error(functions, instanceName, why);
        return NULL;
    }
    Shim *s = calloc(1, sizeof *s);
    if (!s) {
        log_error(functions, instanceName, "out of memory");
        return NULL;
    }
    const char *missing = load_api(library, &s->api);
    if (missing) {
        snprintf(why, sizeof why, "%s lacks %s", INNER_LIBRARY, missing);
        log_error(functions, instanceName, why);
        free(s);
        return NULL;
    }
    s->inner = s->api.Instantiate(instanceName, fmuType, fmuGUID, fmuResourceLocation,
                                  functions, visible, loggingOn);
    if (!s->inner) { /* the inner library has logged why */
        free(s);
        return NULL;
    }
    return s;
}

void fmi2FreeInstance(fmi2Component c)
{
    Shim *s = (Shim *)c;
    if (!s)
        return;
    s->api.FreeInstance(s->inner);
    free(s);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    SHIM_OR_ERROR(c);
    return s->api.SetDebugLogging(s->inner, loggingOn, nCategories, categories);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    SHIM_OR_ERROR(c);
    return s->api.SetupExperiment(s->inner, toleranceDefined, tolerance, startTime,
                                  stopTimeDefined, stopTime);
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    SHIM_OR_ERROR(c);
    return with_error_flag(s, s->api.EnterInitializationMode(s->inner));
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    SHIM_OR_ERROR(c);
    return with_error_flag(s, s->api.ExitInitializationMode(s->inner));
}

fmi2Status fmi2Terminate(fmi2Component c)
{
    SHIM_OR_ERROR(c);
    return s->api.Terminate(s->inner);
}

fmi2Status fmi2Reset(fmi2Component c)
{
    SHIM_OR_ERROR(c);
    return s->api.Reset(s->inner);
}

/* Get/Set of variable values: plain forwarding, one definition per FMI type. */
#define FORWARD_VALUES(Type)                                                              \
    fmi2Status fmi2Get##Type(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, \
                             fmi2##Type value[])                                        \
    {                                                                                   \
        SHIM_OR_ERROR(c);                                                               \
        return s->api.Get##Type(s->inner, vr, nvr, value);                              \
    }                                                                                   \
    fmi2Status fmi2Set##Type(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, \
                             const fmi2##Type value[])                                  \
    {                                                                                   \
        SHIM_OR_ERROR(c);                                                               \
        return s->api.Set##Type(s->inner, vr, nvr, value);                              \
    }

FORWARD_VALUES(Real)
FORWARD_VALUES(Integer)
FORWARD_VALUES(Boolean)
FORWARD_VALUES(String)

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    SHIM_OR_ERROR(c);
    return s->api.GetFMUstate(s->inner, FMUstate);
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)
{
    SHIM_OR_ERROR(c);
    return s->api.SetFMUstate(s->inner, FMUstate);
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    SHIM_OR_ERROR(c);
    return s->api.FreeFMUstate(s->inner, FMUstate);
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size)
{
    SHIM_OR_ERROR(c);
    return s->api.SerializedFMUstateSize(s->inner, FMUstate, size);
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate,
                                 fmi2Byte serializedState[], size_t size)
{
    SHIM_OR_ERROR(c);
    return s->api.SerializeFMUstate(s->inner, FMUstate, serializedState, size);
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[],
                                   size_t size, fmi2FMUstate *FMUstate)
{
    SHIM_OR_ERROR(c);
    return s->api.DeSerializeFMUstate(s->inner, serializedState, size, FMUstate);
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c,
                                        const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[])
{
    SHIM_OR_ERROR(c);
    return s->api.GetDirectionalDerivative(s->inner, vUnknown_ref, nUnknown, vKnown_ref, nKnown,
                                           dvKnown, dvUnknown);
}

/* Input and output derivatives (pythonfmu has none): forwarded to the inner fmi2SetReal /
 * fmi2GetReal with the value reference encoded as vr + order * DERIVATIVE_VR_STRIDE (order
 * 1..14; 15 for any other), which the slave decodes (piezofmu/fmi/derivatives.py) and
 * rejects, through error_flag, where it has no such derivative. */
#define DERIVATIVE_VR_STRIDE (1u << 28)
#define DERIVATIVE_MAX_ORDER 14

static fmi2Status encode_derivatives(const fmi2ValueReference vr[], size_t nvr,
                                     const fmi2Integer order[], fmi2ValueReference *encoded)
{
    for (size_t i = 0; i < nvr; ++i) {
        if (vr[i] >= DERIVATIVE_VR_STRIDE)
            return fmi2Error;
        fmi2Integer n = order[i];
        unsigned int code = (n >= 1 && n <= DERIVATIVE_MAX_ORDER) ? (unsigned int)n
                                                                  : DERIVATIVE_MAX_ORDER + 1;
        encoded[i] = vr[i] + code * DERIVATIVE_VR_STRIDE;
    }
    return fmi2OK;
}

/* Encode, forward to the inner fmi2SetReal (set) or fmi2GetReal (get), check error_flag.
 * `value` is only read when setting (the const is dropped to share this code). */
static fmi2Status forward_derivatives(Shim *s, const fmi2ValueReference vr[], size_t nvr,
                                      const fmi2Integer order[], fmi2Real value[], int set)
{
    if (nvr == 0)
        return fmi2OK;
    fmi2ValueReference *encoded = malloc(nvr * sizeof *encoded);
    if (!encoded || encode_derivatives(vr, nvr, order, encoded) != fmi2OK) {
        free(encoded);
        return fmi2Error;
    }
    fmi2Status status = set ? s->api.SetReal(s->inner, encoded, nvr, value)
                            : s->api.GetReal(s->inner, encoded, nvr, value);
    free(encoded);
    return with_error_flag(s, status);
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[])
{
    SHIM_OR_ERROR(c);
    return forward_derivatives(s, vr, nvr, order, (fmi2Real *)value, 1);
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[],
                                        fmi2Real value[])
{
    SHIM_OR_ERROR(c);
    return forward_derivatives(s, vr, nvr, order, value, 0);
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    SHIM_OR_ERROR(c);
    return with_error_flag(s, s->api.DoStep(s->inner, currentCommunicationPoint,
                                            communicationStepSize,
                                            noSetFMUStatePriorToCurrentPoint));
}

fmi2Status fmi2CancelStep(fmi2Component c)
{
    SHIM_OR_ERROR(c);
    return s->api.CancelStep(s->inner);
}

/* Status inquiries: fmi2GetStatus, fmi2GetRealStatus, ... forwarded as they are. */
#define FORWARD_STATUS(Name, Type)                                                     \
    fmi2Status fmi2Get##Name(fmi2Component c, const fmi2StatusKind kind, Type *value) \
    {                                                                                  \
        SHIM_OR_ERROR(c);                                                              \
        return s->api.Get##Name(s->inner, kind, value);                                \
    }

FORWARD_STATUS(Status, fmi2Status)
FORWARD_STATUS(RealStatus, fmi2Real)
FORWARD_STATUS(IntegerStatus, fmi2Integer)
FORWARD_STATUS(BooleanStatus, fmi2Boolean)
FORWARD_STATUS(StringStatus, fmi2String)
