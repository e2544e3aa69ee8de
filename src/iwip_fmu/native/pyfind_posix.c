/*
 * pyfind_posix.c - the Linux half of the loader: find a CPython 3.10-3.13 at run time,
 * bring its C API into the process's global scope, load pythonfmu's binary.
 *
 * Search order (docs/portability.md; the first hit is used):
 *   0. a Python already in the process (dlsym(RTLD_DEFAULT, "Py_IsInitialized")): Python
 *      hosts (fmpy, libcosimpy, ecospy) and native hosts that embed Python. A second
 *      libpython in one process cannot work, so nothing below is tried then;
 *   1. $IWIP_FMU_LIBPYTHON: a libpython3.X.so.1.0, or a python3 executable whose sysconfig
 *      names it. Set but unusable is an error (the search does not go on silently);
 *   2. the build machine's libpython: the FMU's resources/iwip_python.txt ("libpython=",
 *      "executable=" lines written at FMU build time; the binary carries no build path);
 *   3. the python3 on PATH: its sysconfig LIBDIR/INSTSONAME, read by running it as a child
 *      process (`python3 -E -S -c ...`), not by starting a second interpreter in the host;
 *   4. libpython3.X.so.1.0 for X = 13 down to 10 in the dynamic linker's search path
 *      (LD_LIBRARY_PATH, ld.so.cache, /lib, /usr/lib) and the usual directories.
 * A found libpython is dlopen'ed RTLD_NOW|RTLD_GLOBAL (the extension modules numpy etc.
 * resolve the C API in the global scope, docs/interop.md). If no interpreter runs yet, its
 * program name is set to the interpreter that belongs to that libpython (sys.executable of
 * the python3 that named it, else <prefix>/bin/python3.X where <prefix>/lib/python3.X/os.py
 * is), or its home to <prefix>, so that its own standard library and site-packages are used.
 * PYTHONHOME, when set, is left to Python.
 *
 * glibc: the symbols glibc 2.34 moved from libdl/libpthread into libc are bound to their
 * GLIBC_2.2.5 versions (and libdl/libpthread linked), so the loader needs no newer glibc
 * than pythonfmu's own binary (iwip_fmu.export.doctor measures both).
 */
#define _GNU_SOURCE
#include "pyhost.h"

#include <dlfcn.h>
#include <errno.h>
#include <fcntl.h>
#include <limits.h>
#include <poll.h>
#include <pthread.h>
#include <signal.h>
#include <spawn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>
#include <wchar.h>

#if defined(__GLIBC__) && defined(__x86_64__)
__asm__(".symver dlopen,dlopen@GLIBC_2.2.5");
__asm__(".symver dlsym,dlsym@GLIBC_2.2.5");
__asm__(".symver dlclose,dlclose@GLIBC_2.2.5");
__asm__(".symver dlerror,dlerror@GLIBC_2.2.5");
__asm__(".symver dladdr,dladdr@GLIBC_2.2.5");
__asm__(".symver pthread_once,pthread_once@GLIBC_2.2.5");
__asm__(".symver pthread_key_create,pthread_key_create@GLIBC_2.2.5");
__asm__(".symver pthread_setspecific,pthread_setspecific@GLIBC_2.2.5");
__asm__(".symver pthread_getspecific,pthread_getspecific@GLIBC_2.2.5");
__asm__(".symver posix_spawn,posix_spawn@GLIBC_2.2.5");
#endif

#ifndef IWIP_LIBPYTHON_PATH
#define IWIP_LIBPYTHON_PATH ""
#endif
#ifndef IWIP_PYTHON_EXECUTABLE
#define IWIP_PYTHON_EXECUTABLE ""
#endif
#define IWIP_REAL_SUFFIX "_pythonfmu.so"
#define IWIP_BUILD_INFO "iwip_python.txt"

extern char **environ;

static const char *const usual_dirs[] = {"/usr/local/lib", "/usr/local/lib64", "/usr/lib64",
                                         "/usr/lib/x86_64-linux-gnu", "/usr/lib", NULL};

typedef struct {
    int dry;           /* probe: look, do not load */
    IwipChoice *c;
    char *report;      /* what was searched / found */
    size_t n;
    void *handle;      /* the dlopen'ed libpython (real mode) */
} Search;

void iwip_once(void (*fn)(void))
{
    static pthread_once_t once = PTHREAD_ONCE_INIT;
    pthread_once(&once, fn);
}

void *iwip_sym(void *module, const char *name)
{
    return module ? dlsym(module, name) : NULL;
}

/* The C API is in the global scope: the host's own interpreter, or the libpython
 * iwip_load opened RTLD_GLOBAL. */
void *iwip_pysym(const char *name)
{
    return dlsym(RTLD_DEFAULT, name);
}

static pthread_key_t g_tls_key;
static int g_tls_ok;
static void (*g_tls_exit)(void *);

static void tls_destructor(void *value)
{
    if (g_tls_exit) g_tls_exit(value);
}

int iwip_pin_self(void)
{
    Dl_info info;
    if (!dladdr((void *)&iwip_pin_self, &info) || !info.dli_fname) return 0;
    return dlopen(info.dli_fname, RTLD_NOW | RTLD_NOLOAD | RTLD_NODELETE) != NULL;
}

static void tls_init(void)
{
    g_tls_ok = pthread_key_create(&g_tls_key, tls_destructor) == 0;
    /* The key's destructor lives in this library: keep it mapped past a host's dlclose. */
    if (g_tls_ok) (void)iwip_pin_self();
}

void iwip_tls_set(void *value, void (*at_exit)(void *))
{
    static pthread_once_t once = PTHREAD_ONCE_INIT;
    g_tls_exit = at_exit;
    pthread_once(&once, tls_init);
    if (g_tls_ok) pthread_setspecific(g_tls_key, value);
}

void *iwip_tls_get(void)
{
    return g_tls_ok ? pthread_getspecific(g_tls_key) : NULL;
}

static int is_file(const char *p, int mode)
{
    return p && *p && access(p, mode) == 0;
}

/* a readable ELF file (dry run: what dlopen would at least be able to open) */
static int is_elf(const char *p)
{
    unsigned char magic[4] = {0};
    int fd = open(p, O_RDONLY | O_CLOEXEC);
    ssize_t r;
    if (fd < 0) return 0;
    r = read(fd, magic, 4);
    close(fd);
    return r == 4 && magic[0] == 0x7f && magic[1] == 'E' && magic[2] == 'L' && magic[3] == 'F';
}

/* "3.X" from a file name holding "python3.X" (libpython3.12.so.1.0, python3.12), else -1 */
static int minor_from_name(const char *path)
{
    const char *b = strrchr(path, '/');
    const char *p = strstr(b ? b : path, "python3.");
    if (!p) return -1;
    p += 8;
    return (*p >= '0' && *p <= '9') ? atoi(p) : -1;
}

static int minor_from_version(const char *v) /* "3.12.1 (main, ...)" */
{
    return (v && v[0] == '3' && v[1] == '.') ? atoi(v + 2) : -1;
}

static int in_range(int minor)
{
    return minor >= IWIP_PY_MIN && minor <= IWIP_PY_MAX;
}

/* <prefix> with <prefix>/lib{,64}/python3.X/os.py, walking up from the library's folder */
static int find_prefix(const char *lib, int minor, char *out, size_t n)
{
    char dir[PATH_MAX], probe[PATH_MAX + 64];
    int level;
    char *slash;
    if (!realpath(lib, dir)) snprintf(dir, sizeof dir, "%s", lib);
    for (level = 0; level < 4; level++) {
        if (!(slash = strrchr(dir, '/'))) return 0;
        *slash = 0; /* up one: first the library's folder */
        if (!dir[0]) return 0;
        snprintf(probe, sizeof probe, "%s/lib/python3.%d/os.py", dir, minor);
        if (!is_file(probe, R_OK)) snprintf(probe, sizeof probe, "%s/lib64/python3.%d/os.py", dir, minor);
        if (is_file(probe, R_OK)) {
            snprintf(out, n, "%s", dir);
            return 1;
        }
    }
    return 0;
}

/* program name (or home) for the interpreter that belongs to `lib` */
static void pick_home(IwipChoice *c, int minor, const char *program_hint)
{
    char prefix[PATH_MAX - 32], exe[PATH_MAX];
    c->program[0] = c->home[0] = 0;
    if (is_file(program_hint, X_OK)) {
        snprintf(c->program, sizeof c->program, "%s", program_hint);
        return;
    }
    if (!c->lib[0] || !find_prefix(c->lib, minor, prefix, sizeof prefix)) return;
    snprintf(exe, sizeof exe, "%s/bin/python3.%d", prefix, minor);
    if (is_file(exe, X_OK))
        snprintf(c->program, sizeof c->program, "%s", exe);
    else
        snprintf(c->home, sizeof c->home, "%s", prefix);
}

/* ld.so.cache holds full paths ending in the soname (dry run: find it without dlopen) */
static int cache_lookup(const char *soname, char *out, size_t n)
{
    FILE *f = fopen("/etc/ld.so.cache", "rb");
    char *buf;
    long size, i;
    size_t sl = strlen(soname);
    int found = 0;
    if (!f) return 0;
    if (fseek(f, 0, SEEK_END) != 0 || (size = ftell(f)) <= 0 || size > (64L << 20) || fseek(f, 0, SEEK_SET) != 0 ||
        !(buf = (char *)malloc((size_t)size + 1))) {
        fclose(f);
        return 0;
    }
    if (fread(buf, 1, (size_t)size, f) == (size_t)size) {
        buf[size] = 0;
        for (i = 1; i + (long)sl < size && !found; i++) {
            if (buf[i - 1] == '/' && memcmp(buf + i, soname, sl) == 0 && buf[i + sl] == 0) {
                long s = i - 1;
                while (s > 0 && buf[s - 1] != 0) s--;
                if (buf[s] == '/' && is_elf(buf + s)) {
                    snprintf(out, n, "%s", buf + s);
                    found = 1;
                }
            }
        }
    }
    free(buf);
    fclose(f);
    return found;
}

/* Try one libpython. `strict`: explicitly configured, taken even outside the range. */
static int candidate(Search *s, const char *path, const char *via, const char *program_hint, int strict)
{
    IwipChoice *c = s->c;
    int minor = minor_from_name(path);
    if (!path || !*path) return 0;
    if (minor >= 0 && !in_range(minor) && !strict) {
        iwip_append(s->report, s->n, "%s: %s is Python 3.%d, outside " IWIP_RANGE, via, path, minor);
        return 0;
    }
    if (s->dry) {
        char real[PATH_MAX];
        if (!strchr(path, '/')) { /* a bare soname: where dlopen would find it */
            if (!cache_lookup(path, real, sizeof real)) {
                iwip_append(s->report, s->n, "%s: %s not in the linker cache", via, path);
                return 0;
            }
            path = real;
        } else if (!is_file(path, R_OK)) {
            iwip_append(s->report, s->n, "%s: %s: %s", via, path, strerror(errno));
            return 0;
        } else if (!is_elf(path)) {
            iwip_append(s->report, s->n, "%s: %s: not an ELF shared library", via, path);
            return 0;
        }
        if (minor < 0) {
            iwip_append(s->report, s->n, "%s: %s: version unknown before loading it", via, path);
            if (!strict) return 0;
            minor = IWIP_PY_MAX;
        }
        snprintf(c->lib, sizeof c->lib, "%s", realpath(path, real) ? real : path);
    } else {
        void *h = dlopen(path, RTLD_NOW | RTLD_GLOBAL);
        const char *(*get_version)(void);
        void *anchor;
        Dl_info info;
        char real[PATH_MAX];
        if (!h) {
            const char *e = dlerror();
            iwip_append(s->report, s->n, "%s: %s", via, e ? e : path);
            return 0;
        }
        get_version = (const char *(*)(void))dlsym(h, "Py_GetVersion");
        anchor = dlsym(h, "Py_IsInitialized");
        minor = get_version ? minor_from_version(get_version()) : -1;
        if (!anchor || minor < 0 || (!in_range(minor) && !strict)) {
            if (minor >= 0)
                iwip_append(s->report, s->n, "%s: %s is Python 3.%d, outside " IWIP_RANGE, via, path, minor);
            else
                iwip_append(s->report, s->n, "%s: %s is not a libpython3", via, path);
            dlclose(h);
            return 0;
        }
        if (dladdr(anchor, &info) && info.dli_fname && realpath(info.dli_fname, real))
            snprintf(c->lib, sizeof c->lib, "%s", real);
        else
            snprintf(c->lib, sizeof c->lib, "%s", path);
        s->handle = h;
    }
    snprintf(c->via, sizeof c->via, "%s", via);
    snprintf(c->version, sizeof c->version, "3.%d", minor);
    pick_home(c, minor, program_hint);
    return 1;
}

/* Run `exe -E -S -c ...` (a child process) for its version, LIBDIR, INSTSONAME, sys.executable. */
static int query_python(const char *exe, int *minor, char *lib, size_t nlib, char *sysexe, size_t nexe, char *why,
                        size_t nwhy)
{
    static const char code[] = "import sys,sysconfig as s;g=s.get_config_var;"
                               "print(sys.version_info[1]);print(g('LIBDIR') or '');"
                               "print(g('INSTSONAME') or '');print(sys.executable)";
    char *argv[] = {(char *)exe, "-E", "-S", "-c", (char *)code, NULL};
    char out[8192];
    size_t len = 0;
    int fds[2], status = 0, timed_out = 0;
    pid_t pid;
    posix_spawn_file_actions_t fa;
    struct timespec t0, t1;
    char *lines[4] = {0}, *p;
    int i;

    if (pipe(fds) != 0) {
        snprintf(why, nwhy, "pipe: %s", strerror(errno));
        return 0;
    }
    fcntl(fds[0], F_SETFD, FD_CLOEXEC);
    posix_spawn_file_actions_init(&fa);
    posix_spawn_file_actions_adddup2(&fa, fds[1], 1);
    posix_spawn_file_actions_addopen(&fa, 0, "/dev/null", O_RDONLY, 0);
    posix_spawn_file_actions_addopen(&fa, 2, "/dev/null", O_WRONLY, 0);
    posix_spawn_file_actions_addclose(&fa, fds[1]);
    i = posix_spawn(&pid, exe, &fa, NULL, argv, environ);
    posix_spawn_file_actions_destroy(&fa);
    close(fds[1]);
    if (i != 0) {
        close(fds[0]);
        snprintf(why, nwhy, "cannot run it: %s", strerror(i));
        return 0;
    }
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (;;) { /* at most 20 s: a hung python3 must not hang the host */
        struct pollfd pfd = {fds[0], POLLIN, 0};
        ssize_t r;
        long ms;
        clock_gettime(CLOCK_MONOTONIC, &t1);
        ms = 20000 - ((t1.tv_sec - t0.tv_sec) * 1000 + (t1.tv_nsec - t0.tv_nsec) / 1000000);
        if (ms <= 0 || poll(&pfd, 1, (int)ms) == 0) {
            timed_out = 1;
            break;
        }
        r = read(fds[0], out + len, sizeof out - 1 - len);
        if (r < 0 && errno == EINTR) continue;
        if (r <= 0 || (len += (size_t)r) >= sizeof out - 1) break;
    }
    close(fds[0]);
    if (timed_out) kill(pid, SIGKILL);
    while (waitpid(pid, &status, 0) < 0 && errno == EINTR) {
    }
    out[len] = 0;
    if (timed_out) {
        snprintf(why, nwhy, "did not answer within 20 s");
        return 0;
    }
    for (i = 0, p = out; i < 4 && p && *p; i++) {
        lines[i] = p;
        if ((p = strchr(p, '\n'))) *p++ = 0;
    }
    if (!lines[3] || !lines[0][0]) {
        snprintf(why, nwhy, "it did not report its sysconfig (not a CPython 3?)");
        return 0;
    }
    *minor = atoi(lines[0]);
    if (lines[2][0] && strstr(lines[2], ".so"))
        snprintf(lib, nlib, "%s/%s", lines[1], lines[2]);
    else
        lib[0] = 0; /* a static interpreter: INSTSONAME is libpython3.X.a */
    snprintf(sysexe, nexe, "%s", lines[3]);
    return 1;
}

/* A python3 executable (PATH or $IWIP_FMU_LIBPYTHON): the libpython its sysconfig names. */
static int from_interpreter(Search *s, const char *exe, const char *via, int strict)
{
    int minor = -1;
    char lib[PATH_MAX * 2], sysexe[PATH_MAX], why[512], label[PATH_MAX + 64];
    if (!query_python(exe, &minor, lib, sizeof lib, sysexe, sizeof sysexe, why, sizeof why)) {
        iwip_append(s->report, s->n, "%s: %s: %s", via, exe, why);
        return 0;
    }
    if (!in_range(minor) && !strict) {
        iwip_append(s->report, s->n, "%s: %s is Python 3.%d, outside " IWIP_RANGE, via, exe, minor);
        return 0;
    }
    if (!lib[0]) {
        iwip_append(s->report, s->n, "%s: %s (Python 3.%d) is statically linked, it has no shared libpython3.%d.so.1.0",
                    via, exe, minor, minor);
        return 0;
    }
    snprintf(label, sizeof label, "%s (%s)", via, exe);
    return candidate(s, lib, label, sysexe, strict);
}

static int from_path(Search *s)
{
    const char *path = getenv("PATH");
    char dir[PATH_MAX], exe[PATH_MAX + 16];
    const char *p, *e;
    if (!path) path = "/usr/local/bin:/usr/bin:/bin";
    for (p = path; *p; p = *e ? e + 1 : e) {
        size_t len;
        e = strchr(p, ':');
        if (!e) e = p + strlen(p);
        len = (size_t)(e - p);
        if (len == 0 || len >= sizeof dir) continue;
        memcpy(dir, p, len);
        dir[len] = 0;
        snprintf(exe, sizeof exe, "%s/python3", dir);
        if (is_file(exe, X_OK)) return from_interpreter(s, exe, "python3 on PATH", 0);
    }
    iwip_append(s->report, s->n, "python3 on PATH: none");
    return 0;
}

static int from_library_dirs(Search *s)
{
    int minor, i;
    char soname[64], path[PATH_MAX];
    const char *ldp = getenv("LD_LIBRARY_PATH");
    for (minor = IWIP_PY_MAX; minor >= IWIP_PY_MIN; minor--) {
        snprintf(soname, sizeof soname, "libpython3.%d.so.1.0", minor);
        if (s->dry) {
            /* what dlopen(soname) would find: LD_LIBRARY_PATH, then the cache */
            const char *p, *e;
            for (p = ldp ? ldp : ""; *p; p = *e ? e + 1 : e) {
                e = strchr(p, ':');
                if (!e) e = p + strlen(p);
                if (e > p && (size_t)(e - p) < sizeof path - sizeof soname - 1) {
                    snprintf(path, sizeof path, "%.*s/%s", (int)(e - p), p, soname);
                    if (is_file(path, R_OK) && candidate(s, path, "LD_LIBRARY_PATH", NULL, 0)) return 1;
                }
            }
            if (cache_lookup(soname, path, sizeof path) && candidate(s, path, "the linker cache", NULL, 0)) return 1;
        } else {
            size_t mark = strlen(s->report);
            if (candidate(s, soname, "the dynamic linker's search path", NULL, 0)) return 1;
            s->report[mark] = 0; /* "cannot open" for each soname says nothing new: summarised below */
        }
        for (i = 0; usual_dirs[i]; i++) {
            snprintf(path, sizeof path, "%s/%s", usual_dirs[i], soname);
            if (is_file(path, R_OK) && candidate(s, path, usual_dirs[i], NULL, 0)) return 1;
        }
    }
    iwip_append(s->report, s->n,
                "libpython3.%d.so.1.0 .. libpython3.%d.so.1.0 in LD_LIBRARY_PATH, the linker cache, /lib, /usr/lib, "
                "/usr/local/lib, /usr/local/lib64, /usr/lib64, /usr/lib/x86_64-linux-gnu: no usable one",
                IWIP_PY_MAX, IWIP_PY_MIN);
    return 0;
}

static int looks_like_library(const char *p)
{
    const char *b = strrchr(p, '/');
    b = b ? b + 1 : p;
    return strncmp(b, "lib", 3) == 0 || strstr(b, ".so") != NULL;
}

/* Steps 1-4 of the search (step 0, the host's own Python, is checked by the callers). */
/* `key`'s value in the FMU's resources/iwip_python.txt (the loader is
 * <fmu>/binaries/<platform>/<id>.so), else `fallback` (a -D at compile time, "" by default). */
static void build_info(const char *key, char *out, size_t n, const char *fallback)
{
    Dl_info info;
    char path[PATH_MAX], line[PATH_MAX + 64];
    size_t klen = strlen(key);
    int up;
    FILE *f;
    snprintf(out, n, "%s", fallback);
    if (!dladdr((void *)&build_info, &info) || !info.dli_fname || strlen(info.dli_fname) >= sizeof path) return;
    snprintf(path, sizeof path, "%s", info.dli_fname);
    for (up = 0; up < 3; up++) { /* <id>.so, <platform>, binaries */
        char *slash = strrchr(path, '/');
        if (!slash) return;
        *slash = 0;
    }
    if (strlen(path) + sizeof "/resources/" IWIP_BUILD_INFO >= sizeof path) return;
    strcat(path, "/resources/" IWIP_BUILD_INFO);
    if (!(f = fopen(path, "r"))) return;
    while (fgets(line, sizeof line, f)) {
        size_t len = strlen(line);
        while (len && (line[len - 1] == '\n' || line[len - 1] == '\r')) line[--len] = 0;
        if (strncmp(line, key, klen) == 0 && line[klen] == '=') {
            snprintf(out, n, "%s", line + klen + 1);
            break;
        }
    }
    fclose(f);
}

static int search(Search *s)
{
    char lib[PATH_MAX], exe[PATH_MAX];
    const char *env = getenv("IWIP_FMU_LIBPYTHON");
    if (env && *env) {
        int ok = looks_like_library(env) ? candidate(s, env, "IWIP_FMU_LIBPYTHON", NULL, 1)
                                         : from_interpreter(s, env, "IWIP_FMU_LIBPYTHON", 1);
        if (!ok) iwip_append(s->report, s->n, "(IWIP_FMU_LIBPYTHON is set, so nothing else was tried)");
        return ok;
    }
    iwip_append(s->report, s->n, "IWIP_FMU_LIBPYTHON: not set");
    build_info("libpython", lib, sizeof lib, IWIP_LIBPYTHON_PATH);
    build_info("executable", exe, sizeof exe, IWIP_PYTHON_EXECUTABLE);
    if (lib[0]) {
        if (candidate(s, lib, "the build machine's libpython", exe, 0)) return 1;
    } else {
        iwip_append(s->report, s->n, "the build machine's libpython: none (static interpreter or no resources/" IWIP_BUILD_INFO ")");
    }
    return from_path(s) || from_library_dirs(s);
}

static void set_failure(char *err, size_t n, const char *searched)
{
    snprintf(err, n,
             "this FMU runs its model in CPython " IWIP_RANGE " (a shared libpython3.X.so.1.0) and found none it can use. "
             "Searched: %s. Fix: install CPython " IWIP_RANGE " with its shared library (Debian/Ubuntu: apt-get install "
             "python3 libpython3.11; pyenv: PYTHON_CONFIGURE_OPTS=--enable-shared) "
             "and put its python3 on PATH, or set IWIP_FMU_LIBPYTHON to its libpython3.X.so.1.0 or its python3; "
             "`iwip-fmu doctor FMU` checks a machine",
             searched);
}

/* Py_SetProgramName / Py_SetPythonHome need storage that lives as long as the process. */
static void configure(void *py, const IwipChoice *c)
{
    static wchar_t wprog[PATH_MAX], whome[PATH_MAX];
    void *scope = py ? py : RTLD_DEFAULT;
    if (getenv("PYTHONHOME")) return;
    if (c->program[0]) {
        void (*set)(const wchar_t *) = (void (*)(const wchar_t *))dlsym(scope, "Py_SetProgramName");
        if (set && mbstowcs(wprog, c->program, PATH_MAX - 1) != (size_t)-1) set(wprog);
    } else if (c->home[0]) {
        void (*set)(const wchar_t *) = (void (*)(const wchar_t *))dlsym(scope, "Py_SetPythonHome");
        if (set && mbstowcs(whome, c->home, PATH_MAX - 1) != (size_t)-1) set(whome);
    }
}

static int own_real_binary(char *real, size_t n, char *err, size_t nerr)
{
    Dl_info info;
    size_t len;
    if (!dladdr((void *)&own_real_binary, &info) || !info.dli_fname) {
        snprintf(err, nerr, "pyhost_loader: cannot find its own path (dladdr failed)");
        return 0;
    }
    len = strlen(info.dli_fname);
    if (len < 3 || len + sizeof IWIP_REAL_SUFFIX >= n || strcmp(info.dli_fname + len - 3, ".so") != 0) {
        snprintf(err, nerr, "pyhost_loader: unexpected binary path %s", info.dli_fname);
        return 0;
    }
    memcpy(real, info.dli_fname, len - 3);
    strcpy(real + len - 3, IWIP_REAL_SUFFIX);
    return 1;
}

/* The host's own interpreter (step 0): its library, and whether it already runs. */
static int host_python(IwipChoice *c, int *running)
{
    int (*is_init)(void) = (int (*)(void))dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    const char *(*get_version)(void) = (const char *(*)(void))dlsym(RTLD_DEFAULT, "Py_GetVersion");
    Dl_info info;
    int minor;
    if (!is_init) return 0;
    minor = get_version ? minor_from_version(get_version()) : -1;
    snprintf(c->via, sizeof c->via, "the host process");
    snprintf(c->version, sizeof c->version, "3.%d", minor);
    c->lib[0] = 0;
    if (dladdr((void *)is_init, &info) && info.dli_fname) snprintf(c->lib, sizeof c->lib, "%s", info.dli_fname);
    *running = is_init();
    c->program[0] = c->home[0] = 0;
    if (!*running && minor >= 0) pick_home(c, minor, NULL);
    return 1;
}

void *iwip_load(IwipChoice *c, char *err, size_t n)
{
    char real[PATH_MAX], searched[8192] = "";
    int running = 0;
    void *module;
    Search s = {0, c, searched, sizeof searched, NULL};
    memset(c, 0, sizeof *c);
    if (!own_real_binary(real, sizeof real, err, n)) return NULL;
    if (host_python(c, &running)) {
        if (!running) configure(NULL, c);
    } else {
        if (!search(&s)) {
            set_failure(err, n, searched);
            return NULL;
        }
        configure(s.handle, c);
    }
    module = dlopen(real, RTLD_NOW | RTLD_LOCAL);
    if (!module)
        snprintf(err, n, "pyhost_loader: found CPython %s (%s, via %s) but cannot load the pythonfmu binary: %s",
                 c->version, c->lib[0] ? c->lib : "the host process", c->via, dlerror());
    return module;
}

int iwip_probe(IwipChoice *c, char *report, size_t n)
{
    Search s = {1, c, report, n, NULL};
    memset(c, 0, sizeof *c);
    report[0] = 0;
    return search(&s);
}
