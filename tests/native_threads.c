/* tests/test_portability.py: an FMI 2.0 or 3.0 FMU hosted by a plain C program (no Python in
   the process: the FMU's loader finds one), stepped from threads that have no Python thread
   state, several instances at once, in two rounds of threads that end; one instance freed by
   another thread than the one that created it, one never freed; then the process exits.

     native_threads <fmi 2|3> <threads> <steps> <unzip dir>|<id>|<guid or token>|<in vrs>|<out vrs>

   Prints "outputs <thread> <values...>" per thread and round and "done"; exit code 0 unless
   an FMI call failed. Every thread sets the same inputs, so every thread's outputs agree. */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static int g_v, g_steps;
static char g_dir[4096], g_id[256], g_guid[256];
static unsigned g_in[64], g_out[64];
static int g_nin, g_nout;
static void *g_lib;

static void logger2(void *env, const char *name, int status, const char *cat, const char *msg, ...)
{
    (void)env;
    if (status > 1) fprintf(stderr, "[%s] %d %s: %s\n", name, status, cat, msg);
}

static void logger3(void *env, int status, const char *cat, const char *msg)
{
    (void)env;
    if (status > 1) fprintf(stderr, "%d %s: %s\n", status, cat, msg);
}

static void *sym(const char *name)
{
    void *f = dlsym(g_lib, name);
    if (!f) {
        fprintf(stderr, "missing %s\n", name);
        exit(2);
    }
    return f;
}

static void *instantiate(const char *name)
{
    char uri[4200];
    void *c;
    if (g_v == 2) {
        static struct {
            void *logger, *alloc, *free, *step_finished, *env;
        } cb = {(void *)logger2, (void *)calloc, (void *)free, NULL, NULL};
        void *(*inst)(const char *, int, const char *, const char *, void *, int, int) = sym("fmi2Instantiate");
        int (*setup)(void *, int, double, double, int, double) = sym("fmi2SetupExperiment");
        int (*enter)(void *) = sym("fmi2EnterInitializationMode");
        int (*exit_)(void *) = sym("fmi2ExitInitializationMode");
        snprintf(uri, sizeof uri, "file://%s/resources", g_dir);
        c = inst(name, 1, g_guid, uri, &cb, 0, 0);
        if (!c || setup(c, 0, 0.0, 0.0, 0, 0.0) > 1 || enter(c) > 1 || exit_(c) > 1) return NULL;
    } else {
        void *(*inst)(const char *, const char *, const char *, int, int, int, int, const unsigned *, size_t, void *,
                      void *, void *) = sym("fmi3InstantiateCoSimulation");
        int (*enter)(void *, int, double, double, int, double) = sym("fmi3EnterInitializationMode");
        int (*exit_)(void *) = sym("fmi3ExitInitializationMode");
        snprintf(uri, sizeof uri, "%s/resources/", g_dir);
        c = inst(name, g_guid, uri, 0, 0, 0, 0, NULL, 0, NULL, (void *)logger3, NULL);
        if (!c || enter(c, 0, 0.0, 0.0, 0, 0.0) > 1 || exit_(c) > 1) return NULL;
    }
    return c;
}

static int step(void *c, int k, double *out)
{
    double in[64], h = 1e-3, t = k * h;
    int i;
    for (i = 0; i < g_nin; i++) in[i] = 0.01 * (i + 1);
    if (g_v == 2) {
        int (*set)(void *, const unsigned *, size_t, const double *) = sym("fmi2SetReal");
        int (*ds)(void *, double, double, int) = sym("fmi2DoStep");
        int (*get)(void *, const unsigned *, size_t, double *) = sym("fmi2GetReal");
        if (g_nin && set(c, g_in, (size_t)g_nin, in) > 1) return 0;
        if (ds(c, t, h, 1) > 1) return 0;
        return !g_nout || get(c, g_out, (size_t)g_nout, out) <= 1;
    } else {
        int (*set)(void *, const unsigned *, size_t, const double *, size_t) = sym("fmi3SetFloat64");
        int (*ds)(void *, double, double, int, int *, int *, int *, double *) = sym("fmi3DoStep");
        int (*get)(void *, const unsigned *, size_t, double *, size_t) = sym("fmi3GetFloat64");
        int a, b, e;
        double last;
        if (g_nin && set(c, g_in, (size_t)g_nin, in, (size_t)g_nin) > 1) return 0;
        if (ds(c, t, h, 1, &a, &b, &e, &last) > 1) return 0;
        return !g_nout || get(c, g_out, (size_t)g_nout, out, (size_t)g_nout) <= 1;
    }
}

static void free_instance(void *c)
{
    void (*fr)(void *) = sym(g_v == 2 ? "fmi2FreeInstance" : "fmi3FreeInstance");
    fr(c);
}

typedef struct {
    int index, round, keep;
    void *c; /* kept for the main thread to free when keep */
    int ok;
    double out[64];
} Job;

static void *run(void *arg)
{
    Job *j = (Job *)arg;
    char name[320];
    int k;
    snprintf(name, sizeof name, "%s_r%d_t%d", g_id, j->round, j->index);
    if (!(j->c = instantiate(name))) return NULL;
    for (k = 0; k < g_steps; k++)
        if (!step(j->c, k, j->out)) return NULL;
    if (!j->keep) {
        free_instance(j->c);
        j->c = NULL;
    }
    j->ok = 1;
    return NULL;
}

static int parse(char *s, unsigned *out)
{
    int n = 0;
    char *tok;
    if (!strcmp(s, "-")) return 0;
    for (tok = strtok(s, ","); tok && n < 64; tok = strtok(NULL, ",")) out[n++] = (unsigned)strtoul(tok, NULL, 10);
    return n;
}

int main(int argc, char **argv)
{
    int nt, round, i, k;
    char *spec, path[4400];
    void *orphan;
    double out[64];
    if (argc != 5) {
        fprintf(stderr, "usage: native_threads <fmi 2|3> <threads> <steps> <unit>\n");
        return 2;
    }
    g_v = atoi(argv[1]);
    nt = atoi(argv[2]);
    g_steps = atoi(argv[3]);
    spec = argv[4];
    snprintf(g_dir, sizeof g_dir, "%s", strtok(spec, "|"));
    snprintf(g_id, sizeof g_id, "%s", strtok(NULL, "|"));
    snprintf(g_guid, sizeof g_guid, "%s", strtok(NULL, "|"));
    {
        char *ins = strdup(strtok(NULL, "|")), *outs = strdup(strtok(NULL, "|"));
        g_nin = parse(ins, g_in);
        g_nout = parse(outs, g_out);
    }
    snprintf(path, sizeof path, "%s/binaries/%s/%s.so", g_dir, g_v == 3 ? "x86_64-linux" : "linux64", g_id);
    if (!(g_lib = dlopen(path, RTLD_NOW | RTLD_LOCAL))) {
        fprintf(stderr, "%s\n", dlerror());
        return 2;
    }
    for (round = 0; round < 2; round++) {
        pthread_t *th = calloc((size_t)nt, sizeof *th);
        Job *jobs = calloc((size_t)nt, sizeof *jobs);
        for (i = 0; i < nt; i++) {
            jobs[i].index = i;
            jobs[i].round = round;
            jobs[i].keep = i == 0; /* freed below by the main thread, not by its creator */
            pthread_create(&th[i], NULL, run, &jobs[i]);
        }
        for (i = 0; i < nt; i++) pthread_join(th[i], NULL); /* the threads have ended */
        for (i = 0; i < nt; i++) {
            if (!jobs[i].ok) {
                fprintf(stderr, "round %d thread %d failed\n", round, i);
                return 3;
            }
            printf("outputs %d", i);
            for (k = 0; k < g_nout; k++) printf(" %.17g", jobs[i].out[k]);
            printf("\n");
        }
        free_instance(jobs[0].c);
        free(th);
        free(jobs);
    }
    /* the main thread too, and an instance it never frees */
    if (!(orphan = instantiate("orphan"))) return 3;
    for (k = 0; k < g_steps; k++)
        if (!step(orphan, k, out)) return 3;
    printf("outputs main");
    for (k = 0; k < g_nout; k++) printf(" %.17g", out[k]);
    printf("\ndone\n");
    fflush(stdout);
    return 0;
}
