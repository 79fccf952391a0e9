/* The Python runtime of a hydrocosim FMU (python_runtime.c). */
#ifndef HYDROCOSIM_PYTHON_RUNTIME_H
#define HYDROCOSIM_PYTHON_RUNTIME_H

#include <stddef.h>

/* Make sure an initialized Python is in the process, loading and starting one if needed (resources:
 * the FMU's resources folder, with python_runtime.txt). 0 on success, else -1 with error set to
 * what was looked for and how to point the FMU to a Python. Not thread-safe: call once, serialized. */
int python_runtime_ensure(const char *resources, char *error, size_t n);

/* Before a call into Python from a host's thread: a thread without a Python thread state (a C host's, whose
 * interpreter python_runtime_ensure started on a thread of its own) is given one, kept for its later calls. */
void python_runtime_enter_thread(void);

/* At process exit: finalize an interpreter that python_runtime_ensure started (nothing otherwise). */
void python_runtime_stop(void);

#endif
