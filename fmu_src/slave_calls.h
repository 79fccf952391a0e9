/* Direct calls of a hydrocosim model's Python methods (slave_calls.c). */
#ifndef HYDROCOSIM_SLAVE_CALLS_H
#define HYDROCOSIM_SLAVE_CALLS_H

#include <stddef.h>

#include "fmi2Functions.h"

#define SLAVE_CALLS_CACHED 8 /* value-reference lists kept as Python tuples, per instance */

/* One instance's model object as its bound methods, or all NULL (then every call goes through pythonfmu). */
typedef struct {
    void *get_real, *set_real, *do_step, *log_queue; /* Python objects, owned */
    struct {
        size_t n;
        fmi2ValueReference *vr;
        void *vrs;  /* the tuple of vr */
        void *args; /* (vrs,) */
    } cached[SLAVE_CALLS_CACHED];
    int next;
    fmi2CallbackLogger note; /* where the model's messages go, with env and name */
    void *env;
    char name[256];
} SlaveCalls;

/* Right after pythonfmu instantiated `name` (or reset it): find its model object. No-op where it is not found. */
void slave_calls_attach(SlaveCalls *s, const char *name, fmi2CallbackLogger note, void *env);

/* Before pythonfmu frees or resets the instance: the references released (the name stays). */
void slave_calls_detach(SlaveCalls *s);

/* Whether the calls below may be used for this instance. */
int slave_calls_on(const SlaveCalls *s);

/* The FMI calls, made on the model object as pythonfmu's binary makes them, its messages passed to note. */
fmi2Status slave_calls_get_real(SlaveCalls *s, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]);
fmi2Status slave_calls_set_real(SlaveCalls *s, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]);
fmi2Status slave_calls_do_step(SlaveCalls *s, fmi2Real t, fmi2Real h);

#endif
