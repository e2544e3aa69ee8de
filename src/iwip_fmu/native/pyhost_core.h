/*
 * pyhost_core.h - the loader core (pyhost_core.c) shared by the FMI 2.0 and FMI 3.0 loaders
 * (pyhost_fmi2.c, pyhost_fmi3.c).  A version file holds only what the standard names
 * differently: the exported fmiN* functions, their types and the logger signature.
 *
 * The core finds the Python (through the platform part, pyhost.h), loads pythonfmu's
 * binary, keeps the instance record (a slave's logged error becomes a real Error status,
 * the error state, Fatal), filters the log for the host, and gives every host thread one
 * lasting Python thread state (iwip_thread_enter).
 */
#ifndef IWIP_PYHOST_CORE_H
#define IWIP_PYHOST_CORE_H

#include "pyhost.h"

/* Status values common to FMI 2.0 and 3.0 (fmi2Status / fmi3Status). */
enum { IWIP_OK = 0, IWIP_WARNING = 1, IWIP_DISCARD = 2, IWIP_ERROR = 3, IWIP_FATAL = 4 };

#define IWIP_MAX_CATEGORIES 64
#define IWIP_MSG 8192

typedef struct IwipRecord IwipRecord;
/* The version file's way to hand a message to the host's logger. */
typedef void (*IwipEmit)(IwipRecord *r, const char *name, int status, const char *category, const char *text);

/* ------------------------------------------------------------------ the instance record
 * fmiNInstantiate returns a record (the version file's Instance, whose first member is
 * this), not pythonfmu's instance.  pythonfmu gets the loader's logger with the record as
 * its environment; the logger (iwip_note) counts the messages of status Error with
 * category "logStatusError" (iwip_fmu.slave.fmi2/fmi3 AdapterSlave.fail): a call during
 * which one arrives returns Error, and the instance stays in the error state (FMI 2.0
 * section 2.1.5, FMI 3.0 section 2.3.1: then only getters, Reset and FreeInstance are
 * allowed; the others return Error without reaching pythonfmu).  After Fatal (a Python
 * exception: pythonfmu's handler has already released the Python instance, its destructor
 * would release it a second time) nothing is forwarded any more, FreeInstance included:
 * the dead C++ instance is left allocated instead of being freed twice. */
struct IwipRecord {
    unsigned magic;
    void *real;      /* pythonfmu's instance */
    IwipEmit emit;   /* to the host */
    char *name;
    int logging_on;  /* host's loggingOn / fmiNSetDebugLogging */
    size_t n_categories;
    char *categories[IWIP_MAX_CATEGORIES];
    unsigned n_errors; /* logStatusError messages so far */
    int in_error;
    int fatal;
    int quiet; /* during a PURE call: an error is counted, the error state is not entered */
    char first_error[2048];
    char last_problem[2048]; /* last message of status Error or Fatal (any category) */
};

/* A new record of `size` bytes (the version's Instance), zeroed, named; NULL when out of memory. */
IwipRecord *iwip_record_new(size_t size, const char *name, IwipEmit emit);
void iwip_record_free(IwipRecord *r);
/* The record behind an instance handle, NULL if it is not one. */
IwipRecord *iwip_rec(void *c);

/* A symbol of pythonfmu's binary; the first call finds Python and loads the binary. */
void *iwip_real_sym(const char *name);
/* Why loading failed ("" when it did not). */
const char *iwip_load_error(void);
/* The Python this FMU runs in, "" before the first instantiation. */
const char *iwip_python_text(void);

/* The loader's logger, after the version file formatted the text. */
void iwip_note(IwipRecord *r, const char *name, int status, const char *category, const char *text);
/* To the host: Warning and worse always, the rest when the host enabled (debug) logging for the category. */
void iwip_forward(IwipRecord *r, int status, const char *category, const char *text);
/* A call refused in the error state (logged, returns Error). */
int iwip_refuse(IwipRecord *r, const char *fn);
/* The status a forwarded call returns: Error if the slave logged an error during it. */
int iwip_after(IwipRecord *r, int st, unsigned n0);
/* After pythonfmu's Reset (or a RESTORE call) returned st: a success leaves the error state. */
int iwip_after_reset(IwipRecord *r, int st, unsigned n0);
/* fmiNSetDebugLogging: the host's settings are the loader's filter. */
int iwip_set_debug_logging(IwipRecord *r, int on, size_t n, const char *const cat[]);
/* The message of an instantiation that failed in pythonfmu (Python found, the FMU's code did not start). */
void iwip_instantiate_failed(IwipRecord *r, const char *fn, const char *family);
/* The message of an instantiation that failed before pythonfmu (no Python, no binary): into buf. */
const char *iwip_no_python(const char *instanceName, const char *fn, const char *family);

/* Give the calling thread a lasting Python thread state if it has none (see pyhost_core.c). */
void iwip_thread_enter(void);

/* The kinds of forwarded calls.  GETTER: allowed in the error state; STATEFUL: refused
 * there; RESTORE (fmiNSetFMUstate): allowed there, and a successful one leaves it (FMI 2.0
 * section 2.1.3: after an error a formerly stored state may be restored); PURE (get, free,
 * serialise, deserialise an FMU state): allowed there, a logged error returns Error but
 * does not put the instance into the error state (the call does not change the instance). */
#define GETTER 0
#define STATEFUL 1
#define RESTORE 2
#define PURE 3

/* The common start of a forwarded call: returns -1 to go on (fn resolved, the thread has a
 * Python thread state), else the status to return. */
static inline int iwip_begin(IwipRecord *r, int kind, const char *name, void **fn)
{
    if (!r) return IWIP_ERROR;
    if (r->fatal) return IWIP_FATAL;
    if (kind == STATEFUL && r->in_error) return iwip_refuse(r, name);
    if (!*fn && !(*fn = iwip_real_sym(name))) return IWIP_ERROR;
    iwip_thread_enter();
    return -1;
}

/* One forwarded fmiN* function: `T` the status type, `params` its parameter list (the
 * instance named `c`), `args` pythonfmu's arguments (its instance is r->real). */
#define IWIP_FWD(T, kind, name, params, args)                                  \
    EXPORT T name params                                                       \
    {                                                                          \
        static T(*fn) params = NULL;                                           \
        IwipRecord *r = iwip_rec(c);                                           \
        int st = iwip_begin(r, kind, #name, (void **)&fn);                     \
        unsigned n0;                                                           \
        if (st >= 0) return (T)st;                                             \
        n0 = r->n_errors;                                                      \
        r->quiet = kind == PURE;                                               \
        st = fn args;                                                          \
        r->quiet = 0;                                                          \
        return (T)(kind == RESTORE ? iwip_after_reset(r, st, n0) : iwip_after(r, st, n0)); \
    }

#endif
