/* The Python runtime of a hydrocosim FMU, found and started by the FMU itself.
 *
 * pythonfmu's binary calls the Python C API but does not link libpython, so in a host that is not
 * Python (a C host, libcosim's cosim, a Modelica tool) it cannot even be loaded. Before it is
 * loaded, this file makes sure a Python is in the process:
 *   0. a Python already there (fmpy, libcosimpy, this project's master) is used as it is;
 *   1. else the shared libpython named by $HYDROCOSIM_PYTHON (the library itself, or a prefix);
 *   2. else the libraries recorded at build time in resources/python_runtime.txt;
 *   3. else a libpython under $PYTHONHOME;
 *   4. else the build's soname (libpython3.X.so.1.0) through the dynamic loader.
 * The library is loaded with global symbols; an interpreter this layer starts gets the home of the
 * installation the library belongs to (so the standard library is that one, whatever PATH says),
 * no signal handlers (the host keeps its Ctrl-C), and runs on a thread of its own, which finalizes it
 * at process exit, as pythonfmu does with the interpreters it starts. */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <limits.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#include "python_runtime.h"

#define OVERRIDE "HYDROCOSIM_PYTHON"
#define RUNTIME_FILE "python_runtime.txt"
#define MAX_LIBRARIES 8

#if defined(__x86_64__)
#define MULTIARCH "x86_64-linux-gnu"
#elif defined(__aarch64__)
#define MULTIARCH "aarch64-linux-gnu"
#else
#define MULTIARCH "unknown"
#endif

typedef int IsInitialized(void);
typedef void InitializeEx(int);
typedef void *SaveThread(void);
typedef void RestoreThread(void *);
typedef int FinalizeEx(void);
typedef const char *GetVersion(void);
typedef int GILStateEnsure(void);
typedef void *ThisThreadState(void);
typedef int RunString(const char *);

/* What resources/python_runtime.txt recorded: the build's Python version, libraries and home. */
typedef struct {
    char version[16];
    char libraries[MAX_LIBRARIES][PATH_MAX];
    int n_libraries;
    char home[PATH_MAX];
} Recorded;

/* A search: what was tried, for the message when nothing works. */
typedef struct {
    char *tried;
    size_t size;
} Search;

static struct {
    pthread_mutex_t lock;
    pthread_cond_t changed;
    pthread_t thread;
    int started, ready, stop;
    InitializeEx *initialize;
    SaveThread *save;
    RestoreThread *restore;
    FinalizeEx *finalize;
    RunString *run;
} interpreter = {.lock = PTHREAD_MUTEX_INITIALIZER, .changed = PTHREAD_COND_INITIALIZER};

static void note(Search *s, const char *format, const char *a, const char *b)
{
    size_t used = strlen(s->tried);
    if (used + 3 < s->size)
        snprintf(s->tried + used, s->size - used, "%s", used ? "; " : "");
    used = strlen(s->tried);
    if (used < s->size)
        snprintf(s->tried + used, s->size - used, format, a, b);
}

static int is_file(const char *path)
{
    struct stat st;
    return stat(path, &st) == 0 && S_ISREG(st.st_mode);
}

static int is_directory(const char *path)
{
    struct stat st;
    return stat(path, &st) == 0 && S_ISDIR(st.st_mode);
}

static void trim(char *s)
{
    size_t n = strlen(s);
    while (n > 0 && (s[n - 1] == '\n' || s[n - 1] == '\r' || s[n - 1] == ' ' || s[n - 1] == '\t'))
        s[--n] = '\0';
    size_t start = strspn(s, " \t");
    memmove(s, s + start, strlen(s + start) + 1);
}

/* "key = value" lines; '#' starts a comment. A missing file leaves rec empty. */
static void read_recorded(const char *resources, Recorded *rec)
{
    char path[PATH_MAX + 64], line[PATH_MAX + 64];
    memset(rec, 0, sizeof *rec);
    snprintf(path, sizeof path, "%s/%s", resources, RUNTIME_FILE);
    FILE *f = fopen(path, "r");
    if (f == NULL)
        return;
    while (fgets(line, sizeof line, f) != NULL) {
        char *eq = strchr(line, '=');
        if (line[0] == '#' || eq == NULL)
            continue;
        *eq = '\0';
        char *key = line, *value = eq + 1;
        trim(key);
        trim(value);
        if (strcmp(key, "version") == 0)
            snprintf(rec->version, sizeof rec->version, "%s", value);
        else if (strcmp(key, "home") == 0)
            snprintf(rec->home, sizeof rec->home, "%s", value);
        else if (strcmp(key, "library") == 0 && rec->n_libraries < MAX_LIBRARIES)
            snprintf(rec->libraries[rec->n_libraries++], PATH_MAX, "%s", value);
    }
    fclose(f);
}

/* dlopen with global symbols, so that pythonfmu's binary, loaded next, resolves against it. */
static void *open_library(const char *path, Search *s)
{
    void *lib = dlopen(path, RTLD_NOW | RTLD_GLOBAL);
    if (lib == NULL) {
        const char *why = dlerror();
        note(s, "%s (%s)", path, strchr(path, '/') && !is_file(path) ? "no such file" : (why ? why : "?"));
        return NULL;
    }
    if (dlsym(lib, "Py_IsInitialized") == NULL) {
        note(s, "%s (%s)", path, "not a libpython");
        dlclose(lib);
        return NULL;
    }
    return lib;
}

/* libpython<version>.so.1.0 or .so under a prefix's lib folders. */
static void *open_under(const char *prefix, const char *version, Search *s)
{
    static const char *const dirs[] = {"lib", "lib64", "lib/" MULTIARCH};
    static const char *const suffixes[] = {".so.1.0", ".so"};
    char path[PATH_MAX + 64];
    for (size_t d = 0; d < sizeof dirs / sizeof *dirs; d++) {
        for (size_t k = 0; k < 2; k++) {
            snprintf(path, sizeof path, "%s/%s/libpython%s%s", prefix, dirs[d], version, suffixes[k]);
            if (is_file(path))
                return open_library(path, s);
        }
    }
    note(s, "%s (%s)", prefix, "no libpython under its lib folders");
    return NULL;
}

/* "3.11" from the loaded library's Py_GetVersion ("3.11.7 (main, ...)"). */
static void library_version(void *symbol_in_library, char *version, size_t n)
{
    Dl_info info;
    version[0] = '\0';
    if (dladdr(symbol_in_library, &info) == 0 || info.dli_fbase == NULL)
        return;
    void *lib = dlopen(info.dli_fname, RTLD_NOW | RTLD_NOLOAD);
    GetVersion *get = lib ? (GetVersion *)dlsym(lib, "Py_GetVersion") : NULL;
    if (get != NULL) {
        const char *full = get();
        size_t len = strcspn(full, ".");
        len += full[len] == '.' ? 1 + strspn(full + len + 1, "0123456789") : 0;
        snprintf(version, n, "%.*s", (int)len, full);
    }
    if (lib != NULL)
        dlclose(lib);
}

/* A prefix whose lib/python<version>/ holds the standard library. */
static int has_stdlib(const char *home, const char *version)
{
    char path[PATH_MAX + 64];
    snprintf(path, sizeof path, "%s/lib/python%s/encodings/__init__.py", home, version);
    if (!is_file(path))
        return 0;
    snprintf(path, sizeof path, "%s/lib/python%s/os.py", home, version);
    return is_file(path);
}

/* The installation a loaded libpython belongs to: the first of its folder and their parents that
 * holds the standard library (/usr for /usr/lib/x86_64-linux-gnu/libpython3.11.so.1.0). */
static int home_of_library(void *symbol_in_library, const char *version, char *home, size_t n)
{
    Dl_info info;
    char dir[PATH_MAX];
    if (dladdr(symbol_in_library, &info) == 0 || info.dli_fname == NULL ||
        realpath(info.dli_fname, dir) == NULL)
        return 0;
    for (int up = 0; up < 4; up++) {
        char *slash = strrchr(dir, '/');
        if (slash == NULL || slash == dir)
            return 0;
        *slash = '\0';
        if (has_stdlib(dir, version)) {
            snprintf(home, n, "%s", dir);
            return 1;
        }
    }
    return 0;
}

static void *python_main(void *unused)
{
    (void)unused;
    interpreter.initialize(0); /* 0: no signal handlers, the host's stay */
    /* threading's main thread is the one that imports it first, and Py_FinalizeEx (here) waits for it to end
     * unless it is this one: a host thread, whose Python thread state is kept (python_runtime_enter_thread),
     * never ends for Python */
    interpreter.run("import threading");
    void *state = interpreter.save();
    pthread_mutex_lock(&interpreter.lock);
    interpreter.ready = 1;
    pthread_cond_broadcast(&interpreter.changed);
    while (!interpreter.stop)
        pthread_cond_wait(&interpreter.changed, &interpreter.lock);
    pthread_mutex_unlock(&interpreter.lock);
    interpreter.restore(state);
    interpreter.finalize();
    return NULL;
}

/* Start the interpreter of the library that defines is_initialized, with PYTHONHOME = home while it
 * reads its configuration (NULL: as the environment has it). */
static int start(IsInitialized *is_initialized, const char *home, char *error, size_t n)
{
    Dl_info info;
    void *lib = dladdr((void *)is_initialized, &info) ? dlopen(info.dli_fname, RTLD_NOW | RTLD_NOLOAD) : NULL;
    if (lib == NULL) {
        snprintf(error, n, "cannot reopen the loaded libpython");
        return -1;
    }
    interpreter.initialize = (InitializeEx *)dlsym(lib, "Py_InitializeEx");
    interpreter.save = (SaveThread *)dlsym(lib, "PyEval_SaveThread");
    interpreter.restore = (RestoreThread *)dlsym(lib, "PyEval_RestoreThread");
    interpreter.finalize = (FinalizeEx *)dlsym(lib, "Py_FinalizeEx");
    interpreter.run = (RunString *)dlsym(lib, "PyRun_SimpleString");
    dlclose(lib); /* still loaded: opened before with RTLD_GLOBAL, or by the host */
    if (!interpreter.initialize || !interpreter.save || !interpreter.restore || !interpreter.finalize ||
        !interpreter.run) {
        snprintf(error, n, "%s lacks Py_InitializeEx, PyEval_SaveThread, PyEval_RestoreThread, Py_FinalizeEx or "
                 "PyRun_SimpleString",
                 info.dli_fname);
        return -1;
    }
    char *saved = getenv("PYTHONHOME") ? strdup(getenv("PYTHONHOME")) : NULL;
    if (home != NULL)
        setenv("PYTHONHOME", home, 1);
    int failed = pthread_create(&interpreter.thread, NULL, python_main, NULL);
    pthread_mutex_lock(&interpreter.lock);
    while (!failed && !interpreter.ready)
        pthread_cond_wait(&interpreter.changed, &interpreter.lock);
    pthread_mutex_unlock(&interpreter.lock);
    if (saved != NULL)
        setenv("PYTHONHOME", saved, 1);
    else if (home != NULL)
        unsetenv("PYTHONHOME");
    free(saved);
    if (failed) {
        snprintf(error, n, "cannot start a thread for the Python interpreter");
        return -1;
    }
    interpreter.started = 1;
    return 0;
}

/* The home to start the interpreter with: PYTHONHOME if the user set it, else the override when it
 * names a prefix, the installation of the library, the recorded home. NULL with error set if none
 * holds the library's standard library (Python would abort the process without one). */
static int choose_home(IsInitialized *symbol, const char *version, const Recorded *rec, char *home, size_t n,
                       char *error, size_t en)
{
    const char *env = getenv("PYTHONHOME");
    const char *over = getenv(OVERRIDE);
    if (env != NULL && env[0] != '\0') {
        if (has_stdlib(env, version))
            return 0; /* Python reads it itself */
        snprintf(error, en, "PYTHONHOME=%s has no standard library of Python %s (lib/python%s/os.py); unset it "
                 "or point it to the installation of the libpython found", env, version, version);
        return -1;
    }
    if (over != NULL && is_directory(over) && has_stdlib(over, version)) {
        snprintf(home, n, "%s", over);
        return 1;
    }
    if (home_of_library((void *)symbol, version, home, n))
        return 1;
    if (rec->home[0] && has_stdlib(rec->home, version)) {
        snprintf(home, n, "%s", rec->home);
        return 1;
    }
    snprintf(error, en, "found a libpython %s but no standard library for it (lib/python%s/os.py) beside it or "
             "at %s; set PYTHONHOME to its installation prefix", version, version,
             rec->home[0] ? rec->home : "the recorded home");
    return -1;
}

int python_runtime_ensure(const char *resources, char *error, size_t n)
{
    IsInitialized *present = (IsInitialized *)dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    if (present != NULL && present())
        return 0; /* a Python host, or an FMU that started it before */

    Recorded rec;
    read_recorded(resources, &rec);
    const char *version = rec.version[0] ? rec.version : "3";
    char tried[4096] = "";
    Search s = {tried, sizeof tried};
    void *lib = NULL;
    const char *over = getenv(OVERRIDE), *env_home = getenv("PYTHONHOME");
    if (present == NULL && over != NULL && over[0] != '\0') {
        lib = is_directory(over) ? open_under(over, version, &s) : open_library(over, &s);
        if (lib == NULL) {
            snprintf(error, n, "%s=%s names no usable libpython: %s", OVERRIDE, over, tried);
            return -1;
        }
    }
    for (int i = 0; present == NULL && lib == NULL && i < rec.n_libraries; i++)
        lib = open_library(rec.libraries[i], &s);
    if (present == NULL && lib == NULL && env_home != NULL && env_home[0] != '\0')
        lib = open_under(env_home, version, &s);
    for (int k = 0; present == NULL && lib == NULL && k < 2 && rec.version[0]; k++) {
        char soname[64];
        snprintf(soname, sizeof soname, "libpython%s.so%s", rec.version, k == 0 ? ".1.0" : "");
        lib = open_library(soname, &s);
    }
    if (present == NULL && lib == NULL) {
        snprintf(error, n,
                 "no Python runtime for this FMU (built with Python %s) in the process, and none found: tried %s%s. "
                 "Install that Python as a shared library, or set %s to its libpython%s.so or its installation "
                 "prefix",
                 rec.version[0] ? rec.version : "3", tried[0] ? tried : "nothing (no resources/" RUNTIME_FILE ")",
                 env_home ? "" : " ($PYTHONHOME unset)", OVERRIDE, rec.version[0] ? rec.version : "3.X");
        return -1;
    }
    IsInitialized *is_initialized = present ? present : (IsInitialized *)dlsym(lib, "Py_IsInitialized");
    char lib_version[16];
    library_version((void *)is_initialized, lib_version, sizeof lib_version);
    if (lib_version[0] == '\0')
        snprintf(lib_version, sizeof lib_version, "%s", version);
    char home[PATH_MAX];
    int chosen = choose_home(is_initialized, lib_version, &rec, home, sizeof home, error, n);
    if (chosen < 0)
        return -1;
    if (is_initialized())
        return 0;
    return start(is_initialized, chosen ? home : NULL, error, n);
}

/* The Python C API functions a thread's own state needs, from the libpython in the process. */
static struct {
    pthread_once_t once;
    IsInitialized *is_initialized;
    ThisThreadState *this_state;
    GILStateEnsure *ensure;
    SaveThread *save;
} threads = {.once = PTHREAD_ONCE_INIT};

static void resolve_thread_api(void)
{
    threads.is_initialized = (IsInitialized *)dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    threads.this_state = (ThisThreadState *)dlsym(RTLD_DEFAULT, "PyGILState_GetThisThreadState");
    threads.ensure = (GILStateEnsure *)dlsym(RTLD_DEFAULT, "PyGILState_Ensure");
    threads.save = (SaveThread *)dlsym(RTLD_DEFAULT, "PyEval_SaveThread");
}

void python_runtime_enter_thread(void)
{
    static __thread int known; /* this thread has a Python thread state: its own, or the one made here */
    if (known)
        return;
    pthread_once(&threads.once, resolve_thread_api);
    if (!threads.is_initialized || !threads.this_state || !threads.ensure || !threads.save ||
        !threads.is_initialized())
        return;
    /* a host thread without a Python thread state (a C host, libcosim's workers): one made now and kept, its
     * PyGILState count left at 1; without it every PyGILState_Ensure of pythonfmu's makes one and its Release
     * deletes it again (about 10 us a call). Py_FinalizeEx clears it with the interpreter. */
    if (threads.this_state() == NULL) {
        threads.ensure();
        threads.save(); /* the GIL released, the state still this thread's */
    }
    known = 1;
}

void python_runtime_stop(void)
{
    pthread_mutex_lock(&interpreter.lock);
    int started = interpreter.started;
    interpreter.stop = 1;
    interpreter.started = 0;
    pthread_cond_broadcast(&interpreter.changed);
    pthread_mutex_unlock(&interpreter.lock);
    if (started)
        pthread_join(interpreter.thread, NULL);
}
