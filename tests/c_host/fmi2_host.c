/*
 * fmi2_host: a minimal, generic FMI 2.0 co-simulation host in C99.
 *
 * One FMU:
 *   fmi2_host FMU_DIR MODEL_IDENTIFIER GUID STEP N_STEPS
 *             [--name INSTANCE] [--set VR=VALUE]... [--seti VR=VALUE]... [--out VR[,VR]...] [--ignore-status]
 * A connected system, described in a text file:
 *   fmi2_host --system FILE STEP N_STEPS [--ignore-status]
 *
 * Each FMU is unzipped; the host loads <FMU_DIR>/binaries/<platform>/<MODEL_IDENTIFIER>.so,
 * instantiates a co-simulation slave, sets values in initialization mode, takes N_STEPS fixed steps
 * of STEP seconds from t = 0 and prints one CSV line per step to stdout: the time after the step
 * and the requested real outputs, all at %.17g (which round-trips an IEEE double exactly).
 *
 * The system file has one statement per line ('#' starts a comment):
 *   unit NAME FMU_DIR MODEL_IDENTIFIER GUID   an instance (several may share one FMU)
 *   set NAME VR VALUE                          a Real set in initialization mode
 *   seti NAME VR VALUE                         an Integer set in initialization mode
 *   connect NAME VR NAME VR                    a Real output to a Real input
 *   out NAME VR                                a Real printed after every step
 * The system is stepped as libcosim's fixed-step algorithm does (Jacobi with held inputs): every unit
 * steps from the same communication point, then every connected output is read and every input set.
 * In initialization mode, after the sets, connections are transferred as many times as there are
 * units, so that values pass through chains of direct feedthrough.
 *
 * VR are value references (from the FMU's modelDescription.xml). The FMU's log messages go to stderr
 * as "[STATUS] instance (category): message". Any call that returns a status other than fmi2OK or
 * fmi2Warning, or an fmi2Instantiate that returns NULL, ends the run: the host prints the call, its
 * status and the last message the FMU logged with a status above fmi2OK, frees every instance as far
 * as the FMI 2.0 state machine allows, and exits.
 *
 * With --ignore-status the host behaves as hosts that ignore statuses do: every call is made to the end
 * whatever the FMUs return (terminate and free included), and a summary line on stderr counts the calls
 * that returned each status above fmi2Warning ("fmi2_host: ignored: N fmi2Error, M fmi2Fatal, first ...").
 *
 * Exit status: 0 success, 1 bad command line or an FMU could not be loaded, 2 an FMI call failed.
 *
 * The host knows nothing about how an FMU is implemented: it sets no environment and loads nothing
 * into the process beyond libc and the FMUs' own binaries.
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
enum { MAX_UNITS = 64, MAX_ITEMS = 4096, NAME_SIZE = 256 };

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

static const fmi2CallbackFunctions CALLBACKS = {logger, calloc, free, NULL, NULL};

/* ------------------------------------------------------------------------------------------ */
/* The system                                                                                  */

typedef struct {
    char name[NAME_SIZE];
    char *directory, *library_path, *resource_uri, *guid;
    void *library;
    fmi2InstantiateTYPE *instantiate;
    fmi2SetupExperimentTYPE *setup_experiment;
    fmi2EnterInitializationModeTYPE *enter_initialization_mode;
    fmi2ExitInitializationModeTYPE *exit_initialization_mode;
    fmi2SetRealTYPE *set_real;
    fmi2SetIntegerTYPE *set_integer;
    fmi2GetRealTYPE *get_real;
    fmi2DoStepTYPE *do_step;
    fmi2TerminateTYPE *terminate;
    fmi2FreeInstanceTYPE *free_instance;
    fmi2Component component;
} Unit;

typedef struct {
    int unit;
    fmi2ValueReference vr;
    double value;
    int integer;
} Set;

typedef struct {
    int src, dst;
    fmi2ValueReference src_vr, dst_vr;
} Connection;

typedef struct {
    int unit;
    fmi2ValueReference vr;
} Output;

typedef struct {
    Unit units[MAX_UNITS];
    int n_units;
    Set sets[MAX_ITEMS];
    int n_sets;
    Connection connections[MAX_ITEMS];
    int n_connections;
    Output outputs[MAX_ITEMS];
    int n_outputs;
    int initialized; /* every unit left initialization mode */
} System;

static System sys_;

/* --ignore-status: the calls that failed, by status, and the first of them */
static struct {
    int on;
    long count[6];
    char first[512];
} ignored;

static void usage(const char *problem)
{
    if (problem != NULL) {
        fprintf(stderr, "fmi2_host: %s\n", problem);
    }
    fprintf(stderr,
            "usage: fmi2_host FMU_DIR MODEL_IDENTIFIER GUID STEP N_STEPS\n"
            "                 [--name INSTANCE] [--set VR=VALUE]... [--seti VR=VALUE]... [--out VR[,VR]...]"
            " [--ignore-status]\n"
            "       fmi2_host --system FILE STEP N_STEPS [--ignore-status]\n");
    exit(EXIT_USAGE);
}

static void *checked(void *p)
{
    if (p == NULL) {
        fprintf(stderr, "fmi2_host: out of memory\n");
        exit(EXIT_USAGE);
    }
    return p;
}

static void *symbol(Unit *unit, const char *name)
{
    void *address;
    dlerror();
    address = dlsym(unit->library, name);
    if (address == NULL) {
        const char *error = dlerror();
        fprintf(stderr, "fmi2_host: %s not found in the binary of %s: %s\n", name, unit->name,
                error ? error : "null symbol");
        exit(EXIT_USAGE);
    }
    return address;
}

static char *join(const char *a, const char *b, const char *c)
{
    char *s = checked(malloc(strlen(a) + strlen(b) + strlen(c) + 1));
    strcpy(s, a);
    strcat(s, b);
    strcat(s, c);
    return s;
}

/* file:// URI of an absolute path, percent-encoding every byte outside RFC 3986's unreserved set
 * and '/' (as Python's pathlib.Path.as_uri does). */
static char *file_uri(const char *path)
{
    static const char hex[] = "0123456789ABCDEF";
    const unsigned char *p;
    char *uri = checked(malloc(strlen("file://") + 3 * strlen(path) + 1));
    char *out = uri + sprintf(uri, "file://");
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

static int add_unit(System *s, const char *name, const char *fmu_dir, const char *identifier, const char *guid)
{
    Unit *unit;
    char *resources;
    if (s->n_units == MAX_UNITS) {
        usage("too many units");
    }
    unit = &s->units[s->n_units];
    memset(unit, 0, sizeof *unit);
    snprintf(unit->name, sizeof unit->name, "%s", name);
    unit->directory = realpath(fmu_dir, NULL);
    if (unit->directory == NULL) {
        fprintf(stderr, "fmi2_host: FMU_DIR %s: %s\n", fmu_dir, strerror(errno));
        exit(EXIT_USAGE);
    }
    unit->library_path = join(unit->directory, "/binaries/" PLATFORM "/", identifier);
    {
        char *with_suffix = join(unit->library_path, SHARED_LIBRARY_SUFFIX, "");
        free(unit->library_path);
        unit->library_path = with_suffix;
    }
    resources = join(unit->directory, "/resources", "");
    unit->resource_uri = file_uri(resources);
    free(resources);
    unit->guid = join(guid, "", "");
    return s->n_units++;
}

static int find_unit(const System *s, const char *name)
{
    int i;
    for (i = 0; i < s->n_units; ++i) {
        if (strcmp(s->units[i].name, name) == 0) {
            return i;
        }
    }
    fprintf(stderr, "fmi2_host: no unit named '%s'\n", name);
    exit(EXIT_USAGE);
}

static void load(Unit *unit)
{
    unit->library = dlopen(unit->library_path, RTLD_NOW | RTLD_LOCAL);
    if (unit->library == NULL) {
        const char *error = dlerror();
        fprintf(stderr, "fmi2_host: cannot load %s: %s\n", unit->library_path, error ? error : "unknown error");
        exit(EXIT_USAGE);
    }
    unit->instantiate = (fmi2InstantiateTYPE *)symbol(unit, "fmi2Instantiate");
    unit->setup_experiment = (fmi2SetupExperimentTYPE *)symbol(unit, "fmi2SetupExperiment");
    unit->enter_initialization_mode =
        (fmi2EnterInitializationModeTYPE *)symbol(unit, "fmi2EnterInitializationMode");
    unit->exit_initialization_mode = (fmi2ExitInitializationModeTYPE *)symbol(unit, "fmi2ExitInitializationMode");
    unit->set_real = (fmi2SetRealTYPE *)symbol(unit, "fmi2SetReal");
    unit->set_integer = (fmi2SetIntegerTYPE *)symbol(unit, "fmi2SetInteger");
    unit->get_real = (fmi2GetRealTYPE *)symbol(unit, "fmi2GetReal");
    unit->do_step = (fmi2DoStepTYPE *)symbol(unit, "fmi2DoStep");
    unit->terminate = (fmi2TerminateTYPE *)symbol(unit, "fmi2Terminate");
    unit->free_instance = (fmi2FreeInstanceTYPE *)symbol(unit, "fmi2FreeInstance");
}

/* Free every instance as far as the state machine allows, unload, exit. */
static void teardown(System *s, int failed, fmi2Status status)
{
    int i;
    if (ignored.on) {
        fprintf(stderr, "fmi2_host: ignored: %ld fmi2Discard, %ld fmi2Error, %ld fmi2Fatal, first %s\n",
                ignored.count[fmi2Discard], ignored.count[fmi2Error], ignored.count[fmi2Fatal],
                ignored.first[0] ? ignored.first : "none");
    }
    for (i = 0; i < s->n_units; ++i) {
        Unit *unit = &s->units[i];
        if (unit->component != NULL && (ignored.on || !(failed == i && status == fmi2Fatal))) {
            /* After fmi2Error only fmi2FreeInstance (or fmi2Reset) is allowed; after fmi2Fatal nothing;
             * fmi2Terminate only once initialized. */
            if (s->initialized && (ignored.on || failed != i)) {
                fmi2Status t = unit->terminate(unit->component);
                if (t != fmi2OK && failed < 0) {
                    fprintf(stderr, "fmi2_host: fmi2Terminate of %s returned %s\n", unit->name, status_name(t));
                }
            }
            unit->free_instance(unit->component);
            unit->component = NULL;
        }
    }
    for (i = 0; i < s->n_units; ++i) {
        if (s->units[i].library != NULL && dlclose(s->units[i].library) != 0) {
            fprintf(stderr, "fmi2_host: dlclose: %s\n", dlerror());
        }
        free(s->units[i].directory);
        free(s->units[i].library_path);
        free(s->units[i].resource_uri);
        free(s->units[i].guid);
    }
}

static void check(System *s, int unit, const char *call, fmi2Status status, double time)
{
    if (status == fmi2OK) {
        return;
    }
    if (ignored.on && status != fmi2Warning) {
        ignored.count[(status >= fmi2OK && status <= fmi2Pending) ? status : 0]++;
        if (ignored.first[0] == '\0') {
            snprintf(ignored.first, sizeof ignored.first, "%s of %s at t = %.17g", call, s->units[unit].name, time);
        }
        return;
    }
    if (status == fmi2Warning) {
        fprintf(stderr, "fmi2_host: %s of %s returned fmi2Warning at t = %.17g\n", call, s->units[unit].name, time);
        return;
    }
    fflush(stdout);
    fprintf(stderr, "fmi2_host: %s returned %s (%d) at t = %.17g: %s\n", call, status_name(status), (int)status,
            time, last_message[0] ? last_message : "(the FMU logged no message)");
    teardown(s, unit, status);
    exit(EXIT_FMI);
}

/* ------------------------------------------------------------------------------------------ */
/* Command line and system file                                                                */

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

static fmi2ValueReference whole_vr(const char *text)
{
    char *end;
    fmi2ValueReference vr = parse_vr(text, &end);
    if (*end != '\0') {
        usage("a value reference must be a non-negative decimal integer");
    }
    return vr;
}

static void add_set(System *s, int unit, fmi2ValueReference vr, double value, int integer)
{
    if (s->n_sets == MAX_ITEMS) {
        usage("too many sets");
    }
    s->sets[s->n_sets++] = (Set){unit, vr, value, integer};
}

static void add_output(System *s, int unit, fmi2ValueReference vr)
{
    if (s->n_outputs == MAX_ITEMS) {
        usage("too many outputs");
    }
    s->outputs[s->n_outputs++] = (Output){unit, vr};
}

static void read_system(System *s, const char *path)
{
    char line[8192];
    int number = 0;
    FILE *f = fopen(path, "r");
    if (f == NULL) {
        fprintf(stderr, "fmi2_host: %s: %s\n", path, strerror(errno));
        exit(EXIT_USAGE);
    }
    while (fgets(line, sizeof line, f) != NULL) {
        char *words[8];
        int n = 0;
        char *save = NULL, *w;
        ++number;
        if (strchr(line, '#') != NULL) {
            *strchr(line, '#') = '\0';
        }
        for (w = strtok_r(line, " \t\r\n", &save); w != NULL && n < 8; w = strtok_r(NULL, " \t\r\n", &save)) {
            words[n++] = w;
        }
        if (n == 0) {
            continue;
        }
        if (strcmp(words[0], "unit") == 0 && n == 5) {
            add_unit(s, words[1], words[2], words[3], words[4]);
        } else if ((strcmp(words[0], "set") == 0 || strcmp(words[0], "seti") == 0) && n == 4) {
            add_set(s, find_unit(s, words[1]), whole_vr(words[2]), parse_double(words[3], "set value"),
                    words[0][3] == 'i');
        } else if (strcmp(words[0], "connect") == 0 && n == 5) {
            if (s->n_connections == MAX_ITEMS) {
                usage("too many connections");
            }
            s->connections[s->n_connections++] =
                (Connection){find_unit(s, words[1]), find_unit(s, words[3]), whole_vr(words[2]), whole_vr(words[4])};
        } else if (strcmp(words[0], "out") == 0 && n == 3) {
            add_output(s, find_unit(s, words[1]), whole_vr(words[2]));
        } else {
            fprintf(stderr, "fmi2_host: %s:%d: not a statement of a system file\n", path, number);
            usage(NULL);
        }
    }
    fclose(f);
    if (s->n_units == 0) {
        usage("the system file declares no unit");
    }
}

/* Every connected output read first, then every input set (libcosim's order). */
static void transfer(System *s, double time)
{
    int i;
    static fmi2Real values[MAX_ITEMS];
    for (i = 0; i < s->n_connections; ++i) {
        Connection *c = &s->connections[i];
        Unit *src = &s->units[c->src];
        check(s, c->src, "fmi2GetReal", src->get_real(src->component, &c->src_vr, 1, &values[i]), time);
    }
    for (i = 0; i < s->n_connections; ++i) {
        Connection *c = &s->connections[i];
        Unit *dst = &s->units[c->dst];
        check(s, c->dst, "fmi2SetReal", dst->set_real(dst->component, &c->dst_vr, 1, &values[i]), time);
    }
}

/* ------------------------------------------------------------------------------------------ */

int main(int argc, char **argv)
{
    System *s = &sys_;
    double step, time = 0.0;
    long n_steps, i;
    int a, u, first_option;
    char *end;

    if (argc >= 2 && strcmp(argv[1], "--system") == 0) {
        if (argc == 6 && strcmp(argv[5], "--ignore-status") == 0) {
            ignored.on = 1;
        } else if (argc != 5) {
            usage("--system takes FILE STEP N_STEPS [--ignore-status]");
        }
        read_system(s, argv[2]);
        step = parse_double(argv[3], "STEP");
        errno = 0;
        n_steps = strtol(argv[4], &end, 10);
        if (end == argv[4] || *end != '\0' || errno != 0 || n_steps < 0) {
            usage("N_STEPS must be a non-negative integer");
        }
        first_option = argc;
    } else {
        const char *instance_name = "fmi2_host";
        if (argc < 6) {
            usage("missing arguments");
        }
        step = parse_double(argv[4], "STEP");
        errno = 0;
        n_steps = strtol(argv[5], &end, 10);
        if (end == argv[5] || *end != '\0' || errno != 0 || n_steps < 0) {
            usage("N_STEPS must be a non-negative integer");
        }
        for (a = 6; a < argc; ++a) {
            if (strcmp(argv[a], "--name") == 0 && a + 1 < argc) {
                instance_name = argv[a + 1];
            }
        }
        add_unit(s, instance_name, argv[1], argv[2], argv[3]);
        first_option = 6;
    }
    if (!(step > 0.0) || !isfinite(step)) {
        usage("STEP must be a positive finite number");
    }
    for (a = first_option; a < argc; ++a) {
        if (strcmp(argv[a], "--name") == 0 && a + 1 < argc) {
            ++a;
        } else if (strcmp(argv[a], "--ignore-status") == 0) {
            ignored.on = 1;
        } else if ((strcmp(argv[a], "--set") == 0 || strcmp(argv[a], "--seti") == 0) && a + 1 < argc) {
            int integer = argv[a][5] == 'i';
            const char *text = argv[++a];
            fmi2ValueReference vr = parse_vr(text, &end);
            if (*end != '=') {
                usage("--set takes VR=VALUE");
            }
            add_set(s, 0, vr, parse_double(end + 1, "--set value"), integer);
        } else if (strcmp(argv[a], "--out") == 0 && a + 1 < argc) {
            const char *text = argv[++a];
            for (;;) {
                add_output(s, 0, parse_vr(text, &end));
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

    for (u = 0; u < s->n_units; ++u) {
        load(&s->units[u]);
    }
    /* visible = fmi2False, loggingOn = fmi2True. CALLBACKS outlives the instances. */
    for (u = 0; u < s->n_units; ++u) {
        Unit *unit = &s->units[u];
        unit->component = unit->instantiate(unit->name, fmi2CoSimulation, unit->guid, unit->resource_uri,
                                            &CALLBACKS, fmi2False, fmi2True);
        if (unit->component == NULL) {
            fprintf(stderr, "fmi2_host: fmi2Instantiate of %s returned NULL: %s\n", unit->name,
                    last_message[0] ? last_message : "(the FMU logged no message)");
            teardown(s, u, fmi2Fatal);
            return EXIT_FMI;
        }
    }
    for (u = 0; u < s->n_units; ++u) {
        Unit *unit = &s->units[u];
        check(s, u, "fmi2SetupExperiment", unit->setup_experiment(unit->component, fmi2False, 0.0, time, fmi2False, 0.0),
              time);
        check(s, u, "fmi2EnterInitializationMode", unit->enter_initialization_mode(unit->component), time);
    }
    for (a = 0; a < s->n_sets; ++a) {
        Set *set = &s->sets[a];
        Unit *unit = &s->units[set->unit];
        if (set->integer) {
            fmi2Integer value = (fmi2Integer)set->value;
            check(s, set->unit, "fmi2SetInteger", unit->set_integer(unit->component, &set->vr, 1, &value), time);
        } else {
            check(s, set->unit, "fmi2SetReal", unit->set_real(unit->component, &set->vr, 1, &set->value), time);
        }
    }
    for (u = 0; u < s->n_units && s->n_connections > 0; ++u) {
        transfer(s, time);
    }
    for (u = 0; u < s->n_units; ++u) {
        check(s, u, "fmi2ExitInitializationMode", s->units[u].exit_initialization_mode(s->units[u].component), time);
    }
    s->initialized = 1;
    if (s->n_connections > 0) {
        transfer(s, time);
    }

    for (i = 0; i < n_steps; ++i) {
        for (u = 0; u < s->n_units; ++u) {
            check(s, u, "fmi2DoStep", s->units[u].do_step(s->units[u].component, time, step, fmi2True), time);
        }
        time = (double)(i + 1) * step;
        printf("%.17g", time);
        for (a = 0; a < s->n_outputs; ++a) {
            Output *o = &s->outputs[a];
            fmi2Real value;
            check(s, o->unit, "fmi2GetReal", s->units[o->unit].get_real(s->units[o->unit].component, &o->vr, 1, &value),
                  time);
            printf(",%.17g", value);
        }
        putchar('\n');
        if (s->n_connections > 0) {
            transfer(s, time);
        }
    }
    if (fflush(stdout) != 0 || ferror(stdout)) {
        fprintf(stderr, "fmi2_host: cannot write the results\n");
        return EXIT_USAGE;
    }
    teardown(s, -1, fmi2OK);
    return EXIT_SUCCESS;
}
