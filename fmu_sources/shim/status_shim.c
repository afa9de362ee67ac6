/*
 * status_shim.c - the Linux binary of the piezofmu FMUs: a thin layer over pythonfmu's.
 *
 * Why: pythonfmu 0.7 turns every Python exception into fmi2Fatal and has no way to return
 * fmi2Error. The slaves (piezofmu/fmi/slave_support.py) never raise: a call that FMI 2.0
 * forbids, a bad value or a rejected parameter is logged with status fmi2Error. This shim
 * returns fmi2Error for every call during which the FMU logged an error, and fixes what
 * pythonfmu's library gets wrong in a host:
 *
 *   - Errors are always seen: the inner library is instantiated with logging on (it drops
 *     every message otherwise), and the shim filters what reaches the host by the host's
 *     loggingOn and fmi2SetDebugLogging categories; messages of status fmi2Error or worse
 *     always reach it.
 *   - fmi2Fatal is final: after it (a Python exception, a bug) the shim answers fmi2Fatal
 *     itself. Where pythonfmu's library returned it, pythonfmu has freed the instance's
 *     Python objects and any further call would crash, so fmi2FreeInstance releases only
 *     the shim's part; after a fatal direct call the inner instance is intact and freed.
 *   - A saved state carries the two status inquiries the shim keeps (below): FMI 2.0 counts
 *     "FMU internal status information" in the state (2.1.8), and fmi2SetFMUstate makes
 *     the saved state the actual one, so after it fmi2LastSuccessfulTime and fmi2Terminated
 *     are what they were at fmi2GetFMUstate. The host's fmi2FMUstate is the shim's
 *     SavedState: the inner state (pythonfmu's, whichever path made it) and the two values.
 *   - Serialized states carry a header with the two values and the FMU's GUID: bytes of
 *     another FMU, or bytes that are no state, give fmi2Error at fmi2DeSerializeFMUstate.
 *   - fmi2GetReal without Python where it can: each instance has a table of published
 *     Real outputs (PublishedReals) that the slave writes into and marks valid
 *     (piezofmu/fmi/published.py); a read of valid entries alone, while the slave says
 *     reads may be served, is answered here with the values and fmi2OK, exactly what the
 *     slave would return (it logs nothing for such a read). Any other read goes to it.
 *   - fmi2DoStep, fmi2GetFMUstate, fmi2SetFMUstate and fmi2FreeFMUstate without pythonfmu's
 *     C++ where they can: the slave registers itself and its log queue while fmi2Instantiate
 *     or fmi2Reset runs (piezofmu_direct_calls, piezofmu/fmi/shim.py), and the shim then calls
 *     the slave's method by its interned name itself and delivers the queued messages, as
 *     pythonfmu's library does (its PySlaveInstance.cpp and fmi2.cpp, 0.7): the GIL held
 *     around the call, messages in order through the same logger, the same statuses, an
 *     exception escaping the method fmi2Fatal with pythonfmu's message. The shim keeps the
 *     time fmi2GetRealStatus(fmi2LastSuccessfulTime) and fmi2GetBooleanStatus(fmi2Terminated)
 *     report, for both paths, by pythonfmu's rule. Without a registration (a slave of another
 *     make, no Python C API in the process) every call goes to pythonfmu's library.
 *   - A beam's repeated doStep without Python: after a step of a length whose integrals it
 *     has made, a beam slave arms the shim (piezofmu_armed_step, piezofmu/fmi/beam_slave.py)
 *     with that length's P(h), its state and a program of terms (piezofmu/physics/terms.py),
 *     and the shim makes the doSteps of that length itself (armed_step), with the bits of the
 *     slave's own step, until any other call hands the state back to the slave first (a
 *     set of f_contact to the value held changes nothing: force_unchanged).
 *   - Clean process exit: pythonfmu's library keeps its interpreter guard in a static
 *     std::shared_ptr that both its C++ static destructor and its ELF destructor release,
 *     which is a double free at exit (glibc "corrupted double-linked list", exit 134). The
 *     shim registers an exit handler, after the inner library's static destructors, that
 *     calls its finalizePythonInterpreter() first, and pins itself (RTLD_NODELETE) so the
 *     handler stays registered when a host unloads the FMU's binary. In a host without
 *     Python, where the FMU started the interpreter, the handler flushes the streams and
 *     ends the process with the host's exit status instead: finalizing an interpreter that
 *     imported scipy crashes, and the exit handlers registered before the FMU was loaded
 *     and the libraries' destructors are then skipped.
 *
 * How: piezofmu/packaging/build.py puts this file, compiled, into binaries/linux64/
 * <modelIdentifier>.so and pythonfmu's own library next to it as binaries/linux64/
 * pythonfmu-export.so. On fmi2Instantiate the shim finds its own file (dladdr), dlopens
 * pythonfmu-export.so from the same folder (RTLD_NOW | RTLD_LOCAL), resolves every FMI 2.0
 * co-simulation function with dlsym and creates the inner component.
 *
 *   - The inner library is never dlclosed: it holds the Python interpreter's objects, and
 *     unloading and reloading it in one process crashes.
 *   - Each FMU (each extracted copy) has its own shim file and thus its own inner library,
 *     and the function table lives in each instance, so several instances of the same or of
 *     different FMUs coexist in one process.
 *   - Everything except the exported fmi2* functions, piezofmu_published_reals and
 *     piezofmu_direct_calls is
 *     static, and the shim locates itself with the address of a static object: if a host
 *     loads several of these FMUs with RTLD_GLOBAL, the shims' like-named exports cannot be
 *     mixed up (the slave looks its function up in its own shim's handle).
 *
 * The few FMI 2.0 types needed are declared below (same ABI as the standard's headers
 * fmi2TypesPlatform.h and fmi2FunctionTypes.h, which are not vendored here).
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <math.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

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
/* A serialized state: STATE_MAGIC, the bits of fmi2LastSuccessfulTime (16 hex digits), a
 * space, fmi2Terminated (0 or 1), a newline, the GUID, a newline, then the inner bytes. */
#define STATE_MAGIC "piezofmu FMU state 2 "
#define STATE_MAGIC_ANY "piezofmu FMU state " /* of any format (others are refused) */
#define STATUS_FIELDS 19                         /* "%016llx %d\n" */
#define MAX_CATEGORIES 16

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

/* Any static object of this library: dladdr on its address names this file. */
static const char shim_anchor = 0;

/* Which source this binary was built from (piezofmu/packaging/build.py checks it). */
#ifndef SHIM_SOURCE_SHA256
#define SHIM_SOURCE_SHA256 "unknown"
#endif
__attribute__((used)) static const char shim_source[] =
    "piezofmu status shim, source sha256 " SHIM_SOURCE_SHA256;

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


/* The Real outputs a slave publishes for the shim to serve (piezofmu/fmi/published.py
 * has the same layout): allocated by the shim, written by the slave through ctypes. */
typedef struct {
    int servable;            /* 0: every fmi2GetReal goes to the slave */
    unsigned int references; /* value references 0..references-1 have an entry in slot */
    unsigned int slots;
    int *slot;               /* value reference -> its slot, -1 if it is not published */
    fmi2Real *values;        /* by slot; `valid` follows it (the slave saves both at once) */
    unsigned char *valid;    /* by slot: 1 while values[slot] is what the slave returns */
} PublishedReals;


/* ---- Fixed-order products and the armed repeated step ------------------------------------
 *
 * Both the slave's Python step (through ctypes, piezofmu/physics/exact.py) and the shim's
 * armed step use lti_products, so a step has the same bits whichever of them made it:
 * every sum left to right, starting with its first product (numpy's dot, BLAS, does not
 * say its order). The slave never calls it, nor arms, with n > ARMED_MAX_N (fmi/shim.py). */
#define ARMED_MAX_N 16

typedef struct {
    int n, forms;                 /* state size, number of quadratic forms */
    const double *phi, *grams;    /* Phi (n x n) and the Gram stack (forms n x n), row-major */
    const double *y;              /* in: y at the start of the step */
    double *y1;                   /* out (if not NULL): Phi y */
    double *increments;           /* out (if grams): (G_f y) . y of each form */
} LtiCall;

static double dot_row(const double *row, const double *y, int n)
{
    double sum = row[0] * y[0];
    for (int j = 1; j < n; ++j)
        sum += row[j] * y[j];
    return sum;
}

static void lti_products(const LtiCall *c)
{
    int n = c->n;
    double product[ARMED_MAX_N];
    if (c->y1)
        for (int i = 0; i < n; ++i)
            c->y1[i] = dot_row(c->phi + i * n, c->y, n);
    if (c->grams)
        for (int f = 0; f < c->forms; ++f) {
            for (int i = 0; i < n; ++i)
                product[i] = dot_row(c->grams + (f * n + i) * n, c->y, n);
            c->increments[f] = dot_row(product, c->y, n);
        }
}

/* Exported: the slave's Python step calls it (ctypes, GIL held). */
__attribute__((visibility("default"))) void piezofmu_lti_products(const LtiCall *c)
{
    lti_products(c);
}

#define ARMED_MAX_FORMS 4
#define ARMED_MAX_ENTRIES 16
#define ARMED_MAX_TERMS 48

/* One term of a sum the slave describes (piezofmu/physics/terms.py, the one home of these
 * operations): 0: c w[i]; 1: c w[i] w[j]; 2: w[i] w[j] / c; 3: c. A sum is its terms
 * added left to right, from the first. */
typedef struct {
    int op, i, j;
    double c;
} Term;

/* A repeated step the slave has armed the shim with (piezofmu/fmi/shim.py has the same
 * layout, checked by piezofmu_layouts): the shim applies doSteps of length h itself until
 * any other call, which first hands the state back to the slave (its _armed_sync). Nothing
 * physical is written here: the matrices and every term are the slave's, which never arms
 * a model that exceeds the sizes below. */
typedef struct {
    int armed;                /* 1: doSteps of h are the shim's (the slave sets, shim clears) */
    int stepped;              /* the shim has stepped since the slave's last sync */
    int n, forms, force_index, generator_index, entries, outputs;
    double h, time, force, omega;
    const double *phi, *grams;          /* the slave keeps both arrays alive while armed */
    double y[ARMED_MAX_N];              /* y at the end of the last step (the slave's _y) */
    double ledger[ARMED_MAX_FORMS];     /* the ledger, by form */
    Term generator[2];                  /* y[generator_index + g] over [sin, cos](omega t) */
    Term motion[2];                     /* zb, zb' over [sin, cos](omega t) */
    int entry_terms[ARMED_MAX_ENTRIES]; /* the sums over w = [y1, zb, zb' (at t + h), sums] */
    Term terms[ARMED_MAX_TERMS];
    int output_entry[ARMED_MAX_ENTRIES], output_slot[ARMED_MAX_ENTRIES];  /* w index, slot */
    int ledger_slot[ARMED_MAX_FORMS];
    int force_vr;                       /* f_contact's value reference (-1: none) */
} Armed;

/* Exported: 1 if the slave's ctypes declarations (piezofmu/fmi/shim.py) have the sizes of
 * LtiCall, Term and Armed here; the slave uses neither the products nor the armed step
 * otherwise. */
__attribute__((visibility("default"))) int piezofmu_layouts(size_t lti_call, size_t term,
                                                            size_t armed)
{
    return lti_call == sizeof(LtiCall) && term == sizeof(Term) && armed == sizeof(Armed);
}

static double term_value(const Term *t, const double *w)
{
    switch (t->op) {
    case 0: return t->c * w[t->i];
    case 1: return t->c * w[t->i] * w[t->j];
    case 2: return w[t->i] * w[t->j] / t->c;
    default: return t->c;
    }
}

static double terms_sum(const Term *t, int count, const double *w)
{
    double sum = term_value(t, w);
    for (int k = 1; k < count; ++k)
        sum += term_value(t + k, w);
    return sum;
}

/* What the host holds as fmi2Component. */
typedef struct {
    fmi2Component inner;
    PublishedReals *published;   /* NULL until the slave asks for it (piezofmu_published_reals) */
    void *slave;                 /* the slave (a PyObject, owned) and its log queue (a list, */
    void *log_queue;             /* owned) while registered (piezofmu_direct_calls), else NULL */
    double last_successful_time; /* what pythonfmu's fmi2GetRealStatus and fmi2GetBoolean- */
    int terminated;              /* Status report: its rule, kept here for both paths */
    InnerApi api;
    fmi2CallbackFunctions host;  /* the host's callbacks (the struct may not outlive us) */
    fmi2CallbackFunctions own;   /* what the inner library gets: our logger, env = this */
    char name[256];              /* instance name and GUID, for messages and state headers */
    char guid[128];
    int logging_on;              /* the host's debug logging and its categories */
    size_t n_categories;
    char categories[MAX_CATEGORIES][64];
    int errors;                  /* messages of status >= fmi2Error during the current call */
    int fatal;                   /* fmi2Fatal was returned: every later call returns it */
    int inner_gone;              /* the inner instance returned fmi2Fatal: it is gone */
    Armed armed;                 /* a repeated step the slave armed */
} Shim;

/* The inner library's messages: count errors, pass on what the host asked for. pythonfmu
 * passes the message as the format with no arguments; it is forwarded the same way. */
static void shim_logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                        fmi2String category, fmi2String message, ...)
{
    Shim *s = (Shim *)env;
    int wanted = status >= fmi2Error;
    if (status >= fmi2Error)
        s->errors++;
    if (!wanted && s->logging_on) {
        wanted = s->n_categories == 0;
        for (size_t i = 0; i < s->n_categories && !wanted; ++i)
            wanted = category && strcmp(category, s->categories[i]) == 0;
    }
    if (wanted && s->host.logger)
        s->host.logger(s->host.componentEnvironment, instance, status, category, message);
}

/* Log a message of the shim itself. The message is passed as the (printf-style) format
 * with any '%' doubled: hosts that do not expand the format, such as Python ones, then
 * still show the text itself. */
static void log_to(const fmi2CallbackFunctions *callbacks, fmi2String instance_name,
                   fmi2Status status, const char *message)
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
    callbacks->logger(callbacks->componentEnvironment, instance_name, status,
                      status >= fmi2Error ? "logStatusError" : "logAll", format);
}

static fmi2Status shim_error(Shim *s, const char *message)
{
    log_to(&s->host, s->name, fmi2Error, message);
    return fmi2Error;
}

/* The status of a forwarded call: fmi2Error if the FMU logged an error during it. */
static fmi2Status finish(Shim *s, fmi2Status status)
{
    if (status == fmi2Fatal && !s->fatal) /* the inner library's (direct calls set it) */
        s->fatal = s->inner_gone = 1;
    if (s->errors && status < fmi2Error)
        status = fmi2Error;
    s->errors = 0;
    return status;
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

/* ---- Process exit ------------------------------------------------------------------------ */

static void (*finalize_inner)(void) = NULL;
static int python_started_here = -1; /* 1: a host without Python; the FMU started it */

/* Runs before the inner library's static destructors (registered later than them). */
static void finalize_at_exit(int status, void *unused)
{
    (void)unused;
    if (python_started_here == 1) {
        /* Py_Finalize of an interpreter that has imported scipy crashes (use after free in
         * scipy's _uarray teardown): flush the Python and C streams and leave with the
         * host's status instead of finalizing. */
        int (*ensure)(void) = NULL;
        void (*release)(int) = NULL;
        int (*run)(const char *) = NULL;
        *(void **)(&ensure) = dlsym(RTLD_DEFAULT, "PyGILState_Ensure");
        *(void **)(&release) = dlsym(RTLD_DEFAULT, "PyGILState_Release");
        *(void **)(&run) = dlsym(RTLD_DEFAULT, "PyRun_SimpleString");
        if (ensure && release && run) {
            int gil = ensure();
            run("import sys\nfor s in (sys.stdout, sys.stderr):\n    s and s.flush()\n");
            release(gil);
        }
        fflush(NULL);
        _exit(status);
    }
    if (finalize_inner)
        finalize_inner();
}

/* Once per loaded shim, before its first inner instance and after the inner library is
 * loaded (so that on_exit runs the handler before the inner library's static destructors). */
static void prepare_exit(void *library)
{
    Dl_info self;
    if (finalize_inner)
        return;
    *(void **)(&finalize_inner) = dlsym(library, "finalizePythonInterpreter");
    if (!finalize_inner)
        return;
    int (*initialized)(void) = NULL;
    *(void **)(&initialized) = dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    if (python_started_here < 0)
        python_started_here = initialized && !initialized();
    if (dladdr(&shim_anchor, &self) && self.dli_fname)
        dlopen(self.dli_fname, RTLD_NOW | RTLD_NOLOAD | RTLD_NODELETE);
    on_exit(finalize_at_exit, NULL);
}

/* ---- Published Real outputs ------------------------------------------------------------ */

/* The instance whose inner fmi2Instantiate or fmi2Reset runs on this thread: the slave's
 * constructor runs inside it and asks for its table. */
static __thread Shim *instantiating = NULL;

/* The table of the instance being instantiated (or reset), for `references` value
 * references and `slots` published outputs, all invalid and not servable, every slot -1;
 * NULL outside fmi2Instantiate/fmi2Reset or out of memory (the slave then serves every
 * read itself). Exported: the slave calls it through ctypes. */
__attribute__((visibility("default"))) PublishedReals *
piezofmu_published_reals(unsigned int references, unsigned int slots)
{
    Shim *s = instantiating;
    if (!s)
        return NULL;
    PublishedReals *p = s->published;
    if (!p || p->references != references || p->slots != slots) {
        free(p);
        /* the doubles first (aligned), the validity bytes, then the ints (aligned up) */
        size_t ints = (slots * (sizeof(fmi2Real) + 1) + sizeof(int) - 1) / sizeof(int);
        s->published = p = calloc(1, sizeof *p + (ints + references) * sizeof(int));
        if (!p)
            return NULL;
        p->references = references;
        p->slots = slots;
        p->values = (fmi2Real *)(p + 1);
        p->valid = (unsigned char *)(p->values + slots);
        p->slot = (int *)(p->values) + ints;
    }
    p->servable = 0;
    memset(p->valid, 0, slots);
    for (unsigned int i = 0; i < references; ++i)
        p->slot[i] = -1;
    return p;
}

/* Answer fmi2GetReal from the published values if every one asked is valid: 1 if done. */
static int serve_reals(const Shim *s, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[])
{
    const PublishedReals *p = s->published;
    if (!p || !p->servable)
        return 0;
    for (size_t i = 0; i < nvr; ++i) {
        if (vr[i] >= p->references)
            return 0;
        int slot = p->slot[vr[i]];
        if (slot < 0 || !p->valid[slot])
            return 0;
    }
    for (size_t i = 0; i < nvr; ++i)
        value[i] = p->values[p->slot[vr[i]]];
    return 1;
}

/* ---- Direct calls into the slave --------------------------------------------------------- */

/* The functions of Python's C API the direct calls use (functions only, no macros, so no
 * object layout is assumed), resolved in the process on the first registration: the slave
 * registers from Python, so they are there; if one is missing nothing is registered. */
typedef void *PyObj;
static struct {
    int (*GILState_Ensure)(void);
    void (*GILState_Release)(int);
    void (*IncRef)(PyObj);
    void (*DecRef)(PyObj); /* Py_XDECREF: NULL is ignored */
    PyObj (*Float_FromDouble)(double);
    PyObj (*Object_CallMethodObjArgs)(PyObj, PyObj, ...);
    int (*Object_IsTrue)(PyObj);
    PyObj (*Object_GetAttr)(PyObj, PyObj);
    PyObj (*Object_Repr)(PyObj);
    PyObj (*Unicode_InternFromString)(const char *);
    PyObj (*Unicode_AsEncodedString)(PyObj, const char *, const char *);
    char *(*Bytes_AsString)(PyObj);
    long (*Long_AsLong)(PyObj);
    ssize_t (*List_Size)(PyObj);
    PyObj (*List_GetItem)(PyObj, ssize_t);
    int (*List_SetSlice)(PyObj, ssize_t, ssize_t, PyObj);
    void (*Err_Fetch)(PyObj *, PyObj *, PyObj *);
    void (*Err_Clear)(void);
    PyObj None;
    /* the process's libm sin and cos, which Python's math.sin and math.cos call: the armed
       step's generator has their bits (and the shim needs no libm of its own) */
    double (*sin)(double);
    double (*cos)(double);
    /* interned names: the slave's methods and a log message's attributes (pythonfmu's) */
    PyObj do_step, get_fmu_state, set_fmu_state, msg, category, status, armed_sync;
    int resolved; /* 1: all there, -1: not, 0: not tried yet */
} py;

/* Resolve `py` (with the GIL held); 1 if the direct calls can be made. */
static int python_api(void)
{
    if (py.resolved)
        return py.resolved > 0;
    py.resolved = -1;
#define PY(field, symbol)                                                \
    do {                                                                 \
        *(void **)(&py.field) = dlsym(RTLD_DEFAULT, symbol);             \
        if (!py.field)                                                   \
            return 0;                                                    \
    } while (0)
    PY(GILState_Ensure, "PyGILState_Ensure");
    PY(GILState_Release, "PyGILState_Release");
    PY(IncRef, "Py_IncRef");
    PY(DecRef, "Py_DecRef");
    PY(Float_FromDouble, "PyFloat_FromDouble");
    PY(Object_CallMethodObjArgs, "PyObject_CallMethodObjArgs");
    PY(Object_IsTrue, "PyObject_IsTrue");
    PY(Object_GetAttr, "PyObject_GetAttr");
    PY(Object_Repr, "PyObject_Repr");
    PY(Unicode_InternFromString, "PyUnicode_InternFromString");
    PY(Unicode_AsEncodedString, "PyUnicode_AsEncodedString");
    PY(Bytes_AsString, "PyBytes_AsString");
    PY(Long_AsLong, "PyLong_AsLong");
    PY(List_Size, "PyList_Size");
    PY(List_GetItem, "PyList_GetItem");
    PY(List_SetSlice, "PyList_SetSlice");
    PY(Err_Fetch, "PyErr_Fetch");
    PY(Err_Clear, "PyErr_Clear");
    PY(None, "_Py_NoneStruct");
    PY(sin, "sin");
    PY(cos, "cos");
#undef PY
    PyObj *names[] = {&py.do_step, &py.get_fmu_state, &py.set_fmu_state, &py.msg,
                      &py.category, &py.status, &py.armed_sync};
    const char *texts[] = {"do_step", "_get_fmu_state", "_set_fmu_state", "msg", "category",
                           "status", "_armed_sync"};
    for (size_t i = 0; i < sizeof names / sizeof *names; ++i)
        if (!(*names[i] = py.Unicode_InternFromString(texts[i])))
            return 0; /* kept for the process: interned names live that long anyway */
    py.resolved = 1;
    return 1;
}

/* Register `slave` (the Python slave object being constructed) and its log queue (a list)
 * for the direct calls of the instance being instantiated or reset; 1 if registered.
 * Exported: the slave calls it through ctypes, with the GIL held (ctypes.PyDLL). */
__attribute__((visibility("default"))) int piezofmu_direct_calls(PyObj slave, PyObj log_queue)
{
    Shim *s = instantiating;
    if (!s || !slave || !log_queue || !python_api())
        return 0;
    py.IncRef(slave);
    py.IncRef(log_queue);
    py.DecRef(s->slave);
    py.DecRef(s->log_queue);
    s->slave = slave;
    s->log_queue = log_queue;
    return 1;
}

/* Drop the registration (the slave is being replaced or freed). */
static void unregister_direct(Shim *s)
{
    if (!s->slave)
        return;
    int gil = py.GILState_Ensure();
    py.DecRef(s->slave);
    py.DecRef(s->log_queue);
    py.GILState_Release(gil);
    s->slave = s->log_queue = NULL;
}

/* The messages the slave queued, through the logger in their order, and the queue emptied:
 * pythonfmu's clearLogBuffer (a category of None or "" is passed as NULL). GIL held. */
static void deliver_messages(Shim *s)
{
    ssize_t n = py.List_Size(s->log_queue);
    for (ssize_t i = 0; i < n; ++i) {
        PyObj message = py.List_GetItem(s->log_queue, i); /* borrowed */
        PyObj text = py.Object_GetAttr(message, py.msg);
        PyObj category = py.Object_GetAttr(message, py.category);
        PyObj status = py.Object_GetAttr(message, py.status);
        PyObj text_bytes = text ? py.Unicode_AsEncodedString(text, "utf-8", NULL) : NULL;
        PyObj category_bytes = category && category != py.None
                                   ? py.Unicode_AsEncodedString(category, "utf-8", NULL)
                                   : NULL;
        fmi2Status level = status ? (fmi2Status)py.Long_AsLong(status) : fmi2Error;
        const char *category_text = category_bytes ? py.Bytes_AsString(category_bytes) : NULL;
        if (!status || !text_bytes || (category != py.None && !category_bytes))
            py.Err_Clear(); /* not a message as pythonfmu's Fmi2Slave.log makes them */
        shim_logger(s, s->name, level, category_text && *category_text ? category_text : NULL,
                    text_bytes ? py.Bytes_AsString(text_bytes) : "");
        py.DecRef(text_bytes);
        py.DecRef(category_bytes);
        py.DecRef(text);
        py.DecRef(category);
        py.DecRef(status);
    }
    if (n > 0)
        py.List_SetSlice(s->log_queue, 0, n, NULL);
}

/* The slave's method `name` with the arguments `a`, `b` (NULL: fewer), as pythonfmu calls
 * it, GIL held: its result (a new reference), the queued messages delivered. If an
 * exception escapes: NULL, the messages delivered, the shim fatal and `*fatal` pythonfmu's
 * message for it ("Fatal py exception encountered: <what>\n<repr>", malloc'd) for the caller
 * to log once the GIL is released, as pythonfmu does. */
static PyObj call_slave(Shim *s, PyObj name, const char *what, PyObj a, PyObj b, char **fatal)
{
    PyObj result = py.Object_CallMethodObjArgs(s->slave, name, a, b, NULL);
    if (result) {
        deliver_messages(s);
        return result;
    }
    PyObj type = NULL, value = NULL, traceback = NULL;
    py.Err_Fetch(&type, &value, &traceback);
    deliver_messages(s);
    PyObj repr = value ? py.Object_Repr(value) : NULL;
    PyObj bytes = repr ? py.Unicode_AsEncodedString(repr, "utf-8", NULL) : NULL;
    const char *reason = bytes ? py.Bytes_AsString(bytes) : "unknown error";
    const char *head = "Fatal py exception encountered: ";
    size_t size = strlen(head) + strlen(what) + strlen(reason) + 2;
    if ((*fatal = malloc(size)))
        snprintf(*fatal, size, "%s%s\n%s", head, what, reason);
    py.Err_Clear();
    py.DecRef(bytes);
    py.DecRef(repr);
    py.DecRef(type);
    py.DecRef(value);
    py.DecRef(traceback);
    s->fatal = 1; /* the inner instance is intact: fmi2FreeInstance frees it */
    return NULL;
}

/* After a direct call, the GIL released: fmi2Fatal with its message if it failed. */
static fmi2Status direct_status(Shim *s, char *fatal, fmi2Status status)
{
    if (!s->fatal)
        return status;
    shim_logger(s, s->name, fmi2Fatal, NULL, fatal ? fatal : "Fatal py exception encountered");
    free(fatal);
    return fmi2Fatal;
}

/* pythonfmu's fmi2DoStep: fmi2OK if do_step returned true, fmi2Discard if not. */
static fmi2Status direct_step(Shim *s, fmi2Real time, fmi2Real step)
{
    char *fatal = NULL;
    fmi2Status status = fmi2OK;
    int gil = py.GILState_Ensure();
    PyObj t = py.Float_FromDouble(time), h = py.Float_FromDouble(step);
    PyObj result = call_slave(s, py.do_step, "[doStep] PyObject_CallMethod", t, h, &fatal);
    if (result)
        status = py.Object_IsTrue(result) ? fmi2OK : fmi2Discard; /* its bool cast */
    py.DecRef(result);
    py.DecRef(t);
    py.DecRef(h);
    py.GILState_Release(gil);
    return direct_status(s, fatal, status);
}

/* pythonfmu's fmi2GetFMUstate: the state is what _get_fmu_state returns. */
static fmi2Status direct_get_state(Shim *s, fmi2FMUstate *state)
{
    char *fatal = NULL;
    int gil = py.GILState_Ensure();
    PyObj result = call_slave(s, py.get_fmu_state, "[_get_fmu_state] PyObject_CallMethod",
                              NULL, NULL, &fatal);
    if (result)
        *state = result;
    py.GILState_Release(gil);
    return direct_status(s, fatal, fmi2OK);
}

/* pythonfmu's fmi2SetFMUstate. */
static fmi2Status direct_set_state(Shim *s, fmi2FMUstate state)
{
    char *fatal = NULL;
    int gil = py.GILState_Ensure();
    py.DecRef(call_slave(s, py.set_fmu_state, "[_set_fmu_state] PyObject_CallMethod", state,
                         NULL, &fatal));
    py.GILState_Release(gil);
    return direct_status(s, fatal, fmi2OK);
}

/* pythonfmu's fmi2FreeFMUstate: its states are Python objects (one reference each). */
static void direct_free_state(fmi2FMUstate state)
{
    int gil = py.GILState_Ensure();
    py.DecRef(state);
    py.GILState_Release(gil);
}


/* ---- The armed repeated step ------------------------------------------------------------ */

/* The armed struct of the instance being instantiated (or reset), disarmed; NULL outside
 * fmi2Instantiate/fmi2Reset. Exported: the slave calls it through ctypes. */
__attribute__((visibility("default"))) Armed *piezofmu_armed_step(void)
{
    Shim *s = instantiating;
    if (!s)
        return NULL;
    s->armed.armed = s->armed.stepped = 0;
    return &s->armed;
}

/* The slave's step of the armed length from `time` (the master's clock), as the slave's
 * advance makes it: y[F] = force, the generator from [sin, cos](omega time), y1 = Phi y,
 * the ledger += its increments, the outputs at time + h into the table. */
static void armed_step(Shim *s, double time)
{
    Armed *a = &s->armed;
    int n = a->n;
    double y[ARMED_MAX_N], w[ARMED_MAX_N + 2 + ARMED_MAX_ENTRIES], wave[2], increments[ARMED_MAX_FORMS];
    memcpy(y, a->y, n * sizeof *y);
    y[a->force_index] = a->force;
    wave[0] = py.sin(a->omega * time);
    wave[1] = py.cos(a->omega * time);
    y[a->generator_index] = term_value(&a->generator[0], wave);
    y[a->generator_index + 1] = term_value(&a->generator[1], wave);
    LtiCall call = {n, a->forms, a->phi, a->grams, y, a->y, increments};
    lti_products(&call);
    for (int f = 0; f < a->forms; ++f)
        a->ledger[f] += increments[f];
    a->time = time + a->h;
    a->stepped = 1;
    memcpy(w, a->y, n * sizeof *w);
    wave[0] = py.sin(a->omega * a->time);
    wave[1] = py.cos(a->omega * a->time);
    w[n] = term_value(&a->motion[0], wave);
    w[n + 1] = term_value(&a->motion[1], wave);
    const Term *t = a->terms;
    for (int e = 0; e < a->entries; t += a->entry_terms[e++])
        w[n + 2 + e] = terms_sum(t, a->entry_terms[e], w);
    fmi2Real *values = s->published->values;
    for (int o = 0; o < a->outputs; ++o)
        values[a->output_slot[o]] = w[a->output_entry[o]];
    for (int f = 0; f < a->forms; ++f)
        if (a->ledger_slot[f] >= 0)
            values[a->ledger_slot[f]] = a->ledger[f];
}

/* Before any call but an armed doStep and a served read: the shim's steps handed back to
 * the slave (one Python call, only if it stepped), and disarmed unless `keep` (a call that
 * reads only). fmi2Fatal if the slave's _armed_sync raised. */
static fmi2Status hand_back(Shim *s, int keep)
{
    Armed *a = &s->armed;
    fmi2Status status = fmi2OK;
    if (a->stepped) {
        char *fatal = NULL;
        int gil = py.GILState_Ensure();
        py.DecRef(call_slave(s, py.armed_sync, "[_armed_sync] PyObject_CallMethod", NULL,
                             NULL, &fatal));
        py.GILState_Release(gil);
        status = direct_status(s, fatal, fmi2OK);
        a->stepped = 0;
    }
    if (!keep)
        a->armed = 0;
    return status;
}

/* A call on a component: the shim, or fmi2Error for NULL and fmi2Fatal after fmi2Fatal. */
#define SHIM_OR_ERROR(c)            \
    Shim *s = (Shim *)(c);          \
    if (!s)                         \
        return fmi2Error;           \
    if (s->fatal)                   \
        return fmi2Fatal;           \
    s->errors = 0

/* SHIM_OR_ERROR, the armed step handed back first (`keep`: see hand_back). */
#define SHIM_HANDED_BACK(c, keep)                                          \
    SHIM_OR_ERROR(c);                                                      \
    if (s->armed.armed && hand_back(s, keep) == fmi2Fatal)                 \
        return fmi2Fatal

/* ---- The FMI 2.0 co-simulation API ---------------------------------------------------- */

const char *fmi2GetTypesPlatform(void) { return inner_string("fmi2GetTypesPlatform", "default"); }

const char *fmi2GetVersion(void) { return inner_string("fmi2GetVersion", "2.0"); }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn)
{
    char why[4096];
    if (!instanceName || !fmuGUID || !fmuResourceLocation || fmuType != fmi2CoSimulation) {
        log_to(functions, instanceName, fmi2Error, "fmi2Instantiate: this FMU is a "
               "co-simulation FMU and needs an instance name, its GUID and the resource "
               "location");
        return NULL;
    }
    void *library = open_inner_library(why, sizeof why);
    if (!library) {
        log_to(functions, instanceName, fmi2Error, why);
        return NULL;
    }
    prepare_exit(library);
    Shim *s = calloc(1, sizeof *s);
    if (!s) {
        log_to(functions, instanceName, fmi2Error, "out of memory");
        return NULL;
    }
    const char *missing = load_api(library, &s->api);
    if (missing) {
        snprintf(why, sizeof why, "%s lacks %s", INNER_LIBRARY, missing);
        log_to(functions, instanceName, fmi2Error, why);
        free(s);
        return NULL;
    }
    if (functions)
        memcpy(&s->host, functions, sizeof s->host);
    fmi2CallbackFunctions own = {shim_logger, s->host.allocateMemory, s->host.freeMemory,
                                 s->host.stepFinished, s};
    memcpy(&s->own, &own, sizeof own);
    snprintf(s->name, sizeof s->name, "%s", instanceName);
    snprintf(s->guid, sizeof s->guid, "%s", fmuGUID);
    s->logging_on = loggingOn;
    s->last_successful_time = NAN; /* pythonfmu's start value */
    instantiating = s;
    s->inner = s->api.Instantiate(instanceName, fmuType, fmuGUID, fmuResourceLocation,
                                  &s->own, visible, fmi2True);
    instantiating = NULL;
    if (!s->inner) { /* the inner library has logged why */
        unregister_direct(s);
        free(s->published);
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
    unregister_direct(s);
    if (!s->inner_gone) /* after its fmi2Fatal pythonfmu has released the instance's objects */
        s->api.FreeInstance(s->inner);
    free(s->published);
    free(s);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    SHIM_OR_ERROR(c);
    if (nCategories > MAX_CATEGORIES || (nCategories && !categories))
        return shim_error(s, "fmi2SetDebugLogging: too many categories");
    s->logging_on = loggingOn;
    s->n_categories = nCategories;
    for (size_t i = 0; i < nCategories; ++i)
        snprintf(s->categories[i], sizeof s->categories[i], "%s",
                 categories[i] ? categories[i] : "");
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    SHIM_HANDED_BACK(c, 0);
    return finish(s, s->api.SetupExperiment(s->inner, toleranceDefined, tolerance, startTime,
                                            stopTimeDefined, stopTime));
}

/* Calls with the component as their only argument. */
#define FORWARD_COMPONENT_ONLY(Name)                      \
    fmi2Status fmi2##Name(fmi2Component c)                \
    {                                                     \
        SHIM_HANDED_BACK(c, 0);                           \
        return finish(s, s->api.Name(s->inner));          \
    }

FORWARD_COMPONENT_ONLY(EnterInitializationMode)
FORWARD_COMPONENT_ONLY(ExitInitializationMode)
FORWARD_COMPONENT_ONLY(Terminate)
FORWARD_COMPONENT_ONLY(CancelStep)

/* pythonfmu's reset builds a new slave object, which asks for the table again. The two
 * statuses start again too (FMI 2.0: the FMU as after fmi2Instantiate; pythonfmu keeps them). */
fmi2Status fmi2Reset(fmi2Component c)
{
    SHIM_OR_ERROR(c);
    s->armed.armed = s->armed.stepped = 0; /* the slave is replaced: nothing to hand back */
    if (s->published)
        s->published->servable = 0;
    s->last_successful_time = NAN;
    s->terminated = 0;
    unregister_direct(s); /* the new slave registers itself */
    instantiating = s;
    fmi2Status status = s->api.Reset(s->inner);
    instantiating = NULL;
    return finish(s, status);
}

/* Get/Set of variable values, one definition per FMI type; fmi2GetReal first tries the
 * published values. */
#define FORWARD_VALUES(Type, served, unchanged)                                          \
    fmi2Status fmi2Get##Type(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, \
                             fmi2##Type value[])                                        \
    {                                                                                   \
        SHIM_OR_ERROR(c);                                                               \
        if (nvr && (!vr || !value))                                                     \
            return shim_error(s, "fmi2Get" #Type ": NULL array");                       \
        if (served)                                                                     \
            return fmi2OK;                                                              \
        if (s->armed.armed && hand_back(s, 1) == fmi2Fatal)                             \
            return fmi2Fatal;                                                           \
        return finish(s, s->api.Get##Type(s->inner, vr, nvr, value));                   \
    }                                                                                   \
    fmi2Status fmi2Set##Type(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, \
                             const fmi2##Type value[])                                  \
    {                                                                                   \
        SHIM_OR_ERROR(c);                                                               \
        if (unchanged)                                                                  \
            return fmi2OK;                                                              \
        if (s->armed.armed && hand_back(s, 0) == fmi2Fatal)                             \
            return fmi2Fatal;                                                           \
        if (nvr && (!vr || !value))                                                     \
            return shim_error(s, "fmi2Set" #Type ": NULL array");                       \
        return finish(s, s->api.Set##Type(s->inner, vr, nvr, value));                   \
    }

/* 1 if an fmi2SetReal while armed sets only f_contact, to the bits the armed step holds:
 * the slave holds that value already (any set forwarded disarms), so the set changes
 * nothing and the shim stays armed (a host such as libcosim sets its connected inputs at
 * every step, unchanged or not). */
static int force_unchanged(const Shim *s, const fmi2ValueReference vr[], size_t nvr,
                           const fmi2Real value[])
{
    const Armed *a = &s->armed;
    if (!a->armed || a->force_vr < 0 || nvr == 0 || !vr || !value)
        return 0;
    for (size_t i = 0; i < nvr; ++i)
        if (vr[i] != (fmi2ValueReference)a->force_vr ||
            memcmp(&value[i], &a->force, sizeof a->force) != 0)
            return 0;
    return 1;
}

FORWARD_VALUES(Real, serve_reals(s, vr, nvr, value), force_unchanged(s, vr, nvr, value))
FORWARD_VALUES(Integer, 0, 0)
FORWARD_VALUES(Boolean, 0, 0)
FORWARD_VALUES(String, 0, 0)

/* What the host holds as fmi2FMUstate (top of this file). */
typedef struct {
    fmi2FMUstate inner;          /* pythonfmu's state: a Python object, whichever path made it */
    double last_successful_time; /* the two status inquiries when the state was saved */
    int terminated;
} SavedState;

/* Free an inner state: directly where the slave is registered (pythonfmu's states are
 * Python objects, whoever made them), else through pythonfmu. */
static fmi2Status free_inner_state(Shim *s, fmi2FMUstate state)
{
    if (!s->slave)
        return s->api.FreeFMUstate(s->inner, &state);
    direct_free_state(state);
    return fmi2OK;
}

/* `inner` and the two status inquiries, saved into `*state` (NULL: a new SavedState; else
 * that earlier one, its inner state freed); fmi2Error if out of memory. */
static fmi2Status keep_state(Shim *s, fmi2FMUstate inner, double last_successful_time,
                             int terminated, fmi2FMUstate *state)
{
    SavedState *saved = *state;
    if (saved)
        free_inner_state(s, saved->inner);
    else if (!(saved = malloc(sizeof *saved))) {
        free_inner_state(s, inner);
        return shim_error(s, "fmi2GetFMUstate/fmi2DeSerializeFMUstate: out of memory");
    }
    saved->inner = inner;
    saved->last_successful_time = last_successful_time;
    saved->terminated = terminated;
    *state = saved;
    return fmi2OK;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    SHIM_HANDED_BACK(c, 1);
    if (!FMUstate)
        return shim_error(s, "fmi2GetFMUstate: NULL state pointer");
    /* FMI 2.0: a non-NULL *FMUstate is an earlier state to update (keep_state) */
    fmi2FMUstate inner = NULL;
    fmi2Status status = finish(s, s->slave ? direct_get_state(s, &inner)
                                           : s->api.GetFMUstate(s->inner, &inner));
    if (!inner)
        return status;
    fmi2Status kept = keep_state(s, inner, s->last_successful_time, s->terminated, FMUstate);
    return kept > status ? kept : status;
}

/* A state refused (fmi2Error: the slave changed nothing) leaves the two values too. */
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)
{
    SHIM_HANDED_BACK(c, 0);
    const SavedState *saved = FMUstate;
    if (!saved)
        return shim_error(s, "fmi2SetFMUstate: NULL state");
    fmi2Status status = finish(s, s->slave ? direct_set_state(s, saved->inner)
                                           : s->api.SetFMUstate(s->inner, saved->inner));
    if (status < fmi2Error) {
        s->last_successful_time = saved->last_successful_time;
        s->terminated = saved->terminated;
    }
    return status;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    SHIM_OR_ERROR(c);
    if (!FMUstate || !*FMUstate)
        return fmi2OK; /* FMI 2.0: freeing NULL does nothing */
    SavedState *saved = *FMUstate;
    fmi2Status status = finish(s, free_inner_state(s, saved->inner));
    free(saved);
    *FMUstate = NULL;
    return status;
}

/* Serialized state: the header (STATE_MAGIC) then pythonfmu's bytes. */
static size_t header_size(const Shim *s)
{
    return strlen(STATE_MAGIC) + STATUS_FIELDS + strlen(s->guid) + 1;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size)
{
    SHIM_HANDED_BACK(c, 1);
    size_t inner = 0;
    const SavedState *saved = FMUstate;
    if (!saved || !size)
        return shim_error(s, "fmi2SerializedFMUstateSize: NULL state or size");
    fmi2Status status = finish(s, s->api.SerializedFMUstateSize(s->inner, saved->inner,
                                                                &inner));
    *size = inner + header_size(s);
    return status;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate,
                                 fmi2Byte serializedState[], size_t size)
{
    SHIM_HANDED_BACK(c, 1);
    size_t head = header_size(s), inner = 0;
    const SavedState *saved = FMUstate;
    if (!saved || !serializedState)
        return shim_error(s, "fmi2SerializeFMUstate: NULL state or buffer");
    fmi2Status status = finish(s, s->api.SerializedFMUstateSize(s->inner, saved->inner,
                                                                &inner));
    if (status >= fmi2Error)
        return status;
    if (size != head + inner)
        return shim_error(s, "fmi2SerializeFMUstate: size is not fmi2SerializedFMUstateSize");
    char header[sizeof STATE_MAGIC + STATUS_FIELDS + sizeof s->guid + 1];
    unsigned long long bits;
    memcpy(&bits, &saved->last_successful_time, sizeof bits); /* exact, locale-free */
    snprintf(header, sizeof header, "%s%016llx %d\n%s\n", STATE_MAGIC, bits,
             saved->terminated ? 1 : 0, s->guid);
    memcpy(serializedState, header, head);
    return finish(s, s->api.SerializeFMUstate(s->inner, saved->inner, serializedState + head,
                                              inner));
}

/* The two values of a header's status fields (STATUS_FIELDS bytes); 0 if malformed. */
static int parse_statuses(const fmi2Byte *fields, double *last_successful_time,
                          int *terminated)
{
    unsigned long long bits = 0;
    for (int i = 0; i < 16; ++i) {
        const char *digits = "0123456789abcdef", *digit = memchr(digits, fields[i], 16);
        if (!digit)
            return 0;
        bits = bits << 4 | (unsigned long long)(digit - digits);
    }
    if (fields[16] != ' ' || (fields[17] != '0' && fields[17] != '1') || fields[18] != '\n')
        return 0;
    memcpy(last_successful_time, &bits, sizeof bits);
    *terminated = fields[17] == '1';
    return 1;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[],
                                   size_t size, fmi2FMUstate *FMUstate)
{
    SHIM_HANDED_BACK(c, 1);
    size_t magic = strlen(STATE_MAGIC), head = header_size(s), guid = magic + STATUS_FIELDS;
    double last_successful_time;
    int terminated;
    if (!serializedState || !FMUstate)
        return shim_error(s, "fmi2DeSerializeFMUstate: NULL bytes or state pointer");
    if (size >= strlen(STATE_MAGIC_ANY) &&
        memcmp(serializedState, STATE_MAGIC_ANY, strlen(STATE_MAGIC_ANY)) == 0 &&
        (size < magic || memcmp(serializedState, STATE_MAGIC, magic) != 0))
        return shim_error(s, "fmi2DeSerializeFMUstate: the state was serialized in another "
                             "format of piezofmu's (this FMU reads format 2)");
    if (size < head || memcmp(serializedState, STATE_MAGIC, magic) != 0 ||
        !parse_statuses(serializedState + magic, &last_successful_time, &terminated))
        return shim_error(s, "fmi2DeSerializeFMUstate: the bytes are no serialized state "
                             "of a piezofmu FMU");
    if (memcmp(serializedState + guid, s->guid, head - guid - 1) != 0 ||
        serializedState[head - 1] != '\n')
        return shim_error(s, "fmi2DeSerializeFMUstate: the state was serialized by another "
                             "FMU (its GUID is not this FMU's)");
    fmi2FMUstate inner = NULL;
    fmi2Status status = finish(s, s->api.DeSerializeFMUstate(s->inner, serializedState + head,
                                                             size - head, &inner));
    if (!inner)
        return status;
    *FMUstate = NULL; /* a new state (FMI 2.0: *FMUstate is written, not updated) */
    fmi2Status kept = keep_state(s, inner, last_successful_time, terminated, FMUstate);
    return kept > status ? kept : status;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c,
                                        const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[])
{
    SHIM_HANDED_BACK(c, 1);
    return finish(s, s->api.GetDirectionalDerivative(s->inner, vUnknown_ref, nUnknown,
                                                     vKnown_ref, nKnown, dvKnown, dvUnknown));
}

/* Input and output derivatives (pythonfmu has none): forwarded to the inner fmi2SetReal /
 * fmi2GetReal with the value reference encoded as vr + order * DERIVATIVE_VR_STRIDE (order
 * 1..14; 15 for any other), which the slave decodes (piezofmu/fmi/derivatives.py) and
 * rejects, with an error logged, where it has no such derivative. */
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

/* Encode, forward to the inner fmi2SetReal (set) or fmi2GetReal (get), fmi2Error if the
 * slave logged an error.
 * `value` is only read when setting (the const is dropped to share this code). */
static fmi2Status forward_derivatives(Shim *s, const fmi2ValueReference vr[], size_t nvr,
                                      const fmi2Integer order[], fmi2Real value[], int set)
{
    if (nvr == 0)
        return fmi2OK;
    if (!vr || !order || !value)
        return shim_error(s, "fmi2Set/GetReal(In/Out)putDerivatives: NULL array");
    fmi2ValueReference *encoded = malloc(nvr * sizeof *encoded);
    if (!encoded || encode_derivatives(vr, nvr, order, encoded) != fmi2OK) {
        free(encoded);
        return shim_error(s, "fmi2Set/GetReal(In/Out)putDerivatives: value reference out of "
                             "range (or out of memory)");
    }
    fmi2Status status = set ? s->api.SetReal(s->inner, encoded, nvr, value)
                            : s->api.GetReal(s->inner, encoded, nvr, value);
    free(encoded);
    return finish(s, status);
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[])
{
    SHIM_HANDED_BACK(c, 0);
    return forward_derivatives(s, vr, nvr, order, (fmi2Real *)value, 1);
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[],
                                        fmi2Real value[])
{
    SHIM_HANDED_BACK(c, 1);
    return forward_derivatives(s, vr, nvr, order, value, 0);
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    SHIM_OR_ERROR(c);
    /* Omega t not finite: the slave's math.sin refuses it (fmi2Error), libm's gives NaN */
    if (s->armed.armed && communicationStepSize == s->armed.h &&
        isfinite(s->armed.omega * currentCommunicationPoint) &&
        isfinite(s->armed.omega * (currentCommunicationPoint + communicationStepSize))) {
        armed_step(s, currentCommunicationPoint); /* what the slave's do_step would do */
        s->last_successful_time = currentCommunicationPoint + communicationStepSize;
        return fmi2OK;
    }
    if (s->armed.armed && hand_back(s, 0) == fmi2Fatal)
        return fmi2Fatal;
    fmi2Status status = s->slave ? direct_step(s, currentCommunicationPoint,
                                               communicationStepSize)
                                 : s->api.DoStep(s->inner, currentCommunicationPoint,
                                                 communicationStepSize,
                                                 noSetFMUStatePriorToCurrentPoint);
    /* pythonfmu's rule (its fmi2DoStep), kept here whichever path stepped, on the status
     * the host gets: a step refused with fmi2Error changed nothing, these included */
    status = finish(s, status);
    if (status == fmi2OK) {
        s->last_successful_time = currentCommunicationPoint + communicationStepSize;
    } else if (status == fmi2Discard) {
        s->last_successful_time = currentCommunicationPoint;
        s->terminated = 1;
    }
    return status;
}

/* Status inquiries: forwarded as they are, but for the two that the shim keeps (fmi2DoStep).
 * `kept` is the kind answered with `field`; FORWARD_STATUS forwards every kind. */
#define STATUS_INQUIRY(Name, Type, kept, field)                                        \
    fmi2Status fmi2Get##Name(fmi2Component c, const fmi2StatusKind kind, Type *value) \
    {                                                                                  \
        SHIM_OR_ERROR(c);                                                              \
        if (kind != (kept) && s->armed.armed && hand_back(s, 1) == fmi2Fatal)         \
            return fmi2Fatal;                                                          \
        if (kind != (kept))                                                            \
            return finish(s, s->api.Get##Name(s->inner, kind, value));                 \
        if (!value)                                                                    \
            return shim_error(s, "fmi2Get" #Name ": NULL value pointer");              \
        *value = s->field;                                                             \
        return fmi2OK;                                                                 \
    }
#define FORWARD_STATUS(Name, Type)                                                     \
    fmi2Status fmi2Get##Name(fmi2Component c, const fmi2StatusKind kind, Type *value) \
    {                                                                                  \
        SHIM_HANDED_BACK(c, 1);                                                        \
        return finish(s, s->api.Get##Name(s->inner, kind, value));                     \
    }

FORWARD_STATUS(Status, fmi2Status)
STATUS_INQUIRY(RealStatus, fmi2Real, fmi2LastSuccessfulTime, last_successful_time)
FORWARD_STATUS(IntegerStatus, fmi2Integer)
STATUS_INQUIRY(BooleanStatus, fmi2Boolean, fmi2Terminated, terminated)
FORWARD_STATUS(StringStatus, fmi2String)
