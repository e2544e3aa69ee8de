/* A plain C FMI host for benchmarks/cosim_throughput.py: no Python in the process (the FMUs'
   loader finds and starts one), the FMUs stepped from the program's main thread, which has no
   Python thread state of its own (a C or C++ tool's situation: fmusim, ecos, libcosim).

     chost <fmi 2|3> <n_steps> <h> <inputs.bin> <unit>...
     unit = <unzip dir>|<model identifier>|<guid or token>|<in vrs, comma separated>|<out vrs>
            [|<start values: r<vr>=<real> or i<vr>=<integer>, comma separated, or ->]

   inputs.bin holds, unit after unit, n_steps rows of that unit's inputs (doubles). Per step
   and unit, in order: set the inputs of row k, doStep(k*h, h), get the outputs (the FMU
   floor's calls). Prints one line: "wall=<s> cpu=<s> n=<steps>" (the step loop only). */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

typedef int (*set_t)(void *, const unsigned *, size_t, const double *);
typedef int (*get2_t)(void *, const unsigned *, size_t, double *);
typedef int (*set3_t)(void *, const unsigned *, size_t, const double *, size_t);
typedef int (*get3_t)(void *, const unsigned *, size_t, double *, size_t);
typedef int (*step2_t)(void *, double, double, int);
typedef int (*step3_t)(void *, double, double, int, int *, int *, int *, double *);

typedef struct {
    void *lib, *c;
    void *set, *get, *step;
    unsigned in_vr[64], out_vr[64];
    int n_in, n_out;
    double out[64];
    const double *rows;
} Unit;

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

static int parse_vrs(char *s, unsigned *out)
{
    int n = 0;
    char *tok;
    for (tok = strtok(s, ","); tok && n < 64; tok = strtok(NULL, ",")) out[n++] = (unsigned)strtoul(tok, NULL, 10);
    return n;
}

/* The start values ("r12=0.001,i5=3") before initialisation; 0 when one is refused. */
static int set_starts(int v, void *lib, void *c, char *spec)
{
    char *tok, *save = NULL;
    if (!spec || !strcmp(spec, "-")) return 1;
    for (tok = strtok_r(spec, ",", &save); tok; tok = strtok_r(NULL, ",", &save)) {
        unsigned vr = (unsigned)strtoul(tok + 1, NULL, 10);
        const char *val = strchr(tok, '=') + 1;
        int st;
        if (tok[0] == 'r') {
            double x = atof(val);
            st = v == 2 ? ((int (*)(void *, const unsigned *, size_t, const double *))dlsym(lib, "fmi2SetReal"))(c, &vr, 1, &x)
                        : ((int (*)(void *, const unsigned *, size_t, const double *, size_t))dlsym(lib, "fmi3SetFloat64"))(c, &vr, 1, &x, 1);
        } else {
            int x = atoi(val);
            st = v == 2 ? ((int (*)(void *, const unsigned *, size_t, const int *))dlsym(lib, "fmi2SetInteger"))(c, &vr, 1, &x)
                        : ((int (*)(void *, const unsigned *, size_t, const int *, size_t))dlsym(lib, "fmi3SetInt32"))(c, &vr, 1, &x, 1);
        }
        if (st > 1) {
            fprintf(stderr, "chost: start value %s refused\n", tok);
            return 0;
        }
    }
    return 1;
}

static void *need(void *lib, const char *name)
{
    void *f = dlsym(lib, name);
    if (!f) {
        fprintf(stderr, "chost: %s missing\n", name);
        exit(2);
    }
    return f;
}

static double now(clockid_t id)
{
    struct timespec t;
    clock_gettime(id, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

int main(int argc, char **argv)
{
    int v, nu, i;
    long n, k;
    double h, w0, c0, w, c;
    Unit *u;
    double *all;
    size_t total = 0, off = 0;
    FILE *f;
    if (argc < 6) {
        fprintf(stderr, "usage: chost <fmi 2|3> <n_steps> <h> <inputs.bin> <unit>...\n");
        return 2;
    }
    v = atoi(argv[1]);
    n = atol(argv[2]);
    h = atof(argv[3]);
    nu = argc - 5;
    u = calloc((size_t)nu, sizeof *u);
    for (i = 0; i < nu; i++) {
        char *spec = strdup(argv[5 + i]), *dir, *id, *guid, *ins, *outs, *starts, path[4096], uri[4200];
        dir = strtok(spec, "|");
        id = strtok(NULL, "|");
        guid = strtok(NULL, "|");
        ins = strtok(NULL, "|");
        outs = strtok(NULL, "|");
        starts = strtok(NULL, "|");
        if (!outs) {
            fprintf(stderr, "chost: bad unit %s\n", argv[5 + i]);
            return 2;
        }
        u[i].n_in = strcmp(ins, "-") ? parse_vrs(ins, u[i].in_vr) : 0;
        u[i].n_out = strcmp(outs, "-") ? parse_vrs(outs, u[i].out_vr) : 0;
        total += (size_t)u[i].n_in * (size_t)n;
        snprintf(path, sizeof path, "%s/binaries/%s/%s.so", dir, v == 3 ? "x86_64-linux" : "linux64", id);
        if (!(u[i].lib = dlopen(path, RTLD_NOW | RTLD_LOCAL))) {
            fprintf(stderr, "chost: %s\n", dlerror());
            return 2;
        }
        if (v == 2) {
            struct {
                void *logger, *alloc, *free, *step_finished, *env;
            } cb = {(void *)logger2, (void *)calloc, (void *)free, NULL, NULL};
            void *(*inst)(const char *, int, const char *, const char *, void *, int, int) =
                need(u[i].lib, "fmi2Instantiate");
            int (*setup)(void *, int, double, double, int, double) = need(u[i].lib, "fmi2SetupExperiment");
            int (*enter)(void *) = need(u[i].lib, "fmi2EnterInitializationMode");
            int (*exit_)(void *) = need(u[i].lib, "fmi2ExitInitializationMode");
            snprintf(uri, sizeof uri, "file://%s/resources", dir);
            u[i].c = inst(id, 1, guid, uri, &cb, 0, 0);
            if (!u[i].c || !set_starts(2, u[i].lib, u[i].c, starts) || setup(u[i].c, 0, 0.0, 0.0, 0, 0.0) > 1 || enter(u[i].c) > 1 || exit_(u[i].c) > 1) {
                fprintf(stderr, "chost: %s: initialisation failed\n", id);
                return 3;
            }
            u[i].set = need(u[i].lib, "fmi2SetReal");
            u[i].get = need(u[i].lib, "fmi2GetReal");
            u[i].step = need(u[i].lib, "fmi2DoStep");
        } else {
            void *(*inst)(const char *, const char *, const char *, int, int, int, int, const unsigned *, size_t,
                          void *, void *, void *) = need(u[i].lib, "fmi3InstantiateCoSimulation");
            int (*enter)(void *, int, double, double, int, double) = need(u[i].lib, "fmi3EnterInitializationMode");
            int (*exit_)(void *) = need(u[i].lib, "fmi3ExitInitializationMode");
            snprintf(uri, sizeof uri, "%s/resources/", dir);
            u[i].c = inst(id, guid, uri, 0, 0, 0, 0, NULL, 0, NULL, (void *)logger3, NULL);
            if (!u[i].c || !set_starts(3, u[i].lib, u[i].c, starts) || enter(u[i].c, 0, 0.0, 0.0, 0, 0.0) > 1 || exit_(u[i].c) > 1) {
                fprintf(stderr, "chost: %s: initialisation failed\n", id);
                return 3;
            }
            u[i].set = need(u[i].lib, "fmi3SetFloat64");
            u[i].get = need(u[i].lib, "fmi3GetFloat64");
            u[i].step = need(u[i].lib, "fmi3DoStep");
        }
        free(spec);
    }
    all = malloc((total ? total : 1) * sizeof(double));
    if (!(f = fopen(argv[4], "rb")) || fread(all, sizeof(double), total, f) != total) {
        fprintf(stderr, "chost: cannot read %zu inputs from %s\n", total, argv[4]);
        return 2;
    }
    fclose(f);
    for (i = 0; i < nu; i++) {
        u[i].rows = all + off;
        off += (size_t)u[i].n_in * (size_t)n;
    }
    w0 = now(CLOCK_MONOTONIC);
    c0 = now(CLOCK_PROCESS_CPUTIME_ID);
    for (k = 0; k < n; k++) {
        double t = (double)k * h;
        for (i = 0; i < nu; i++) {
            Unit *p = u + i;
            int st;
            if (v == 2) {
                if (p->n_in && ((set_t)p->set)(p->c, p->in_vr, (size_t)p->n_in, p->rows + k * p->n_in) > 1) break;
                if (((step2_t)p->step)(p->c, t, h, 1) > 1) break;
                st = p->n_out ? ((get2_t)p->get)(p->c, p->out_vr, (size_t)p->n_out, p->out) : 0;
            } else {
                int ev, term, early;
                double last;
                if (p->n_in && ((set3_t)p->set)(p->c, p->in_vr, (size_t)p->n_in, p->rows + k * p->n_in,
                                                (size_t)p->n_in) > 1)
                    break;
                if (((step3_t)p->step)(p->c, t, h, 1, &ev, &term, &early, &last) > 1) break;
                st = p->n_out ? ((get3_t)p->get)(p->c, p->out_vr, (size_t)p->n_out, p->out, (size_t)p->n_out) : 0;
            }
            if (st > 1) break;
        }
        if (i < nu) {
            fprintf(stderr, "chost: FMI call failed at step %ld, unit %d\n", k, i);
            return 4;
        }
    }
    w = now(CLOCK_MONOTONIC) - w0;
    c = now(CLOCK_PROCESS_CPUTIME_ID) - c0;
    printf("wall=%.6f cpu=%.6f n=%ld\n", w, c, n);
    fflush(stdout);
    /* like most C hosts: free the instances, then exit (the loaders stay loaded) */
    for (i = 0; i < nu; i++) {
        void (*fr)(void *) = dlsym(u[i].lib, v == 2 ? "fmi2FreeInstance" : "fmi3FreeInstance");
        if (fr) fr(u[i].c);
    }
    return 0;
}
