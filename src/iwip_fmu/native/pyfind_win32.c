/*
 * pyfind_win32.c - the Windows half of the loader (cross-compiled with mingw-w64 into
 * binaries/win64/<id>.dll): find a CPython 3.10-3.13 at run time, load its python3X.dll
 * and python3.dll (pythonfmu's DLL imports python3.dll, the stable ABI, by name: once a
 * python3.dll is loaded, that import binds to it), load pythonfmu's DLL.
 *
 * Search order (the first hit is used):
 *   0. a Python already in the process (python3X.dll or python3.dll loaded: Python hosts);
 *   1. %IWIP_FMU_LIBPYTHON%: a python3X.dll, or the folder / python.exe of an installation.
 *      Set but unusable is an error;
 *   2. python3X.dll (X = 13 down to 10) in the folders of PATH;
 *   3. the py launcher's registry entries (PEP 514): HKCU, then HKLM,
 *      Software\Python\PythonCore\3.X\InstallPath, newest first.
 * The interpreter's home is set to the installation folder (Py_SetPythonHome) when it
 * holds Lib\os.py, so that its own standard library is used.
 *
 * Tested under wine (tests/test_portability.py): the DLL loads, exports every fmi2*
 * function, answers fmi2GetVersion / fmi2GetTypesPlatform, and without a Windows Python
 * fmi2Instantiate returns NULL with the message. Running the model in a Windows Python is
 * NOT tested (no Windows Python here).
 */
#ifndef _WIN32_WINNT
#define _WIN32_WINNT 0x0601
#endif
#include "pyhost.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <wchar.h>
#include <windows.h>

#define IWIP_REAL_SUFFIX L"_pythonfmu.dll"
#define WPATH 4096

typedef struct {
    int dry;
    IwipChoice *c;
    char *report;
    size_t n;
} Search;

static void (*g_once_fn)(void);

static BOOL CALLBACK once_cb(PINIT_ONCE once, PVOID param, PVOID *ctx)
{
    (void)once;
    (void)param;
    (void)ctx;
    g_once_fn();
    return TRUE;
}

void iwip_once(void (*fn)(void))
{
    static INIT_ONCE once = INIT_ONCE_STATIC_INIT;
    g_once_fn = fn;
    InitOnceExecuteOnce(&once, once_cb, NULL, NULL);
}

void *iwip_sym(void *module, const char *name)
{
    return module ? (void *)GetProcAddress((HMODULE)module, name) : NULL;
}

static HMODULE g_python_dll; /* the python3X.dll iwip_load uses */

/* pythonfmu's DLL finalises from DllMain (DLL_PROCESS_DETACH), not from a C++ exit handler
 * racing an ELF destructor: nothing to reorder on Windows. */
int iwip_pin_self(void)
{
    return 0;
}

void *iwip_pysym(const char *name)
{
    return g_python_dll ? (void *)GetProcAddress(g_python_dll, name) : NULL;
}

/* No destructor on Windows (a thread-exit callback would run under the loader lock or
 * during ExitProcess, where taking the GIL can deadlock): a thread's state stays until
 * Python is finalised. */
static DWORD g_tls = TLS_OUT_OF_INDEXES;

void iwip_tls_set(void *value, void (*at_exit)(void *))
{
    (void)at_exit;
    if (g_tls != TLS_OUT_OF_INDEXES) TlsSetValue(g_tls, value);
}

void *iwip_tls_get(void)
{
    return g_tls == TLS_OUT_OF_INDEXES ? NULL : TlsGetValue(g_tls);
}

static void narrow(const wchar_t *w, char *out, size_t n)
{
    if (!WideCharToMultiByte(CP_UTF8, 0, w, -1, out, (int)n, NULL, NULL)) snprintf(out, n, "?");
}

static int is_file(const wchar_t *p)
{
    DWORD a = GetFileAttributesW(p);
    return a != INVALID_FILE_ATTRIBUTES && !(a & FILE_ATTRIBUTE_DIRECTORY);
}

static int is_dir(const wchar_t *p)
{
    DWORD a = GetFileAttributesW(p);
    return a != INVALID_FILE_ATTRIBUTES && (a & FILE_ATTRIBUTE_DIRECTORY);
}

static void dirname_w(wchar_t *p)
{
    wchar_t *s = wcsrchr(p, L'\\'), *t = wcsrchr(p, L'/');
    if (t > s) s = t;
    if (s) *s = 0;
}

static int minor_from_version(const char *v)
{
    return (v && v[0] == '3' && v[1] == '.') ? atoi(v + 2) : -1;
}

/* python3X.dll in `dir` for X in range, newest first: writes its path, returns X or -1 */
static int dll_in(const wchar_t *dir, wchar_t *out)
{
    int minor;
    for (minor = IWIP_PY_MAX; minor >= IWIP_PY_MIN; minor--) {
        _snwprintf(out, WPATH, L"%ls\\python3%d.dll", dir, minor);
        out[WPATH - 1] = 0;
        if (is_file(out)) return minor;
    }
    return -1;
}

/* Load python3X.dll (then python3.dll next to it) and record the choice. */
static int candidate(Search *s, const wchar_t *dll, const char *via, int strict)
{
    IwipChoice *c = s->c;
    wchar_t dir[WPATH], stable[WPATH], landmark[WPATH];
    char a[WPATH];
    int minor = -1;
    narrow(dll, a, sizeof a);
    if (!is_file(dll)) {
        iwip_append(s->report, s->n, "%s: %s: no such file", via, a);
        return 0;
    }
    wcsncpy(dir, dll, WPATH - 1);
    dir[WPATH - 1] = 0;
    dirname_w(dir);
    if (!s->dry) {
        HMODULE h = LoadLibraryExW(dll, NULL, LOAD_WITH_ALTERED_SEARCH_PATH);
        const char *(*get_version)(void);
        if (!h) {
            iwip_append(s->report, s->n, "%s: %s: LoadLibrary failed (error %lu)", via, a, (unsigned long)GetLastError());
            return 0;
        }
        get_version = (const char *(*)(void))GetProcAddress(h, "Py_GetVersion");
        minor = get_version ? minor_from_version(get_version()) : -1;
        if (minor < 0 || (!strict && (minor < IWIP_PY_MIN || minor > IWIP_PY_MAX))) {
            iwip_append(s->report, s->n, "%s: %s is not a CPython " IWIP_RANGE, via, a);
            FreeLibrary(h);
            return 0;
        }
        _snwprintf(stable, WPATH, L"%ls\\python3.dll", dir);
        stable[WPATH - 1] = 0;
        if (!LoadLibraryExW(stable, NULL, LOAD_WITH_ALTERED_SEARCH_PATH)) {
            char b[WPATH];
            narrow(stable, b, sizeof b);
            iwip_append(s->report, s->n, "%s: %s: cannot load %s, which pythonfmu's DLL imports", via, a, b);
            FreeLibrary(h);
            return 0;
        }
    } else {
        const wchar_t *base = wcsrchr(dll, L'\\');
        base = base ? base + 1 : dll;
        if (swscanf(base, L"python3%d.dll", &minor) != 1) minor = -1;
    }
    snprintf(c->lib, sizeof c->lib, "%s", a);
    snprintf(c->via, sizeof c->via, "%s", via);
    snprintf(c->version, sizeof c->version, "3.%d", minor);
    c->program[0] = c->home[0] = 0;
    _snwprintf(landmark, WPATH, L"%ls\\Lib\\os.py", dir);
    landmark[WPATH - 1] = 0;
    if (is_file(landmark)) narrow(dir, c->home, sizeof c->home);
    return 1;
}

static int from_env(Search *s, const wchar_t *env)
{
    wchar_t dir[WPATH], dll[WPATH];
    size_t len = wcslen(env);
    if (len > 4 && _wcsicmp(env + len - 4, L".dll") == 0) return candidate(s, env, "IWIP_FMU_LIBPYTHON", 1);
    wcsncpy(dir, env, WPATH - 1);
    dir[WPATH - 1] = 0;
    if (!is_dir(dir)) dirname_w(dir); /* python.exe -> its folder */
    if (dll_in(dir, dll) < 0) {
        char a[WPATH];
        narrow(env, a, sizeof a);
        iwip_append(s->report, s->n, "IWIP_FMU_LIBPYTHON: no python3%d.dll .. python3%d.dll in the folder of %s",
                    IWIP_PY_MAX, IWIP_PY_MIN, a);
        return 0;
    }
    return candidate(s, dll, "IWIP_FMU_LIBPYTHON", 1);
}

static int from_path(Search *s)
{
    static wchar_t path[32768];
    wchar_t dir[WPATH], dll[WPATH];
    wchar_t *p, *e;
    DWORD n = GetEnvironmentVariableW(L"PATH", path, sizeof path / sizeof path[0]);
    if (n == 0 || n >= sizeof path / sizeof path[0]) path[0] = 0;
    for (p = path; *p; p = *e ? e + 1 : e) {
        size_t len;
        e = wcschr(p, L';');
        if (!e) e = p + wcslen(p);
        len = (size_t)(e - p);
        if (len == 0 || len >= WPATH - 20) continue;
        wmemcpy(dir, p, len);
        dir[len] = 0;
        if (dll_in(dir, dll) >= 0 && candidate(s, dll, "the folders of PATH", 0)) return 1;
    }
    iwip_append(s->report, s->n, "python3%d.dll .. python3%d.dll in the folders of PATH: none", IWIP_PY_MAX, IWIP_PY_MIN);
    return 0;
}

static int from_registry(Search *s)
{
    static const HKEY roots[] = {HKEY_CURRENT_USER, HKEY_LOCAL_MACHINE};
    static const char *const root_names[] = {"HKCU", "HKLM"};
    int minor, r;
    for (minor = IWIP_PY_MAX; minor >= IWIP_PY_MIN; minor--) {
        for (r = 0; r < 2; r++) {
            wchar_t key[128], dir[WPATH], dll[WPATH];
            DWORD size = sizeof dir;
            char via[128];
            _snwprintf(key, 128, L"Software\\Python\\PythonCore\\3.%d\\InstallPath", minor);
            key[127] = 0;
            if (RegGetValueW(roots[r], key, NULL, RRF_RT_REG_SZ, NULL, dir, &size) != ERROR_SUCCESS) continue;
            while (wcslen(dir) && (dir[wcslen(dir) - 1] == L'\\' || dir[wcslen(dir) - 1] == L'/'))
                dir[wcslen(dir) - 1] = 0;
            _snwprintf(dll, WPATH, L"%ls\\python3%d.dll", dir, minor);
            dll[WPATH - 1] = 0;
            snprintf(via, sizeof via, "the registry (%s PythonCore\\3.%d)", root_names[r], minor);
            if (candidate(s, dll, via, 0)) return 1;
        }
    }
    iwip_append(s->report, s->n,
                "the py launcher's registry entries HKCU/HKLM Software\\Python\\PythonCore\\3.%d .. 3.%d\\InstallPath: none",
                IWIP_PY_MAX, IWIP_PY_MIN);
    return 0;
}

static int search(Search *s)
{
    static wchar_t env[WPATH];
    DWORD n = GetEnvironmentVariableW(L"IWIP_FMU_LIBPYTHON", env, WPATH);
    if (n > 0 && n < WPATH) {
        int ok = from_env(s, env);
        if (!ok) iwip_append(s->report, s->n, "(IWIP_FMU_LIBPYTHON is set, so nothing else was tried)");
        return ok;
    }
    iwip_append(s->report, s->n, "IWIP_FMU_LIBPYTHON: not set");
    return from_path(s) || from_registry(s);
}

static HMODULE host_python(IwipChoice *c)
{
    int minor;
    for (minor = IWIP_PY_MAX + 5; minor >= 0; minor--) {
        wchar_t name[32];
        HMODULE h;
        _snwprintf(name, 32, L"python3%d.dll", minor);
        name[31] = 0;
        if ((h = GetModuleHandleW(name))) {
            wchar_t path[WPATH];
            if (GetModuleFileNameW(h, path, WPATH)) narrow(path, c->lib, sizeof c->lib);
            snprintf(c->via, sizeof c->via, "the host process");
            snprintf(c->version, sizeof c->version, "3.%d", minor);
            return h;
        }
    }
    return NULL;
}

static void configure(HMODULE py, const IwipChoice *c)
{
    static wchar_t whome[WPATH];
    int (*is_init)(void) = (int (*)(void))GetProcAddress(py, "Py_IsInitialized");
    void (*set_home)(const wchar_t *) = (void (*)(const wchar_t *))GetProcAddress(py, "Py_SetPythonHome");
    if (!c->home[0] || !set_home || (is_init && is_init()) || GetEnvironmentVariableW(L"PYTHONHOME", NULL, 0) > 0)
        return;
    if (MultiByteToWideChar(CP_UTF8, 0, c->home, -1, whome, WPATH)) set_home(whome);
}

static void set_failure(char *err, size_t n, const char *searched)
{
    snprintf(err, n,
             "this FMU runs its model in CPython " IWIP_RANGE " (64-bit python3X.dll and python3.dll) and found none "
             "it can use. Searched: %s. Fix: install a 64-bit CPython " IWIP_RANGE " from python.org, or set "
             "IWIP_FMU_LIBPYTHON to its python3X.dll",
             searched);
}

void *iwip_load(IwipChoice *c, char *err, size_t n)
{
    wchar_t self[WPATH], real[WPATH];
    char searched[8192] = "";
    HMODULE me = NULL, py, module;
    size_t len;
    Search s = {0, c, searched, sizeof searched};
    memset(c, 0, sizeof *c);
    if (!GetModuleHandleExW(GET_MODULE_HANDLE_EX_FLAG_FROM_ADDRESS | GET_MODULE_HANDLE_EX_FLAG_UNCHANGED_REFCOUNT,
                            (LPCWSTR)(void *)&iwip_load, &me) ||
        !GetModuleFileNameW(me, self, WPATH)) {
        snprintf(err, n, "pyhost_loader: cannot find its own path (error %lu)", (unsigned long)GetLastError());
        return NULL;
    }
    len = wcslen(self);
    if (len < 4 || len + wcslen(IWIP_REAL_SUFFIX) >= WPATH || _wcsicmp(self + len - 4, L".dll") != 0) {
        narrow(self, searched, sizeof searched);
        snprintf(err, n, "pyhost_loader: unexpected binary path %s", searched);
        return NULL;
    }
    wmemcpy(real, self, len - 4);
    wcscpy(real + len - 4, IWIP_REAL_SUFFIX);
    if (!(py = host_python(c))) {
        if (!search(&s)) {
            set_failure(err, n, searched);
            return NULL;
        }
        py = GetModuleHandleA(strrchr(c->lib, '\\') ? strrchr(c->lib, '\\') + 1 : c->lib);
    }
    if (py) configure(py, c);
    g_python_dll = py;
    g_tls = TlsAlloc(); /* iwip_load runs once (iwip_once) */
    module = LoadLibraryExW(real, NULL, LOAD_WITH_ALTERED_SEARCH_PATH);
    if (!module) {
        char a[WPATH];
        narrow(real, a, sizeof a);
        snprintf(err, n, "pyhost_loader: found CPython %s (%s, via %s) but cannot load the pythonfmu binary %s (error %lu)",
                 c->version, c->lib[0] ? c->lib : "?", c->via, a, (unsigned long)GetLastError());
    }
    return (void *)module;
}

int iwip_probe(IwipChoice *c, char *report, size_t n)
{
    Search s = {1, c, report, n};
    memset(c, 0, sizeof *c);
    report[0] = 0;
    return search(&s);
}
