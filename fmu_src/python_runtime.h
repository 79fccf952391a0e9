/* The Python runtime of a hydrocosim FMU (python_runtime.c). */
#ifndef HYDROCOSIM_PYTHON_RUNTIME_H
#define HYDROCOSIM_PYTHON_RUNTIME_H

#include <stddef.h>

/* Make sure an initialized Python is in the process, loading and starting one if needed (resources:
 * the FMU's resources folder, with python_runtime.txt). 0 on success, else -1 with error set to
 * what was looked for and how to point the FMU to a Python. Not thread-safe: call once, serialized. */
int python_runtime_ensure(const char *resources, char *error, size_t n);

/* At process exit: finalize an interpreter that python_runtime_ensure started (nothing otherwise). */
void python_runtime_stop(void);

#endif
