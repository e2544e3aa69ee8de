/*
 * pyhost.h - what the loader core (pyhost_core.c, platform- and FMI-version-neutral) needs
 * from the platform part: pyfind_posix.c (Linux, dlopen) or pyfind_win32.c (Windows,
 * LoadLibrary).
 *
 * The platform part finds a CPython (the search order is in docs/portability.md), makes its
 * C API reachable for pythonfmu's binary, points a not yet started interpreter at its own
 * standard library, and loads pythonfmu's binary (renamed <id>_pythonfmu.so / .dll next to
 * the loader).
 */
#ifndef IWIP_PYHOST_H
#define IWIP_PYHOST_H

#include <stddef.h>

/* The CPython minor versions the loader accepts (3.IWIP_PY_MIN .. 3.IWIP_PY_MAX), newest
 * first when searching; tests/test_portability.py proves the range. */
#ifndef IWIP_PY_MIN
#define IWIP_PY_MIN 10
#endif
#ifndef IWIP_PY_MAX
#define IWIP_PY_MAX 13
#endif
#define IWIP_STR_(x) #x
#define IWIP_STR(x) IWIP_STR_(x)
#define IWIP_RANGE "3." IWIP_STR(IWIP_PY_MIN) "-3." IWIP_STR(IWIP_PY_MAX)

#ifdef _WIN32
#define EXPORT __declspec(dllexport)
#else
#define EXPORT __attribute__((visibility("default")))
#endif

/* What the search found (or, in a dry run, would load). */
typedef struct {
    char lib[4096];    /* the libpython / python3X.dll, "" for the host's own interpreter */
    char via[256];     /* which step of the search found it */
    char version[32];  /* "3.12" */
    char program[4096]; /* program name given to Py_SetProgramName, "" if none */
    char home[4096];   /* home given to Py_SetPythonHome, "" if none */
} IwipChoice;

/* Find and load a Python, then pythonfmu's binary. Returns the binary's handle, or NULL with
 * `err` saying what was searched, what was found and how to fix it. `choice` receives the
 * Python used. Called once (iwip_once). */
void *iwip_load(IwipChoice *choice, char *err, size_t n);
/* The same search without loading anything (no dlopen / LoadLibrary of a Python); returns
 * 1 when a Python was found. For `iwip-fmu doctor`. */
int iwip_probe(IwipChoice *choice, char *report, size_t n);
void *iwip_sym(void *module, const char *name);
void iwip_once(void (*fn)(void));

/* A symbol of the Python C API of the interpreter iwip_load found (NULL before, or if
 * missing): the stable-ABI functions the core uses for the per-thread state. */
void *iwip_pysym(const char *name);

/* Keep the loader mapped for the rest of the process (POSIX: RTLD_NODELETE); returns 1 where
 * its exit handler then runs at process exit only (POSIX), 0 where none is registered. */
int iwip_pin_self(void);

/* The per-thread slot of the lasting Python thread state (pyhost_core.c). iwip_tls_set
 * stores `value` for the calling thread; `at_exit` (given once, at the first set) is called
 * with it when that thread ends (POSIX: a pthread key destructor; the loader is then kept
 * mapped, RTLD_NODELETE, so the destructor stays callable after a host's dlclose). On
 * Windows no destructor runs: a thread's state lives until Python is finalised (one per
 * thread, never one per call). */
void iwip_tls_set(void *value, void (*at_exit)(void *));
void *iwip_tls_get(void);

/* appends "; " + formatted text to buf (bounded) */
void iwip_append(char *buf, size_t n, const char *fmt, ...);

#endif
