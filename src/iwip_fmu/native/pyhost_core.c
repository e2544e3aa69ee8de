/*
 * pyhost_core.c - the loader core shared by the FMI 2.0 and FMI 3.0 loaders: makes a
 * pythonfmu / pythonfmu3 FMU run in any host that has a CPython 3.10-3.13 within reach,
 * found at run time.
 *
 * pythonfmu's Linux binary uses the Python C API but does not link libpython
 * (PythonFMU #192/#187/#202).  In a Python host (fmpy, libcosimpy) the symbols are already
 * in the process; in a native host (ecos, FMU checkers, C/C++ tools) the dlopen of the
 * binary fails on an undefined symbol, and even with libpython as a DT_NEEDED the Python
 * extension modules the FMU imports do not find the C API, because those look in the
 * process's *global* symbol scope.
 *
 * Compiled with a version file (pyhost_fmi2.c or pyhost_fmi3.c) and a platform part
 * (pyfind_posix.c, pyfind_win32.c) into binaries/<platform>/<id>.so / .dll; pythonfmu's
 * binary is renamed <id>_pythonfmu.so / .dll next to it.  On the first instantiation the
 * platform part finds a CPython (docs/portability.md), makes its C API reachable, points a
 * not yet started interpreter at its own standard library, and loads the real binary;
 * every fmiN* call is then forwarded.  No Python found: the instantiation returns NULL
 * after one message (stderr and the FMI logger) saying what was searched, what was found
 * and how to fix it.
 *
 * A lasting Python thread state per host thread.  pythonfmu wraps every call in
 * PyGILState_Ensure/Release; a host thread with no Python thread state of its own (a C
 * host's main thread, ecos's TBB workers, libcosim's workers) got one created and
 * destroyed per call (a munmap per FMI call).  iwip_thread_enter, at the start of every
 * forwarded call, gives such a thread one thread state on its first call and keeps it:
 * PyGILState_Ensure (creates it, takes the GIL) then PyEval_SaveThread (releases the GIL,
 * the state stays with gilstate counter 1), so pythonfmu's own Ensure/Release find it and
 * only take and release the GIL.  When the thread ends (POSIX: a thread-specific key's
 * destructor) the state is deleted (PyEval_RestoreThread + PyGILState_Release to counter
 * 0), unless Python is no longer initialised or is finalising (Py_Finalize deletes every
 * thread state itself; PythonFMU #229) or the state is not this thread's current one any
 * more (Python was finalised and started again).  Only stable-ABI functions plus the
 * optional Py_IsFinalizing / _Py_IsFinalizing are used, found at run time.
 */
#ifndef _WIN32
#define _GNU_SOURCE
#endif
#include "pyhost_core.h"

#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define IWIP_MAGIC 0x1d3f5a7bu

static void *g_real = NULL;
static char g_error[16384] = "";
static IwipChoice g_choice;
static char g_python[16384] = ""; /* what iwip_loader_python() reports */

/* The stable-ABI functions of the lasting thread state (found once Python is loaded). */
static struct {
    int ready;
    int (*is_initialized)(void);
    int (*is_finalizing)(void); /* Py_IsFinalizing (3.13) or _Py_IsFinalizing (3.10-3.12); may be NULL */
    void *(*this_thread_state)(void);
    int (*ensure)(void);
    void (*release)(int);
    void *(*save)(void);
    void (*restore)(void *);
} g_py;

void iwip_append(char *buf, size_t n, const char *fmt, ...)
{
    size_t len = strlen(buf);
    va_list ap;
    if (len + 3 >= n) return;
    if (len) {
        memcpy(buf + len, "; ", 3);
        len += 2;
    }
    va_start(ap, fmt);
    vsnprintf(buf + len, n - len, fmt, ap);
    va_end(ap);
}

static void resolve_python_api(void)
{
    g_py.is_initialized = (int (*)(void))iwip_pysym("Py_IsInitialized");
    g_py.is_finalizing = (int (*)(void))iwip_pysym("Py_IsFinalizing");
    if (!g_py.is_finalizing) g_py.is_finalizing = (int (*)(void))iwip_pysym("_Py_IsFinalizing");
    g_py.this_thread_state = (void *(*)(void))iwip_pysym("PyGILState_GetThisThreadState");
    g_py.ensure = (int (*)(void))iwip_pysym("PyGILState_Ensure");
    g_py.release = (void (*)(int))iwip_pysym("PyGILState_Release");
    g_py.save = (void *(*)(void))iwip_pysym("PyEval_SaveThread");
    g_py.restore = (void (*)(void *))iwip_pysym("PyEval_RestoreThread");
    g_py.ready = g_py.is_initialized && g_py.this_thread_state && g_py.ensure && g_py.release && g_py.save &&
                 g_py.restore;
}

/* PythonFMU #229, the exit crash ("corrupted double-linked list", "free(): corrupted unsorted
 * chunks"): pythonfmu's binary keeps its interpreter state in a static std::shared_ptr and
 * resets it from an ELF destructor (finalizePythonInterpreter at library unload).  At exit
 * the C++ exit handlers destroy that shared_ptr first, then _dl_fini runs the ELF
 * destructor, which releases the freed control block again: an invalid read and write
 * into the heap, a crash when that memory was reused (valgrind shows it in every C host
 * and in ecospy / libcosim, which load their own copies of the FMU's libraries).  The
 * loader registers an exit handler after loading the binary, so it runs before the
 * binary's C++ exit handlers: it resets the pointer while it is alive (pythonfmu's own
 * finalisation), and the late ELF destructor then finds it empty.  The loader is kept
 * mapped (never unloaded) so that its handler runs at exit and not at a host's dlclose. */
static void finalize_at_exit(void)
{
    void (*fn)(void) = (void (*)(void))iwip_sym(g_real, "finalizePythonInterpreter");
    if (fn) fn();
}

static void load_everything(void)
{
    g_real = iwip_load(&g_choice, g_error, sizeof g_error);
    if (!g_real) return;
    if (iwip_pin_self()) atexit(finalize_at_exit);
    snprintf(g_python, sizeof g_python, "CPython %s from %s (found via %s)%s%s%s%s", g_choice.version,
             g_choice.lib[0] ? g_choice.lib : "the host process", g_choice.via,
             g_choice.program[0] ? ", program name " : "", g_choice.program, g_choice.home[0] ? ", home " : "",
             g_choice.home);
    resolve_python_api();
}

void *iwip_real_sym(const char *name)
{
    iwip_once(load_everything);
    return iwip_sym(g_real, name);
}

const char *iwip_load_error(void)
{
    return g_error;
}

const char *iwip_python_text(void)
{
    return g_python;
}

/* The Python this FMU runs in, once loaded ("" before the first instantiation). */
EXPORT const char *iwip_loader_python(void)
{
    return g_python;
}

/* `iwip-fmu doctor`: the same search, loading nothing. Writes "key=value" lines (found,
 * version, lib, via, program, home, searched) into `out`; returns 1 if a Python was found. */
EXPORT int iwip_loader_probe(char *out, size_t n)
{
    IwipChoice c;
    static char report[16384];
    int found = iwip_probe(&c, report, sizeof report);
    snprintf(out, n, "found=%d\nversion=%s\nlib=%s\nvia=%s\nprogram=%s\nhome=%s\nrange=%s\nsearched=%s\n", found,
             found ? c.version : "", found ? c.lib : "", found ? c.via : "", found ? c.program : "",
             found ? c.home : "", IWIP_RANGE, report);
    return found;
}

/* pythonfmu's own export: iwip_fmu.host calls it from an atexit hook (PythonFMU #229). */
EXPORT void finalizePythonInterpreter(void)
{
    void (*fn)(void) = (void (*)(void))iwip_sym(g_real, "finalizePythonInterpreter");
    if (fn) fn();
}

/* ------------------------------------------------------------------ thread states */

/* Python is running and not shutting down: a thread state may be made or deleted. */
static int python_alive(void)
{
    return g_py.ready && g_py.is_initialized() && !(g_py.is_finalizing && g_py.is_finalizing());
}

/* The calling thread ends: delete the thread state iwip_thread_enter made for it. */
static void thread_ended(void *tstate)
{
    if (!tstate || !python_alive()) return;          /* Py_Finalize deleted it (or will) */
    if (g_py.this_thread_state() != tstate) return;  /* not ours any more (Python restarted) */
    g_py.restore(tstate);                            /* take the GIL with it */
    g_py.release(1 /* PyGILState_UNLOCKED */);       /* counter 1 -> 0: cleared, deleted, GIL released */
}

void iwip_thread_enter(void)
{
    void *tstate;
    if (!python_alive()) return;           /* before pythonfmu started Python, or at exit */
    if (g_py.this_thread_state()) return;  /* a Python thread, or one already given a state */
    /* A thread without a state cannot hold the GIL: Ensure makes one and takes the GIL,
     * SaveThread releases it and keeps the state (counter 1). */
    (void)g_py.ensure();
    tstate = g_py.save();
    iwip_tls_set(tstate, thread_ended);
}

/* ------------------------------------------------------------------ the instance record */

IwipRecord *iwip_record_new(size_t size, const char *name, IwipEmit emit)
{
    IwipRecord *r = (IwipRecord *)calloc(1, size);
    if (!r) return NULL;
    if (!(r->name = strdup(name ? name : ""))) {
        free(r);
        return NULL;
    }
    r->magic = IWIP_MAGIC;
    r->emit = emit;
    return r;
}

IwipRecord *iwip_rec(void *c)
{
    IwipRecord *r = (IwipRecord *)c;
    return (r && r->magic == IWIP_MAGIC) ? r : NULL;
}

void iwip_record_free(IwipRecord *r)
{
    size_t i;
    r->magic = 0;
    for (i = 0; i < r->n_categories; i++) free(r->categories[i]);
    free(r->name);
    free(r);
}

static int category_enabled(const IwipRecord *r, const char *category)
{
    size_t i;
    if (r->n_categories == 0) return 1;
    for (i = 0; i < r->n_categories; i++)
        if (category && strcmp(r->categories[i], category) == 0) return 1;
    return 0;
}

static void emit_filtered(IwipRecord *r, const char *name, int status, const char *category, const char *text)
{
    if (status < IWIP_WARNING && !(r->logging_on && category_enabled(r, category))) return;
    r->emit(r, name ? name : r->name, status, category, text);
}

void iwip_forward(IwipRecord *r, int status, const char *category, const char *text)
{
    emit_filtered(r, NULL, status, category, text);
}

void iwip_note(IwipRecord *r, const char *name, int status, const char *category, const char *text)
{
    if (status >= IWIP_ERROR) snprintf(r->last_problem, sizeof r->last_problem, "%s", text);
    if (status == IWIP_ERROR && category && strcmp(category, "logStatusError") == 0) {
        r->n_errors++;
        if (!r->in_error && !r->quiet) {
            r->in_error = 1;
            snprintf(r->first_error, sizeof r->first_error, "%s", text);
        }
    }
    emit_filtered(r, name, status, category, text);
}

int iwip_refuse(IwipRecord *r, const char *fn)
{
    char buf[IWIP_MSG];
    snprintf(buf, sizeof buf, "%s: instance is in error state after: %s", fn, r->first_error);
    iwip_forward(r, IWIP_ERROR, "logStatusError", buf);
    return IWIP_ERROR;
}

int iwip_after(IwipRecord *r, int st, unsigned n0)
{
    if (st == IWIP_FATAL) {
        r->fatal = 1;
        return IWIP_FATAL;
    }
    if (r->n_errors != n0 && st < IWIP_ERROR) return IWIP_ERROR;
    return st;
}

int iwip_after_reset(IwipRecord *r, int st, unsigned n0)
{
    st = iwip_after(r, st, n0);
    if (st <= IWIP_WARNING) { /* a fresh Python instance: out of the error state */
        r->in_error = 0;
        r->first_error[0] = 0;
    }
    return st;
}

int iwip_set_debug_logging(IwipRecord *r, int on, size_t n, const char *const cat[])
{
    size_t i;
    if (!r) return IWIP_ERROR;
    for (i = 0; i < r->n_categories; i++) free(r->categories[i]);
    r->n_categories = 0;
    r->logging_on = on != 0;
    for (i = 0; cat && i < n && i < IWIP_MAX_CATEGORIES; i++)
        if (cat[i] && (r->categories[r->n_categories] = strdup(cat[i]))) r->n_categories++;
    return IWIP_OK;
}

void iwip_instantiate_failed(IwipRecord *r, const char *fn, const char *family)
{
    char buf[IWIP_MSG];
    snprintf(buf, sizeof buf,
             "%s failed in %s: %s%s (can that Python import what the FMU imports? `iwip-fmu doctor FMU` checks)", fn,
             g_python, r->last_problem[0] ? r->last_problem : family, r->last_problem[0] ? "" : " gave no reason");
    fprintf(stderr, "[%s] %s\n", r->name, buf);
    iwip_forward(r, IWIP_ERROR, "logStatusError", buf);
}

const char *iwip_no_python(const char *instanceName, const char *fn, const char *family)
{
    if (!g_error[0]) snprintf(g_error, sizeof g_error, "pyhost_loader: %s missing in the %s binary", fn, family);
    /* stderr too: not every host shows FMI log messages (ecos does not) */
    fprintf(stderr, "[%s] %s failed: %s\n", instanceName ? instanceName : "FMU", fn, g_error);
    return g_error;
}
