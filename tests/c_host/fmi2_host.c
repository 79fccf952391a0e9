/*
 * fmi2_host: a minimal, generic FMI 2.0 co-simulation host in C99.
 *
 * It loads <FMU_DIR>/binaries/<platform>/<MODEL_IDENTIFIER>.so from an unzipped FMU, instantiates
 * one co-simulation slave, sets real values in initialization mode, takes N_STEPS fixed steps of
 * STEP seconds from t = 0 and prints one CSV line per step to stdout: the time after the step and
 * the requested real outputs, all at %.17g (which round-trips an IEEE double exactly).
 *
 *   fmi2_host FMU_DIR MODEL_IDENTIFIER GUID STEP N_STEPS
 *             [--name INSTANCE] [--set VR=VALUE]... [--out VR[,VR]...]
 *
 * VR are value references of Real variables (from the FMU's modelDescription.xml). Every --set is
 * applied with fmi2SetReal after fmi2EnterInitializationMode and before fmi2ExitInitializationMode,
 * which is allowed for parameters and inputs alike.
 *
 * The FMU's log messages go to stderr as "[STATUS] instance (category): message". Any call that
 * returns a status other than fmi2OK or fmi2Warning (fmi2Discard or fmi2Pending from fmi2DoStep,
 * fmi2Error, fmi2Fatal), or an fmi2Instantiate that returns NULL, ends the run: the host prints
 * the call, its status and the last message the FMU logged with a status above fmi2OK, tears the
 * instance down as far as the FMI 2.0 state machine allows, and exits.
 *
 * Exit status: 0 success, 1 bad command line or the FMU could not be loaded, 2 an FMI call failed.
 *
 * The host knows nothing about how the FMU is implemented; whatever the FMU's binary needs in the
 * process beyond libc (for instance the Python C API of a pythonfmu FMU) must be provided by the
 * environment (LD_PRELOAD on Linux).
 */
#define _XOPEN_SOURCE 700

#include <dlfcn.h>
#include <errno.h>
#include <limits.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2FunctionTypes.h"

#if defined(__linux__) && (defined(__x86_64__) || defined(__aarch64__))
#define PLATFORM "linux64"
#define SHARED_LIBRARY_SUFFIX ".so"
#elif defined(__linux__)
#define PLATFORM "linux32"
#define SHARED_LIBRARY_SUFFIX ".so"
#elif defined(__APPLE__)
#define PLATFORM "darwin64"
#define SHARED_LIBRARY_SUFFIX ".dylib"
#else
#error "fmi2_host: unsupported platform"
#endif

enum { EXIT_USAGE = 1, EXIT_FMI = 2 };

static const char *const STATUS_NAMES[] = {"fmi2OK", "fmi2Warning", "fmi2Discard",
                                           "fmi2Error", "fmi2Fatal", "fmi2Pending"};

static const char *status_name(fmi2Status status)
{
    return (status >= fmi2OK && status <= fmi2Pending) ? STATUS_NAMES[status] : "unknown status";
}

/* ------------------------------------------------------------------------------------------ */
/* Callbacks                                                                                   */

static char last_message[8192] = "";

static void logger(fmi2ComponentEnvironment environment, fmi2String instance_name,
                   fmi2Status status, fmi2String category, fmi2String message, ...)
{
    va_list args, copy;
    (void)environment;
    if (message == NULL) {
        message = "(null message)";
    }
    va_start(args, message);
    va_copy(copy, args);
    fprintf(stderr, "[%s] %s (%s): ", status_name(status), instance_name ? instance_name : "?",
            category ? category : "");
    vfprintf(stderr, message, args);
    fputc('\n', stderr);
    fflush(stderr);
    if (status != fmi2OK) {
        vsnprintf(last_message, sizeof last_message, message, copy);
    }
    va_end(copy);
    va_end(args);
}

/* ------------------------------------------------------------------------------------------ */
/* The loaded FMU                                                                              */

typedef struct {
    void *library;
    fmi2InstantiateTYPE *instantiate;
    fmi2SetupExperimentTYPE *setup_experiment;
    fmi2EnterInitializationModeTYPE *enter_initialization_mode;
    fmi2ExitInitializationModeTYPE *exit_initialization_mode;
    fmi2SetRealTYPE *set_real;
    fmi2GetRealTYPE *get_real;
    fmi2DoStepTYPE *do_step;
    fmi2TerminateTYPE *terminate;
    fmi2FreeInstanceTYPE *free_instance;
    fmi2Component component;
} Fmu;

static void *symbol(Fmu *fmu, const char *name)
{
    void *address;
    dlerror();
    address = dlsym(fmu->library, name);
    if (address == NULL) {
        const char *error = dlerror();
        fprintf(stderr, "fmi2_host: %s not found in the FMU's binary: %s\n", name,
                error ? error : "null symbol");
        exit(EXIT_USAGE);
    }
    return address;
}

static void load(Fmu *fmu, const char *path)
{
    memset(fmu, 0, sizeof *fmu);
    fmu->library = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (fmu->library == NULL) {
        const char *error = dlerror();
        fprintf(stderr, "fmi2_host: cannot load %s: %s\n", path, error ? error : "unknown error");
        exit(EXIT_USAGE);
    }
    fmu->instantiate = (fmi2InstantiateTYPE *)symbol(fmu, "fmi2Instantiate");
    fmu->setup_experiment = (fmi2SetupExperimentTYPE *)symbol(fmu, "fmi2SetupExperiment");
    fmu->enter_initialization_mode =
        (fmi2EnterInitializationModeTYPE *)symbol(fmu, "fmi2EnterInitializationMode");
    fmu->exit_initialization_mode =
        (fmi2ExitInitializationModeTYPE *)symbol(fmu, "fmi2ExitInitializationMode");
    fmu->set_real = (fmi2SetRealTYPE *)symbol(fmu, "fmi2SetReal");
    fmu->get_real = (fmi2GetRealTYPE *)symbol(fmu, "fmi2GetReal");
    fmu->do_step = (fmi2DoStepTYPE *)symbol(fmu, "fmi2DoStep");
    fmu->terminate = (fmi2TerminateTYPE *)symbol(fmu, "fmi2Terminate");
    fmu->free_instance = (fmi2FreeInstanceTYPE *)symbol(fmu, "fmi2FreeInstance");
}

/* Report a failed call, release what the FMI 2.0 state machine still lets us release, exit. */
static void fail(Fmu *fmu, const char *call, fmi2Status status, double time)
{
    fflush(stdout);
    fprintf(stderr, "fmi2_host: %s returned %s (%d) at t = %.17g: %s\n", call, status_name(status),
            (int)status, time, last_message[0] ? last_message : "(the FMU logged no message)");
    if (fmu->component != NULL && status != fmi2Fatal) {
        /* After fmi2Error only fmi2FreeInstance (or fmi2Reset) is allowed; after fmi2Discard or
         * fmi2Pending the slave may still be terminated. After fmi2Fatal nothing may be called. */
        if (status != fmi2Error) {
            fmi2Status s = fmu->terminate(fmu->component);
            if (s != fmi2OK) {
                fprintf(stderr, "fmi2_host: fmi2Terminate returned %s during teardown\n",
                        status_name(s));
            }
        }
        fmu->free_instance(fmu->component);
        fmu->component = NULL;
    }
    exit(EXIT_FMI);
}

static void check(Fmu *fmu, const char *call, fmi2Status status, double time)
{
    if (status == fmi2OK) {
        return;
    }
    if (status == fmi2Warning) {
        fprintf(stderr, "fmi2_host: %s returned fmi2Warning at t = %.17g\n", call, time);
        return;
    }
    fail(fmu, call, status, time);
}

/* ------------------------------------------------------------------------------------------ */
/* Command line                                                                                */

static void usage(const char *problem)
{
    if (problem != NULL) {
        fprintf(stderr, "fmi2_host: %s\n", problem);
    }
    fprintf(stderr,
            "usage: fmi2_host FMU_DIR MODEL_IDENTIFIER GUID STEP N_STEPS\n"
            "                 [--name INSTANCE] [--set VR=VALUE]... [--out VR[,VR]...]\n");
    exit(EXIT_USAGE);
}

static fmi2ValueReference parse_vr(const char *text, char **end)
{
    unsigned long value;
    if (*text < '0' || *text > '9') {
        usage("a value reference must be a non-negative decimal integer");
    }
    errno = 0;
    value = strtoul(text, end, 10);
    if (errno != 0 || value > UINT_MAX) {
        usage("value reference out of range");
    }
    return (fmi2ValueReference)value;
}

static double parse_double(const char *text, const char *what)
{
    char *end;
    double value;
    errno = 0;
    value = strtod(text, &end);
    if (end == text || *end != '\0' || errno == ERANGE) {
        fprintf(stderr, "fmi2_host: %s: not a number: '%s'\n", what, text);
        usage(NULL);
    }
    return value;
}

/* file:// URI of an absolute path, percent-encoding every byte outside RFC 3986's unreserved set
 * and '/' (as Python's pathlib.Path.as_uri does). */
static char *file_uri(const char *path)
{
    static const char hex[] = "0123456789ABCDEF";
    const unsigned char *p;
    char *uri = malloc(strlen("file://") + 3 * strlen(path) + 1);
    char *out;
    if (uri == NULL) {
        fprintf(stderr, "fmi2_host: out of memory\n");
        exit(EXIT_USAGE);
    }
    out = uri + sprintf(uri, "file://");
    for (p = (const unsigned char *)path; *p; ++p) {
        if ((*p >= 'A' && *p <= 'Z') || (*p >= 'a' && *p <= 'z') || (*p >= '0' && *p <= '9') ||
            *p == '-' || *p == '.' || *p == '_' || *p == '~' || *p == '/') {
            *out++ = (char)*p;
        } else {
            *out++ = '%';
            *out++ = hex[*p >> 4];
            *out++ = hex[*p & 0x0F];
        }
    }
    *out = '\0';
    return uri;
}

static char *join(const char *a, const char *b, const char *c)
{
    char *s = malloc(strlen(a) + strlen(b) + strlen(c) + 1);
    if (s == NULL) {
        fprintf(stderr, "fmi2_host: out of memory\n");
        exit(EXIT_USAGE);
    }
    strcpy(s, a);
    strcat(s, b);
    strcat(s, c);
    return s;
}

/* ------------------------------------------------------------------------------------------ */

int main(int argc, char **argv)
{
    const char *instance_name = "fmi2_host";
    fmi2ValueReference *set_vrs, *out_vrs;
    fmi2Real *set_values, *out_values;
    size_t n_set = 0, n_out = 0, capacity;
    char *directory, *library_path, *resources, *resource_uri, *end;
    double step, time = 0.0;
    long n_steps, i;
    int a;
    Fmu fmu;
    fmi2CallbackFunctions callbacks;

    if (argc < 6) {
        usage("missing arguments");
    }
    step = parse_double(argv[4], "STEP");
    if (!(step > 0.0) || !isfinite(step)) {
        usage("STEP must be a positive finite number");
    }
    errno = 0;
    n_steps = strtol(argv[5], &end, 10);
    if (end == argv[5] || *end != '\0' || errno != 0 || n_steps < 0) {
        usage("N_STEPS must be a non-negative integer");
    }

    /* Every value reference takes at least two characters of argv, so this bounds both lists. */
    capacity = 0;
    for (a = 6; a < argc; ++a) {
        capacity += strlen(argv[a]);
    }
    set_vrs = calloc(capacity + 1, sizeof *set_vrs);
    set_values = calloc(capacity + 1, sizeof *set_values);
    out_vrs = calloc(capacity + 1, sizeof *out_vrs);
    out_values = calloc(capacity + 1, sizeof *out_values);
    if (!set_vrs || !set_values || !out_vrs || !out_values) {
        fprintf(stderr, "fmi2_host: out of memory\n");
        return EXIT_USAGE;
    }
    for (a = 6; a < argc; ++a) {
        if (strcmp(argv[a], "--name") == 0 && a + 1 < argc) {
            instance_name = argv[++a];
        } else if (strcmp(argv[a], "--set") == 0 && a + 1 < argc) {
            const char *text = argv[++a];
            set_vrs[n_set] = parse_vr(text, &end);
            if (*end != '=') {
                usage("--set takes VR=VALUE");
            }
            set_values[n_set] = parse_double(end + 1, "--set value");
            ++n_set;
        } else if (strcmp(argv[a], "--out") == 0 && a + 1 < argc) {
            const char *text = argv[++a];
            for (;;) {
                out_vrs[n_out++] = parse_vr(text, &end);
                if (*end == '\0') {
                    break;
                }
                if (*end != ',') {
                    usage("--out takes comma-separated value references");
                }
                text = end + 1;
            }
        } else {
            fprintf(stderr, "fmi2_host: unexpected argument '%s'\n", argv[a]);
            usage(NULL);
        }
    }

    directory = realpath(argv[1], NULL);
    if (directory == NULL) {
        fprintf(stderr, "fmi2_host: FMU_DIR %s: %s\n", argv[1], strerror(errno));
        return EXIT_USAGE;
    }
    library_path = join(directory, "/binaries/" PLATFORM "/", argv[2]);
    {
        char *with_suffix = join(library_path, SHARED_LIBRARY_SUFFIX, "");
        free(library_path);
        library_path = with_suffix;
    }
    resources = join(directory, "/resources", "");
    resource_uri = file_uri(resources);

    load(&fmu, library_path);

    callbacks.logger = logger;
    callbacks.allocateMemory = calloc;
    callbacks.freeMemory = free;
    callbacks.stepFinished = NULL;
    callbacks.componentEnvironment = NULL;

    /* loggingOn = fmi2True, visible = fmi2False. callbacks outlives the instance. */
    fmu.component = fmu.instantiate(instance_name, fmi2CoSimulation, argv[3], resource_uri,
                                    &callbacks, fmi2False, fmi2True);
    if (fmu.component == NULL) {
        fprintf(stderr, "fmi2_host: fmi2Instantiate returned NULL: %s\n",
                last_message[0] ? last_message : "(the FMU logged no message)");
        return EXIT_FMI;
    }
    check(&fmu, "fmi2SetupExperiment",
          fmu.setup_experiment(fmu.component, fmi2False, 0.0, time, fmi2False, 0.0), time);
    check(&fmu, "fmi2EnterInitializationMode", fmu.enter_initialization_mode(fmu.component), time);
    if (n_set > 0) {
        check(&fmu, "fmi2SetReal", fmu.set_real(fmu.component, set_vrs, n_set, set_values), time);
    }
    check(&fmu, "fmi2ExitInitializationMode", fmu.exit_initialization_mode(fmu.component), time);

    for (i = 0; i < n_steps; ++i) {
        size_t k;
        check(&fmu, "fmi2DoStep", fmu.do_step(fmu.component, time, step, fmi2True), time);
        time += step;
        if (n_out > 0) {
            check(&fmu, "fmi2GetReal", fmu.get_real(fmu.component, out_vrs, n_out, out_values),
                  time);
        }
        printf("%.17g", time);
        for (k = 0; k < n_out; ++k) {
            printf(",%.17g", out_values[k]);
        }
        putchar('\n');
    }
    if (fflush(stdout) != 0 || ferror(stdout)) {
        fprintf(stderr, "fmi2_host: cannot write the results\n");
        return EXIT_USAGE;
    }

    check(&fmu, "fmi2Terminate", fmu.terminate(fmu.component), time);
    fmu.free_instance(fmu.component);
    fmu.component = NULL;
    if (dlclose(fmu.library) != 0) {
        fprintf(stderr, "fmi2_host: dlclose: %s\n", dlerror());
        return EXIT_USAGE;
    }

    free(resource_uri);
    free(resources);
    free(library_path);
    free(directory);
    free(set_vrs);
    free(set_values);
    free(out_vrs);
    free(out_values);
    return EXIT_SUCCESS;
}
