/* fmi2GetReal, fmi2SetReal and fmi2DoStep made on the model's Python object directly, as pythonfmu's binary makes
 * them (the same methods, arguments and messages) without its per-call costs: a Python int built per value
 * reference, the method looked up by name, four strings made to read the log queue, its C++ layers. A unit's
 * value-reference lists are kept as tuples (the template keys its checks by them).
 *
 * The object: Slave.__init__ (hydrocosim_fmu_common) leaves a weak reference to itself in a thread-local of the
 * module hydrocosim_fmu_handoff, read on the same thread right after pythonfmu's fmi2Instantiate (or fmi2Reset,
 * which makes a new object) and checked by instance name. Where it is not found, or HYDROCOSIM_DIRECT_CALLS=0 is
 * in the environment at fmi2Instantiate, every call passes through pythonfmu.
 *
 * The Python C API comes from the process (dlsym), as the runtime that python_runtime.c found or started. */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/types.h>

#include "slave_calls.h"

typedef void PyObject;
typedef ssize_t Py_ssize_t;

static struct {
    pthread_once_t once;
    int ok;
    int (*is_initialized)(void);
    int (*ensure)(void);
    void (*release)(int);
    PyObject *(*modules)(void);
    PyObject *(*dict_get)(PyObject *, const char *);
    PyObject *(*attr)(PyObject *, const char *);
    PyObject *(*call)(PyObject *, PyObject *, PyObject *);
    PyObject *(*tuple_new)(Py_ssize_t);
    int (*tuple_set)(PyObject *, Py_ssize_t, PyObject *);
    PyObject *(*list_new)(Py_ssize_t);
    int (*list_set)(PyObject *, Py_ssize_t, PyObject *);
    Py_ssize_t (*list_size)(PyObject *);
    PyObject *(*list_get)(PyObject *, Py_ssize_t);
    int (*list_set_slice)(PyObject *, Py_ssize_t, Py_ssize_t, PyObject *);
    PyObject *(*long_from)(unsigned long);
    long (*long_as)(PyObject *);
    PyObject *(*float_from)(double);
    double (*float_as)(PyObject *);
    int (*is_true)(PyObject *);
    const char *(*utf8)(PyObject *);
    PyObject *(*occurred)(void);
    void (*fetch)(PyObject **, PyObject **, PyObject **);
    PyObject *(*str)(PyObject *);
    void (*clear)(void);
    void (*incref)(PyObject *);
    void (*decref)(PyObject *);
} py = {.once = PTHREAD_ONCE_INIT};

static void resolve(void)
{
    int ok = 1;
#define R(member, name)                                        \
    do {                                                       \
        *(void **)&py.member = dlsym(RTLD_DEFAULT, #name);     \
        ok &= py.member != NULL;                               \
    } while (0)
    R(is_initialized, Py_IsInitialized);
    R(ensure, PyGILState_Ensure);
    R(release, PyGILState_Release);
    R(modules, PyImport_GetModuleDict);
    R(dict_get, PyDict_GetItemString);
    R(attr, PyObject_GetAttrString);
    R(call, PyObject_Call);
    R(tuple_new, PyTuple_New);
    R(tuple_set, PyTuple_SetItem);
    R(list_new, PyList_New);
    R(list_set, PyList_SetItem);
    R(list_size, PyList_Size);
    R(list_get, PyList_GetItem);
    R(list_set_slice, PyList_SetSlice);
    R(long_from, PyLong_FromUnsignedLong);
    R(long_as, PyLong_AsLong);
    R(float_from, PyFloat_FromDouble);
    R(float_as, PyFloat_AsDouble);
    R(is_true, PyObject_IsTrue);
    R(utf8, PyUnicode_AsUTF8);
    R(occurred, PyErr_Occurred);
    R(fetch, PyErr_Fetch);
    R(str, PyObject_Str);
    R(clear, PyErr_Clear);
    R(incref, Py_IncRef);
    R(decref, Py_DecRef);
#undef R
    py.ok = ok;
}

int slave_calls_on(const SlaveCalls *s) { return s->get_real != NULL; }

/* the attribute path of an object, each step a new reference; NULL (the error cleared) where one is missing */
static PyObject *attr_path(PyObject *o, const char *const names[], int n)
{
    py.incref(o);
    for (int i = 0; i < n && o != NULL; i++) {
        PyObject *next = py.attr(o, names[i]);
        py.decref(o);
        o = next;
    }
    if (o == NULL)
        py.clear();
    return o;
}

void slave_calls_attach(SlaveCalls *s, const char *name, fmi2CallbackLogger note, void *env)
{
    char own_copy[sizeof s->name]; /* name may be s->name itself (fmi2Reset) */
    snprintf(own_copy, sizeof own_copy, "%s", name ? name : "");
    memset(s, 0, sizeof *s);
    const char *off = getenv("HYDROCOSIM_DIRECT_CALLS");
    if (off != NULL && strcmp(off, "0") == 0)
        return;
    pthread_once(&py.once, resolve);
    if (!py.ok || !py.is_initialized())
        return;
    s->note = note;
    s->env = env;
    memcpy(s->name, own_copy, sizeof s->name);
    int gil = py.ensure();
    PyObject *module = py.dict_get(py.modules(), "hydrocosim_fmu_handoff"); /* borrowed; nothing imported */
    static const char *const handoff[] = {"local", "instantiated"};
    PyObject *ref = module ? attr_path(module, handoff, 2) : NULL;
    PyObject *none = py.tuple_new(0);
    PyObject *slave = ref && none ? py.call(ref, none, NULL) : NULL; /* the weak reference's object, or None */
    static const char *const own_name[] = {"instance_name"};
    PyObject *own = slave ? attr_path(slave, own_name, 1) : NULL;
    const char *text = own ? py.utf8(own) : NULL;
    if (text != NULL && strcmp(text, s->name) == 0) {
        s->get_real = py.attr(slave, "get_real");
        s->set_real = py.attr(slave, "set_real");
        s->do_step = py.attr(slave, "do_step");
        s->log_queue = py.attr(slave, "log_queue");
        if (!s->get_real || !s->set_real || !s->do_step || !s->log_queue || py.list_size(s->log_queue) < 0) {
            py.decref(s->get_real), py.decref(s->set_real), py.decref(s->do_step), py.decref(s->log_queue);
            s->get_real = s->set_real = s->do_step = s->log_queue = NULL;
        }
    }
    if (py.occurred())
        py.clear();
    py.decref(own), py.decref(slave), py.decref(none), py.decref(ref);
    py.release(gil);
}

void slave_calls_detach(SlaveCalls *s)
{
    if (slave_calls_on(s) && py.is_initialized()) { /* after the interpreter's end: nothing left to release */
        int gil = py.ensure();
        for (int k = 0; k < SLAVE_CALLS_CACHED; k++)
            py.decref(s->cached[k].vrs), py.decref(s->cached[k].args);
        py.decref(s->get_real), py.decref(s->set_real), py.decref(s->do_step), py.decref(s->log_queue);
        py.release(gil);
    }
    for (int k = 0; k < SLAVE_CALLS_CACHED; k++)
        free(s->cached[k].vr);
    memset(s->cached, 0, sizeof s->cached); /* the name, logger and env stay, for attaching again */
    s->get_real = s->set_real = s->do_step = s->log_queue = NULL;
    s->next = 0;
}

/* (vrs,) for a value-reference list, the tuple vrs itself in *vrs; kept for the instance's next calls */
static PyObject *vr_args(SlaveCalls *s, const fmi2ValueReference vr[], size_t n, PyObject **vrs)
{
    for (int k = 0; k < SLAVE_CALLS_CACHED; k++) {
        if (s->cached[k].args != NULL && s->cached[k].n == n &&
            (n == 0 || memcmp(s->cached[k].vr, vr, n * sizeof *vr) == 0)) {
            *vrs = s->cached[k].vrs;
            return s->cached[k].args;
        }
    }
    PyObject *tuple = py.tuple_new((Py_ssize_t)n), *args = py.tuple_new(1);
    fmi2ValueReference *copy = malloc(n ? n * sizeof *vr : 1);
    int ok = tuple != NULL && args != NULL && copy != NULL;
    for (size_t i = 0; ok && i < n; i++) {
        PyObject *o = py.long_from(vr[i]);
        ok = o != NULL && py.tuple_set(tuple, (Py_ssize_t)i, o) == 0;
    }
    if (ok) {
        py.incref(tuple);
        ok = py.tuple_set(args, 0, tuple) == 0;
    }
    if (!ok) {
        py.decref(tuple), py.decref(args), free(copy);
        return NULL;
    }
    if (n)
        memcpy(copy, vr, n * sizeof *vr);
    int k = s->next;
    s->next = (k + 1) % SLAVE_CALLS_CACHED;
    py.decref(s->cached[k].vrs), py.decref(s->cached[k].args), free(s->cached[k].vr);
    s->cached[k].n = n, s->cached[k].vr = copy, s->cached[k].vrs = tuple, s->cached[k].args = args;
    *vrs = tuple;
    return args;
}

/* the model's messages of this call, to the logger as pythonfmu passes them (the text as an argument, not as a
 * format), the queue emptied */
static void drain(SlaveCalls *s)
{
    Py_ssize_t n = py.list_size(s->log_queue);
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *m = py.list_get(s->log_queue, i); /* borrowed */
        PyObject *status = m ? py.attr(m, "status") : NULL;
        PyObject *category = m ? py.attr(m, "category") : NULL;
        PyObject *msg = m ? py.attr(m, "msg") : NULL;
        long st = status ? py.long_as(status) : fmi2Error;
        const char *cat = category ? py.utf8(category) : NULL; /* None: no text */
        const char *text = msg ? py.utf8(msg) : NULL;
        if (py.occurred())
            py.clear();
        s->note(s->env, s->name, st >= fmi2OK && st <= fmi2Pending ? (fmi2Status)st : fmi2Error, cat ? cat : "",
                "%s", text ? text : "(a message of the model that could not be read)");
        py.decref(status), py.decref(category), py.decref(msg);
    }
    if (n > 0)
        py.list_set_slice(s->log_queue, 0, n, NULL);
    if (py.occurred())
        py.clear();
}

/* a Python exception out of a model method (the template lets none out): fmi2Fatal, as pythonfmu makes it, with
 * the exception's type and text */
static fmi2Status raised(SlaveCalls *s, const char *function)
{
    PyObject *type = NULL, *value = NULL, *trace = NULL;
    py.fetch(&type, &value, &trace);
    PyObject *name = type ? py.attr(type, "__name__") : NULL;
    PyObject *text = value ? py.str(value) : NULL;
    const char *a = name ? py.utf8(name) : NULL, *b = text ? py.utf8(text) : NULL;
    s->note(s->env, s->name, fmi2Fatal, "logStatusFatal", "%s: the model's Python method raised %s: %s", function,
            a ? a : "an exception", b ? b : "");
    py.decref(name), py.decref(text), py.decref(type), py.decref(value), py.decref(trace);
    py.clear();
    return fmi2Fatal;
}

fmi2Status slave_calls_get_real(SlaveCalls *s, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    int gil = py.ensure();
    PyObject *vrs, *args = vr_args(s, vr, nvr, &vrs);
    PyObject *out = args ? py.call(s->get_real, args, NULL) : NULL;
    fmi2Status status = fmi2OK;
    if (out == NULL) {
        status = raised(s, "fmi2GetReal");
    } else {
        if (py.list_size(out) != (Py_ssize_t)nvr) { /* not a list of nvr values */
            py.clear();
            s->note(s->env, s->name, fmi2Fatal, "logStatusFatal", "%s", "fmi2GetReal: the model's get_real "
                    "returned no list of as many values as value references");
            status = fmi2Fatal;
        } else {
            for (size_t i = 0; i < nvr; i++) {
                double x = py.float_as(py.list_get(out, (Py_ssize_t)i));
                if (x == -1.0 && py.occurred()) {
                    status = raised(s, "fmi2GetReal");
                    break;
                }
                value[i] = x;
            }
        }
        py.decref(out);
    }
    drain(s);
    py.release(gil);
    return status;
}

fmi2Status slave_calls_set_real(SlaveCalls *s, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[])
{
    int gil = py.ensure();
    PyObject *vrs, *cached = vr_args(s, vr, nvr, &vrs);
    PyObject *values = cached ? py.list_new((Py_ssize_t)nvr) : NULL;
    for (size_t i = 0; values != NULL && i < nvr; i++) {
        PyObject *x = py.float_from(value[i]);
        if (x == NULL || py.list_set(values, (Py_ssize_t)i, x) != 0) {
            py.decref(values);
            values = NULL;
        }
    }
    PyObject *args = values ? py.tuple_new(2) : NULL;
    if (args != NULL) {
        py.incref(vrs);
        py.tuple_set(args, 0, vrs);
        py.tuple_set(args, 1, values);
    } else {
        py.decref(values);
    }
    PyObject *out = args ? py.call(s->set_real, args, NULL) : NULL;
    fmi2Status status = out != NULL ? fmi2OK : raised(s, "fmi2SetReal");
    py.decref(out), py.decref(args);
    drain(s);
    py.release(gil);
    return status;
}

fmi2Status slave_calls_do_step(SlaveCalls *s, fmi2Real t, fmi2Real h)
{
    int gil = py.ensure();
    PyObject *args = py.tuple_new(2), *a = py.float_from(t), *b = py.float_from(h);
    PyObject *out = NULL;
    if (args != NULL && a != NULL && b != NULL) {
        py.tuple_set(args, 0, a);
        py.tuple_set(args, 1, b);
        out = py.call(s->do_step, args, NULL);
    } else {
        py.decref(a), py.decref(b);
    }
    /* pythonfmu: a step the model refuses (False) is fmi2Discard, which the message it logged makes fmi2Error */
    fmi2Status status = out == NULL ? raised(s, "fmi2DoStep") : py.is_true(out) == 1 ? fmi2OK : fmi2Discard;
    py.decref(out), py.decref(args);
    drain(s);
    py.release(gil);
    return status;
}
