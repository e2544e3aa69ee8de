/*
 * pyhost_loader.c - FMI 2.0 binary that makes a pythonfmu FMU loadable in a native host.
 *
 * pythonfmu's Linux binary uses the Python C API but does not link libpython
 * (PythonFMU #192/#187/#202).  In a Python host (fmpy, libcosimpy) the symbols are
 * already in the process; in a native host (ecos, FMU checkers, C/C++ tools) the
 * dlopen of the binary fails on an undefined symbol, and even with libpython as a
 * DT_NEEDED the Python extension modules (numpy, ...) that the FMU imports do not
 * find the C API, because those look in the process's *global* symbol scope.
 *
 * This file is compiled at FMU build time into binaries/linux64/<id>.so; the original
 * pythonfmu binary is renamed to <id>_pythonfmu.so next to it.  On the first FMI call:
 *   1. if the process already has the Python C API in its global scope
 *      (dlsym(RTLD_DEFAULT, "Py_IsInitialized")), nothing is loaded: a Python host's
 *      interpreter is used, as pythonfmu intends;
 *   2. otherwise libpython is dlopen'ed RTLD_NOW|RTLD_GLOBAL from, in order:
 *      $IWIP_FMU_LIBPYTHON, the build machine's path (IWIP_LIBPYTHON_PATH), the soname
 *      (IWIP_LIBPYTHON_SONAME, through the ordinary library search path);
 *      if no interpreter is running yet (also when the host preloaded libpython), its
 *      program name is set to the build machine's executable ($IWIP_FMU_PYTHON overrides;
 *      not when PYTHONHOME is set) so that its standard library and site-packages (numpy)
 *      are found rather than those of the first python3 on PATH;
 *   3. the real binary is dlopen'ed RTLD_NOW|RTLD_LOCAL and every fmi2* call forwarded
 *      (and pythonfmu's finalizePythonInterpreter, once the real binary is loaded).
 * A failure is reported on stderr and through the FMI logger of fmi2Instantiate, which returns NULL.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <wchar.h>

#ifndef IWIP_LIBPYTHON_PATH
#define IWIP_LIBPYTHON_PATH ""
#endif
#ifndef IWIP_LIBPYTHON_SONAME
#define IWIP_LIBPYTHON_SONAME "libpython3.so"
#endif
#ifndef IWIP_PYTHON_EXECUTABLE
#define IWIP_PYTHON_EXECUTABLE ""
#endif
#define IWIP_REAL_SUFFIX "_pythonfmu.so"
/* Recognised by iwip_fmu.interop.native (bump when the loader changes). */
__attribute__((used)) static const char iwip_loader_id[] = "iwip pyhost_loader 3";

#define EXPORT __attribute__((visibility("default")))

typedef void *fmi2Component;
typedef void *fmi2ComponentEnvironment;
typedef void *fmi2FMUstate;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Integer;
typedef int fmi2Boolean;
typedef char fmi2Char;
typedef const fmi2Char *fmi2String;
typedef char fmi2Byte;
typedef int fmi2Status; /* 0 OK, 1 Warning, 2 Discard, 3 Error, 4 Fatal, 5 Pending */
typedef int fmi2Type;
typedef int fmi2StatusKind;

typedef void (*fmi2CallbackLogger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String, fmi2String, ...);
typedef struct {
    fmi2CallbackLogger logger;
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(fmi2ComponentEnvironment, fmi2Status);
    fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

static pthread_once_t g_once = PTHREAD_ONCE_INIT;
static void *g_real = NULL;
static char g_error[4096] = "";

static void set_error(const char *fmt, const char *a, const char *b)
{
    snprintf(g_error, sizeof g_error, fmt, a ? a : "", b ? b : "");
}

static void *try_libpython(const char *path, char *tried, size_t n)
{
    void *h;
    if (!path || !*path) return NULL;
    h = dlopen(path, RTLD_NOW | RTLD_GLOBAL);
    if (!h) {
        const char *e = dlerror();
        size_t len = strlen(tried);
        snprintf(tried + len, n - len, "%s%s", len ? "; " : "", e ? e : path);
    }
    return h;
}

static void load_everything(void)
{
    Dl_info info;
    char real[4096];
    char tried[2048] = "";
    size_t len;

    if (!dladdr((void *)&load_everything, &info) || !info.dli_fname) {
        set_error("pyhost_loader: cannot find its own path (dladdr failed)%s%s", NULL, NULL);
        return;
    }
    len = strlen(info.dli_fname);
    if (len < 3 || len + sizeof IWIP_REAL_SUFFIX >= sizeof real || strcmp(info.dli_fname + len - 3, ".so") != 0) {
        set_error("pyhost_loader: unexpected binary path %s%s", info.dli_fname, NULL);
        return;
    }
    memcpy(real, info.dli_fname, len - 3);
    strcpy(real + len - 3, IWIP_REAL_SUFFIX);

    {
        void *py = NULL;
        int (*is_init)(void) = (int (*)(void))dlsym(RTLD_DEFAULT, "Py_IsInitialized");
        if (!is_init) {
            /* A native host: bring the Python C API into the global scope. */
            py = try_libpython(getenv("IWIP_FMU_LIBPYTHON"), tried, sizeof tried);
            if (!py) py = try_libpython(IWIP_LIBPYTHON_PATH, tried, sizeof tried);
            if (!py) py = try_libpython(IWIP_LIBPYTHON_SONAME, tried, sizeof tried);
            if (!py) {
                set_error("this FMU embeds Python and needs the shared library " IWIP_LIBPYTHON_SONAME
                          " (built against " IWIP_LIBPYTHON_PATH "), with numpy installed; none could be loaded "
                          "(set IWIP_FMU_LIBPYTHON to its path): %s%s", tried, NULL);
                return;
            }
            is_init = (int (*)(void))dlsym(py, "Py_IsInitialized");
        }
        /* No interpreter running yet (we loaded libpython, or the host preloaded/links it):
         * pythonfmu will start one; point it at the build machine's interpreter so that its
         * standard library and site-packages (numpy) are found, not those of whatever
         * python3 comes first on PATH. */
        if (is_init && !is_init() && getenv("PYTHONHOME") == NULL) {
            void (*set_name)(const wchar_t *) =
                (void (*)(const wchar_t *))dlsym(py ? py : RTLD_DEFAULT, "Py_SetProgramName");
            const char *exe = getenv("IWIP_FMU_PYTHON");
            if (!exe || !*exe) exe = IWIP_PYTHON_EXECUTABLE;
            if (set_name && *exe) {
                static wchar_t wexe[4096];
                if (mbstowcs(wexe, exe, sizeof wexe / sizeof wexe[0] - 1) != (size_t)-1) set_name(wexe);
            }
        }
    }
    g_real = dlopen(real, RTLD_NOW | RTLD_LOCAL);
    if (!g_real) set_error("pyhost_loader: cannot load the pythonfmu binary: %s%s", dlerror(), NULL);
}

static void *sym(const char *name)
{
    pthread_once(&g_once, load_everything);
    return g_real ? dlsym(g_real, name) : NULL;
}

#define FWD(ret, name, params, args, fail)                 \
    EXPORT ret name params                                  \
    {                                                       \
        static ret(*fn) params = NULL;                      \
        if (!fn) fn = (ret(*) params)sym(#name);            \
        if (!fn) return fail;                               \
        return fn args;                                     \
    }

EXPORT const char *fmi2GetTypesPlatform(void)
{
    const char *(*fn)(void) = (const char *(*)(void))sym("fmi2GetTypesPlatform");
    return fn ? fn() : "default";
}

EXPORT const char *fmi2GetVersion(void)
{
    const char *(*fn)(void) = (const char *(*)(void))sym("fmi2GetVersion");
    return fn ? fn() : "2.0";
}

EXPORT fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String guid,
                                     fmi2String resourceLocation, const fmi2CallbackFunctions *functions,
                                     fmi2Boolean visible, fmi2Boolean loggingOn)
{
    fmi2Component (*fn)(fmi2String, fmi2Type, fmi2String, fmi2String, const fmi2CallbackFunctions *,
                        fmi2Boolean, fmi2Boolean) =
        (fmi2Component(*)(fmi2String, fmi2Type, fmi2String, fmi2String, const fmi2CallbackFunctions *,
                          fmi2Boolean, fmi2Boolean))sym("fmi2Instantiate");
    if (!fn) {
        if (!g_error[0]) set_error("pyhost_loader: fmi2Instantiate missing in the pythonfmu binary%s%s", NULL, NULL);
        /* stderr too: not every host shows FMI log messages (ecos does not) */
        fprintf(stderr, "[%s] fmi2Instantiate failed: %s\n", instanceName ? instanceName : "FMU", g_error);
        if (functions && functions->logger)
            functions->logger(functions->componentEnvironment, instanceName, 4, "logStatusFatal", "%s", g_error);
        return NULL;
    }
    return fn(instanceName, fmuType, guid, resourceLocation, functions, visible, loggingOn);
}

/* pythonfmu's own export: iwip_fmu.fmi calls it from an atexit hook (PythonFMU #229). */
EXPORT void finalizePythonInterpreter(void)
{
    void (*fn)(void) = g_real ? (void (*)(void))dlsym(g_real, "finalizePythonInterpreter") : NULL;
    if (fn) fn();
}

FWD(fmi2Status, fmi2SetDebugLogging, (fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]), (c, on, n, cat), 3)
EXPORT void fmi2FreeInstance(fmi2Component c)
{
    void (*fn)(fmi2Component) = (void (*)(fmi2Component))sym("fmi2FreeInstance");
    if (fn) fn(c);
}
FWD(fmi2Status, fmi2SetupExperiment, (fmi2Component c, fmi2Boolean tolDef, fmi2Real tol, fmi2Real t0, fmi2Boolean stopDef, fmi2Real t1), (c, tolDef, tol, t0, stopDef, t1), 3)
FWD(fmi2Status, fmi2EnterInitializationMode, (fmi2Component c), (c), 3)
FWD(fmi2Status, fmi2ExitInitializationMode, (fmi2Component c), (c), 3)
FWD(fmi2Status, fmi2Terminate, (fmi2Component c), (c), 3)
FWD(fmi2Status, fmi2Reset, (fmi2Component c), (c), 3)
FWD(fmi2Status, fmi2GetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]), (c, vr, n, v), 3)
FWD(fmi2Status, fmi2GetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]), (c, vr, n, v), 3)
FWD(fmi2Status, fmi2GetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]), (c, vr, n, v), 3)
FWD(fmi2Status, fmi2GetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]), (c, vr, n, v), 3)
FWD(fmi2Status, fmi2SetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]), (c, vr, n, v), 3)
FWD(fmi2Status, fmi2SetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]), (c, vr, n, v), 3)
FWD(fmi2Status, fmi2SetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]), (c, vr, n, v), 3)
FWD(fmi2Status, fmi2SetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]), (c, vr, n, v), 3)
FWD(fmi2Status, fmi2GetFMUstate, (fmi2Component c, fmi2FMUstate *s), (c, s), 3)
FWD(fmi2Status, fmi2SetFMUstate, (fmi2Component c, fmi2FMUstate s), (c, s), 3)
FWD(fmi2Status, fmi2FreeFMUstate, (fmi2Component c, fmi2FMUstate *s), (c, s), 3)
FWD(fmi2Status, fmi2SerializedFMUstateSize, (fmi2Component c, fmi2FMUstate s, size_t *n), (c, s, n), 3)
FWD(fmi2Status, fmi2SerializeFMUstate, (fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n), (c, s, b, n), 3)
FWD(fmi2Status, fmi2DeSerializeFMUstate, (fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s), (c, b, n, s), 3)
FWD(fmi2Status, fmi2GetDirectionalDerivative, (fmi2Component c, const fmi2ValueReference u[], size_t nu, const fmi2ValueReference z[], size_t nz, const fmi2Real dv[], fmi2Real dz[]), (c, u, nu, z, nz, dv, dz), 3)
FWD(fmi2Status, fmi2SetRealInputDerivatives, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer order[], const fmi2Real v[]), (c, vr, n, order, v), 3)
FWD(fmi2Status, fmi2GetRealOutputDerivatives, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer order[], fmi2Real v[]), (c, vr, n, order, v), 3)
FWD(fmi2Status, fmi2DoStep, (fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noPrior), (c, t, h, noPrior), 3)
FWD(fmi2Status, fmi2CancelStep, (fmi2Component c), (c), 3)
FWD(fmi2Status, fmi2GetStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Status *v), (c, k, v), 3)
FWD(fmi2Status, fmi2GetRealStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Real *v), (c, k, v), 3)
FWD(fmi2Status, fmi2GetIntegerStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Integer *v), (c, k, v), 3)
FWD(fmi2Status, fmi2GetBooleanStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v), (c, k, v), 3)
FWD(fmi2Status, fmi2GetStringStatus, (fmi2Component c, const fmi2StatusKind k, fmi2String *v), (c, k, v), 3)
