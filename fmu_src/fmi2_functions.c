/* The FMI 2.0 functions of a hydrocosim FMU: pythonfmu's, loaded from beside this library
 * (<identifier>_pythonfmu.so), with a Python runtime found first and the statuses FMI 2.0 asks for.
 *
 * Python: pythonfmu's binary needs the Python C API in the process; python_runtime.c finds and
 * starts one before the binary is loaded, so the FMU runs in hosts with no Python and no environment.
 *
 * Statuses: pythonfmu 0.7 can only return fmi2Discard for a refused step and fmi2Fatal for a Python
 * exception (after which the instance is gone). The models therefore refuse a call by logging an fmi2Error
 * message and returning normally; this layer sees that message on its way to the host's logger and
 * returns fmi2Error for the call. So that it sees every error, pythonfmu always logs; what the host
 * gets follows FMI 2.0 and the Reference FMUs: errors always, other messages when logging is on.
 *
 * Exit: pythonfmu's binary resets a static shared_ptr from an ELF destructor that runs after the C++
 * static destructors have already freed it (a use-after-free at exit, seen as heap corruption). An exit
 * handler registered after the binary is loaded runs before those destructors and empties the pointer
 * properly (finalizePythonInterpreter), so both later resets find nothing to free.
 * Speed: fmi2GetReal, fmi2SetReal and fmi2DoStep call the model's Python methods directly (slave_calls.c);
 * everything else passes through unchanged.
 * Built by hydrocosim.build with the host's C compiler; without one the FMU is pythonfmu's alone. */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "python_runtime.h"
#include "slave_calls.h"

#define INNER_SUFFIX "_pythonfmu.so"

/* pythonfmu's functions */
static struct {
    void *library;
    char error[8192];
    void (*finalize)(void); /* pythonfmu's finalizePythonInterpreter */
    fmi2InstantiateTYPE *instantiate;
    fmi2FreeInstanceTYPE *freeInstance;
    fmi2SetDebugLoggingTYPE *setDebugLogging;
    fmi2SetupExperimentTYPE *setupExperiment;
    fmi2EnterInitializationModeTYPE *enterInitializationMode;
    fmi2ExitInitializationModeTYPE *exitInitializationMode;
    fmi2TerminateTYPE *terminate;
    fmi2ResetTYPE *reset;
    fmi2GetRealTYPE *getReal;
    fmi2GetIntegerTYPE *getInteger;
    fmi2GetBooleanTYPE *getBoolean;
    fmi2GetStringTYPE *getString;
    fmi2SetRealTYPE *setReal;
    fmi2SetIntegerTYPE *setInteger;
    fmi2SetBooleanTYPE *setBoolean;
    fmi2SetStringTYPE *setString;
    fmi2GetFMUstateTYPE *getFMUstate;
    fmi2SetFMUstateTYPE *setFMUstate;
    fmi2FreeFMUstateTYPE *freeFMUstate;
    fmi2SerializedFMUstateSizeTYPE *serializedFMUstateSize;
    fmi2SerializeFMUstateTYPE *serializeFMUstate;
    fmi2DeSerializeFMUstateTYPE *deSerializeFMUstate;
    fmi2GetDirectionalDerivativeTYPE *getDirectionalDerivative;
    fmi2SetRealInputDerivativesTYPE *setRealInputDerivatives;
    fmi2GetRealOutputDerivativesTYPE *getRealOutputDerivatives;
    fmi2DoStepTYPE *doStep;
    fmi2CancelStepTYPE *cancelStep;
    fmi2GetStatusTYPE *getStatus;
    fmi2GetRealStatusTYPE *getRealStatus;
    fmi2GetIntegerStatusTYPE *getIntegerStatus;
    fmi2GetBooleanStatusTYPE *getBooleanStatus;
    fmi2GetStringStatusTYPE *getStringStatus;
} api;

static pthread_mutex_t api_lock = PTHREAD_MUTEX_INITIALIZER;
static int api_loaded;

/* One instance: pythonfmu's, and the callbacks it was given (ours, with this as environment). */
typedef struct {
    fmi2Component inner;
    fmi2CallbackFunctions host;
    fmi2CallbackFunctions mine;
    int error_logged; /* an fmi2Error or fmi2Fatal message during the current call */
    int logging_on;   /* the host's loggingOn / fmi2SetDebugLogging */
    SlaveCalls direct; /* the model's methods, called without pythonfmu's binary */
} Instance;

static void *symbol(const char *name)
{
    void *f = dlsym(api.library, name);
    if (f == NULL && api.error[0] == '\0')
        snprintf(api.error, sizeof api.error, "%s is missing from pythonfmu's library", name);
    return f;
}

/* file:///a%20b/resources -> /a b/resources (also file:/ and file://localhost/) */
static void uri_to_path(const char *uri, char *path, size_t n)
{
    const char *p = uri;
    if (strncmp(p, "file://localhost/", 17) == 0)
        p += 16;
    else if (strncmp(p, "file:///", 8) == 0)
        p += 7;
    else if (strncmp(p, "file:/", 6) == 0)
        p += 5;
    size_t j = 0;
    for (; *p && j + 1 < n; p++) {
        unsigned hex;
        if (p[0] == '%' && p[1] && p[2] && sscanf(p + 1, "%2x", &hex) == 1) {
            path[j++] = (char)hex;
            p += 2;
        } else {
            path[j++] = *p;
        }
    }
    path[j] = '\0';
}

static void at_exit(void)
{
    if (api.finalize != NULL)
        api.finalize();
    python_runtime_stop();
}

static void load_api(const char *resource_location)
{
    Dl_info self;
    if (dladdr((void *)&load_api, &self) == 0 || self.dli_fname == NULL) {
        snprintf(api.error, sizeof api.error, "cannot find the FMU's own library path");
        return;
    }
    char path[4096], resources[4096];
    const char *dot = strrchr(self.dli_fname, '.');
    size_t stem = dot ? (size_t)(dot - self.dli_fname) : strlen(self.dli_fname);
    if (stem + sizeof INNER_SUFFIX > sizeof path) {
        snprintf(api.error, sizeof api.error, "the FMU's path is too long");
        return;
    }
    if (resource_location != NULL && resource_location[0] != '\0') {
        uri_to_path(resource_location, resources, sizeof resources);
    } else { /* <fmu>/binaries/linux64/<id>.so -> <fmu>/resources */
        snprintf(resources, sizeof resources - 16, "%s", self.dli_fname);
        for (int up = 0; up < 3; up++) {
            char *slash = strrchr(resources, '/');
            if (slash != NULL)
                *slash = '\0';
        }
        strcat(resources, "/resources");
    }
    if (python_runtime_ensure(resources, api.error, sizeof api.error) != 0)
        return;
    /* stay loaded, as pythonfmu's library does (its interpreter thread pins it): hosts such as fmpy
     * unload the library at fmi2FreeInstance, while pythonfmu may still hold our logger */
    if (dlopen(self.dli_fname, RTLD_NOW | RTLD_NODELETE) == NULL) {
        snprintf(api.error, sizeof api.error, "cannot pin %s: %s", self.dli_fname, dlerror());
        return;
    }
    memcpy(path, self.dli_fname, stem);
    memcpy(path + stem, INNER_SUFFIX, sizeof INNER_SUFFIX);
    api.library = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (api.library == NULL) {
        snprintf(api.error, sizeof api.error, "cannot load %s: %s", path, dlerror());
        return;
    }
    /* registered after the binary's static destructors, so it runs before them */
    api.finalize = (void (*)(void))dlsym(api.library, "finalizePythonInterpreter");
    atexit(at_exit);
#define LOAD(member, name) api.member = (name##TYPE *)symbol(#name)
    LOAD(instantiate, fmi2Instantiate);
    LOAD(freeInstance, fmi2FreeInstance);
    LOAD(setDebugLogging, fmi2SetDebugLogging);
    LOAD(setupExperiment, fmi2SetupExperiment);
    LOAD(enterInitializationMode, fmi2EnterInitializationMode);
    LOAD(exitInitializationMode, fmi2ExitInitializationMode);
    LOAD(terminate, fmi2Terminate);
    LOAD(reset, fmi2Reset);
    LOAD(getReal, fmi2GetReal);
    LOAD(getInteger, fmi2GetInteger);
    LOAD(getBoolean, fmi2GetBoolean);
    LOAD(getString, fmi2GetString);
    LOAD(setReal, fmi2SetReal);
    LOAD(setInteger, fmi2SetInteger);
    LOAD(setBoolean, fmi2SetBoolean);
    LOAD(setString, fmi2SetString);
    LOAD(getFMUstate, fmi2GetFMUstate);
    LOAD(setFMUstate, fmi2SetFMUstate);
    LOAD(freeFMUstate, fmi2FreeFMUstate);
    LOAD(serializedFMUstateSize, fmi2SerializedFMUstateSize);
    LOAD(serializeFMUstate, fmi2SerializeFMUstate);
    LOAD(deSerializeFMUstate, fmi2DeSerializeFMUstate);
    LOAD(getDirectionalDerivative, fmi2GetDirectionalDerivative);
    LOAD(setRealInputDerivatives, fmi2SetRealInputDerivatives);
    LOAD(getRealOutputDerivatives, fmi2GetRealOutputDerivatives);
    LOAD(doStep, fmi2DoStep);
    LOAD(cancelStep, fmi2CancelStep);
    LOAD(getStatus, fmi2GetStatus);
    LOAD(getRealStatus, fmi2GetRealStatus);
    LOAD(getIntegerStatus, fmi2GetIntegerStatus);
    LOAD(getBooleanStatus, fmi2GetBooleanStatus);
    LOAD(getStringStatus, fmi2GetStringStatus);
#undef LOAD
}

/* pythonfmu's messages: noted, then passed to the host's logger, formatted, with '%' escaped since
 * FMI 2.0 takes the message as a printf format. */
static void note_message(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                         fmi2String message, ...)
{
    Instance *self = (Instance *)env;
    int error = status == fmi2Error || status == fmi2Fatal;
    self->error_logged |= error;
    if (self->host.logger == NULL || !(error || self->logging_on))
        return;
    va_list args;
    va_start(args, message);
    char text[4096];
    int n = vsnprintf(text, sizeof text, message ? message : "", args);
    va_end(args);
    if (n < 0)
        return;
    char escaped[2 * sizeof text];
    size_t j = 0;
    for (size_t i = 0; text[i] != '\0'; i++) {
        if (text[i] == '%')
            escaped[j++] = '%';
        escaped[j++] = text[i];
    }
    escaped[j] = '\0';
    self->host.logger(self->host.componentEnvironment, name, status, category, escaped);
}

/* The status of a call: fmi2Error where the model logged an error and pythonfmu could not say so. */
static fmi2Status finish(Instance *self, fmi2Status status)
{
    if (self->error_logged && (status == fmi2OK || status == fmi2Warning || status == fmi2Discard))
        return fmi2Error;
    return status;
}

#define INSTANCE(c)                         \
    Instance *self = (Instance *)(c);       \
    if (self == NULL || self->inner == NULL) \
        return fmi2Error;                   \
    python_runtime_enter_thread();          \
    self->error_logged = 0

/* a call passed through: fn(self->inner, ...) with its status finished */
#define PASS(fn, ...) return finish(self, api.fn(self->inner, __VA_ARGS__))

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn)
{
    pthread_mutex_lock(&api_lock);
    if (!api_loaded)
        load_api(fmuResourceLocation);
    api_loaded = 1;
    pthread_mutex_unlock(&api_lock);
    if (api.error[0] != '\0') {
        if (functions != NULL && functions->logger != NULL)
            functions->logger(functions->componentEnvironment, instanceName, fmi2Error, "logStatusError",
                              api.error);
        return NULL;
    }
    Instance *self = calloc(1, sizeof *self);
    if (self == NULL)
        return NULL;
    if (functions != NULL)
        memcpy(&self->host, functions, sizeof self->host);
    fmi2CallbackFunctions mine = {note_message, self->host.allocateMemory, self->host.freeMemory,
                                  self->host.stepFinished, self};
    memcpy(&self->mine, &mine, sizeof mine);
    self->logging_on = loggingOn;
    python_runtime_enter_thread();
    self->inner = api.instantiate(instanceName, fmuType, fmuGUID, fmuResourceLocation, &self->mine, visible,
                                  fmi2True);
    if (self->inner == NULL) {
        free(self);
        return NULL;
    }
    slave_calls_attach(&self->direct, instanceName, note_message, self);
    return self;
}

void fmi2FreeInstance(fmi2Component c)
{
    Instance *self = (Instance *)c;
    if (self == NULL)
        return;
    python_runtime_enter_thread();
    slave_calls_detach(&self->direct);
    if (self->inner != NULL)
        api.freeInstance(self->inner);
    free(self);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String categories[])
{
    INSTANCE(c);
    self->logging_on = on;
    if (!on) /* pythonfmu keeps logging everything, so that errors are still seen */
        return fmi2OK;
    if (n > 0) /* categories chosen: every call through pythonfmu, which logs by them */
        slave_calls_detach(&self->direct);
    PASS(setDebugLogging, on, n, categories);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    INSTANCE(c);
    PASS(setupExperiment, toleranceDefined, tolerance, startTime, stopTimeDefined, stopTime);
}

/* the calls that take the instance alone */
#define CALL(Name, member)                                  \
    fmi2Status fmi2##Name(fmi2Component c)                  \
    {                                                       \
        INSTANCE(c);                                        \
        return finish(self, api.member(self->inner));       \
    }
CALL(EnterInitializationMode, enterInitializationMode)
CALL(ExitInitializationMode, exitInitializationMode)
CALL(Terminate, terminate)

fmi2Status fmi2Reset(fmi2Component c)
{
    INSTANCE(c);
    int direct = slave_calls_on(&self->direct);
    slave_calls_detach(&self->direct);
    fmi2Status status = finish(self, api.reset(self->inner));
    if (direct) /* pythonfmu made the model object anew */
        slave_calls_attach(&self->direct, self->direct.name, note_message, self);
    return status;
}

#define GET_SET(Name, member, Type)                                                                  \
    fmi2Status fmi2Get##Name(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, Type value[]) \
    {                                                                                                \
        INSTANCE(c);                                                                                 \
        PASS(get##member, vr, nvr, value);                                                           \
    }                                                                                                \
    fmi2Status fmi2Set##Name(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,              \
                             const Type value[])                                                     \
    {                                                                                                \
        INSTANCE(c);                                                                                 \
        PASS(set##member, vr, nvr, value);                                                           \
    }
fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    INSTANCE(c);
    if (slave_calls_on(&self->direct))
        return finish(self, slave_calls_get_real(&self->direct, vr, nvr, value));
    PASS(getReal, vr, nvr, value);
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[])
{
    INSTANCE(c);
    if (slave_calls_on(&self->direct))
        return finish(self, slave_calls_set_real(&self->direct, vr, nvr, value));
    PASS(setReal, vr, nvr, value);
}

GET_SET(Integer, Integer, fmi2Integer)
GET_SET(Boolean, Boolean, fmi2Boolean)
GET_SET(String, String, fmi2String)

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state)
{
    INSTANCE(c);
    PASS(getFMUstate, state);
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state)
{
    INSTANCE(c);
    PASS(setFMUstate, state);
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state)
{
    INSTANCE(c);
    PASS(freeFMUstate, state);
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size)
{
    INSTANCE(c);
    PASS(serializedFMUstateSize, state, size);
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte bytes[], size_t size)
{
    INSTANCE(c);
    PASS(serializeFMUstate, state, bytes, size);
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size, fmi2FMUstate *state)
{
    INSTANCE(c);
    PASS(deSerializeFMUstate, bytes, size, state);
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference unknowns[], size_t nUnknown,
                                        const fmi2ValueReference knowns[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[])
{
    INSTANCE(c);
    PASS(getDirectionalDerivative, unknowns, nUnknown, knowns, nKnown, dvKnown, dvUnknown);
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[])
{
    INSTANCE(c);
    PASS(setRealInputDerivatives, vr, nvr, order, value);
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[])
{
    INSTANCE(c);
    PASS(getRealOutputDerivatives, vr, nvr, order, value);
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    INSTANCE(c);
    if (slave_calls_on(&self->direct))
        return finish(self, slave_calls_do_step(&self->direct, currentCommunicationPoint, communicationStepSize));
    PASS(doStep, currentCommunicationPoint, communicationStepSize, noSetFMUStatePriorToCurrentPoint);
}

CALL(CancelStep, cancelStep)

#define STATUS_GETTER(Name, Type)                                                    \
    fmi2Status fmi2Get##Name(fmi2Component c, const fmi2StatusKind s, Type *value) \
    {                                                                            \
        INSTANCE(c);                                                             \
        PASS(get##Name, s, value);                                               \
    }
STATUS_GETTER(Status, fmi2Status)
STATUS_GETTER(RealStatus, fmi2Real)
STATUS_GETTER(IntegerStatus, fmi2Integer)
STATUS_GETTER(BooleanStatus, fmi2Boolean)
STATUS_GETTER(StringStatus, fmi2String)
