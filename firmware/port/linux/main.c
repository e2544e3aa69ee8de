/* iwip-bench: the IWGP/3 bench for Linux, serving the simulated plant (plant.h) on UDP.
 *
 * The port around the portable core (bench.h): a UDP socket, CLOCK_MONOTONIC, getrandom(),
 * the simulated plant as the "hardware", the command line of `iwip-fmu bench`, fault
 * injection, SIGTERM/SIGINT, the exit counts. Run `iwip-bench --help`.
 */
#define _GNU_SOURCE
#include <arpa/inet.h>
#include <errno.h>
#include <math.h>
#include <netinet/in.h>
#include <poll.h>
#include <sched.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/prctl.h>
#include <sys/random.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#include "iwip/bench.h"
#include "iwip/plant.h"
#include "keyfile.h"


/* ---------------------------------------------------------------- options */

typedef struct {
    const char *host, *key_file, *stats;
    long port;
    int gen_key, force, rt_priority;
    iwip_bench_config bench;
    iwip_plant_config plant;
    double x0[4];
    double drop, latency, jitter; /* probability, ms, ms */
    unsigned long fault_seed;
    double stop_after, crash_after, exit_after; /* s */
} options;

static const char USAGE[] =
    "usage: iwip-bench --key-file KEY [--gen-key [--force]] [--host 127.0.0.1] [--port 47800]\n"
    "                  [--mode any|lockstep|realtime] [--ignore-config] [plant options]\n"
    "                  [--tau-limit 5] [--watchdog 20] [--period 1] [--max-step 1]\n"
    "                  [--session-timeout 60] [--rt-priority N]\n"
    "                  [--drop P] [--latency MS] [--jitter MS] [--fault-seed S]\n"
    "                  [--stop-after T] [--crash-after T] [--exit-after T] [--stats FILE]\n"
    "The IWGP/3 bench in C (docs/gateway-protocol.md), serving the simulated IWIP plant.\n"
    "  --key-file KEY      shared key file: exactly 64 hex digits, mode 0600; never logged\n"
    "  --gen-key           write a new random key to --key-file first (refuses an existing file without --force)\n"
    "  --host, --port      address to bind (port 0 = any free one; see the 'ready' line)\n"
    "  --mode              modes offered (the client's HELLO chooses)\n"
    "  --ignore-config     ignore the HELLO's plant configuration (as a real bench must)\n"
    "  plant options       --i1 --i2 --l --L --m --M --g --theta1-0 --dtheta1-0 --theta2-0 --dtheta2-0\n"
    "                      --substeps --tau-max --b-visc --tau-coulomb --encoder-cpr --noise-std --seed --delay-steps\n"
    "  --tau-limit N.m     bench torque clamp in [0, 1000], 0 = none (default 5)\n"
    "  --watchdog MS       real time: no COMMAND for this long -> torque 0 (default 20)\n"
    "  --period MS         real-time tick period (default 1 = 1 kHz)\n"
    "  --max-step S        largest COMMAND step h, in (0, 1] (default 1)\n"
    "  --session-timeout S idle session expiry (default 60)\n"
    "  --rt-priority N     SCHED_FIFO priority (best effort; 0 = off)\n"
    "  --drop P            drop each datagram in and out with probability P (seeded by --fault-seed)\n"
    "  --latency/--jitter  added reply latency and uniform +- jitter [ms]\n"
    "  --stop-after T      compute the step reaching bench time T [s], then answer nothing\n"
    "  --crash-after T     exit at once (code 3, no counts) at bench time T [s]\n"
    "  --exit-after T      exit after T s of wall time\n"
    "  --stats FILE        also write the exit counts as JSON to FILE\n";

static int die(const char *msg)
{
    fprintf(stderr, "iwip-bench: error: %s\n", msg);
    return 1;
}

static int parse_real(const char *name, const char *v, double *out)
{
    char *end;
    errno = 0;
    *out = strtod(v, &end);
    if (end == v || *end || errno == ERANGE) {
        fprintf(stderr, "iwip-bench: error: %s expects a number, got '%s'\n", name, v);
        return -1;
    }
    return 0;
}

static int parse_uint(const char *name, const char *v, unsigned long max, unsigned long *out)
{
    char *end;
    errno = 0;
    if (*v == '-' || *v == '+') {
        fprintf(stderr, "iwip-bench: error: %s expects an integer in 0..%lu, got '%s'\n", name, max, v);
        return -1;
    }
    *out = strtoul(v, &end, 10);
    if (end == v || *end || errno == ERANGE || *out > max) {
        fprintf(stderr, "iwip-bench: error: %s expects an integer in 0..%lu, got '%s'\n", name, max, v);
        return -1;
    }
    return 0;
}

/* returns 0 ok, 1 help printed, -1 error */
static int parse_args(int argc, char **argv, options *o)
{
    int i;
    memset(o, 0, sizeof *o);
    o->host = "127.0.0.1";
    o->port = 47800;
    iwip_bench_default_config(&o->bench);
    o->bench.watchdog *= 1e3; /* the command line takes milliseconds */
    o->bench.period *= 1e3;
    iwip_plant_default_config(&o->plant);
    o->stop_after = o->crash_after = o->exit_after = INFINITY;
    for (i = 1; i < argc; i++) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        double r;
        unsigned long u;
        struct {
            const char *name;
            double *dst;
        } reals[] = {
            {"--i1", &o->plant.p.i1}, {"--i2", &o->plant.p.i2}, {"--l", &o->plant.p.l}, {"--L", &o->plant.p.L},
            {"--m", &o->plant.p.m}, {"--M", &o->plant.p.M}, {"--g", &o->plant.p.g}, {"--theta1-0", &o->x0[0]},
            {"--dtheta1-0", &o->x0[1]}, {"--theta2-0", &o->x0[2]}, {"--dtheta2-0", &o->x0[3]},
            {"--tau-max", &o->plant.tau_max}, {"--b-visc", &o->plant.b_visc},
            {"--tau-coulomb", &o->plant.tau_coulomb}, {"--noise-std", &o->plant.noise_std},
            {"--tau-limit", &o->bench.tau_limit}, {"--watchdog", &o->bench.watchdog},
            {"--period", &o->bench.period}, {"--max-step", &o->bench.max_step},
            {"--session-timeout", &o->bench.session_timeout},
            {"--drop", &o->drop}, {"--latency", &o->latency}, {"--jitter", &o->jitter},
            {"--stop-after", &o->stop_after}, {"--crash-after", &o->crash_after}, {"--exit-after", &o->exit_after},
        };
        struct {
            const char *name;
            uint32_t *dst;
        } ints[] = {{"--substeps", &o->plant.substeps}, {"--encoder-cpr", &o->plant.encoder_cpr},
                    {"--delay-steps", &o->plant.delay_steps}};
        size_t k;
        int found = 0;
        if (!strcmp(a, "-h") || !strcmp(a, "--help")) {
            fputs(USAGE, stdout);
            return 1;
        }
        if (!strcmp(a, "--gen-key")) { o->gen_key = 1; continue; }
        if (!strcmp(a, "--force")) { o->force = 1; continue; }
        if (!strcmp(a, "--ignore-config")) { o->bench.accept_config = 0; continue; }
        if (!v) {
            fprintf(stderr, "iwip-bench: error: unknown option or missing value: %s (see --help)\n", a);
            return -1;
        }
        if (!strcmp(a, "--key-file")) { o->key_file = v; i++; continue; }
        if (!strcmp(a, "--host")) { o->host = v; i++; continue; }
        if (!strcmp(a, "--stats")) { o->stats = v; i++; continue; }
        if (!strcmp(a, "--mode")) {
            if (!strcmp(v, "any")) o->bench.modes = 3;
            else if (!strcmp(v, "lockstep")) o->bench.modes = 1;
            else if (!strcmp(v, "realtime")) o->bench.modes = 2;
            else {
                fprintf(stderr, "iwip-bench: error: --mode must be any, lockstep or realtime, got '%s'\n", v);
                return -1;
            }
            i++;
            continue;
        }
        if (!strcmp(a, "--port")) {
            if (parse_uint(a, v, 65535, &u)) return -1;
            o->port = (long)u; i++; continue;
        }
        if (!strcmp(a, "--fault-seed")) {
            if (parse_uint(a, v, 0xFFFFFFFFul, &u)) return -1;
            o->fault_seed = u; i++; continue;
        }
        if (!strcmp(a, "--seed")) {
            char *end;
            long sv;
            errno = 0;
            sv = strtol(v, &end, 10);
            if (end == v || *end || errno == ERANGE || sv < INT32_MIN || sv > INT32_MAX) {
                fprintf(stderr, "iwip-bench: error: --seed expects an int32, got '%s'\n", v);
                return -1;
            }
            o->plant.seed = (int32_t)sv;
            i++;
            continue;
        }
        if (!strcmp(a, "--rt-priority")) {
            if (parse_uint(a, v, 99, &u)) return -1;
            o->rt_priority = (int)u; i++; continue;
        }
        for (k = 0; k < sizeof reals / sizeof reals[0]; k++)
            if (!strcmp(a, reals[k].name)) {
                if (parse_real(a, v, &r)) return -1;
                *reals[k].dst = r;
                found = 1;
            }
        for (k = 0; k < sizeof ints / sizeof ints[0]; k++)
            if (!strcmp(a, ints[k].name)) {
                if (parse_uint(a, v, 0xFFFFFFFFul, &u)) return -1;
                *ints[k].dst = (uint32_t)u;
                found = 1;
            }
        if (!found) {
            fprintf(stderr, "iwip-bench: error: unknown option: %s (see --help)\n", a);
            return -1;
        }
        i++;
    }
    if (!o->key_file) {
        fprintf(stderr, "iwip-bench: error: --key-file is required\n");
        return -1;
    }
    /* ms on the command line, seconds in the core */
    o->bench.watchdog *= 1e-3;
    o->bench.period *= 1e-3;
    return 0;
}

static int check_options(const options *o, char *err, size_t n)
{
    if (!(o->drop >= 0.0 && o->drop < 1.0))
        return snprintf(err, n, "--drop must be in [0, 1), got %g", o->drop), -1;
    if (!(isfinite(o->latency) && o->latency >= 0.0 && o->latency <= 10000.0))
        return snprintf(err, n, "--latency must be in [0, 10000] ms, got %g", o->latency), -1;
    if (!(isfinite(o->jitter) && o->jitter >= 0.0 && o->jitter <= 10000.0))
        return snprintf(err, n, "--jitter must be in [0, 10000] ms, got %g", o->jitter), -1;
    if (isnan(o->stop_after) || isnan(o->crash_after) || !(o->exit_after >= 0.0))
        return snprintf(err, n, "--stop-after/--crash-after/--exit-after must be numbers (exit-after >= 0)"), -1;
    if (iwip_bench_config_check(&o->bench, err, n) != 0)
        return -1;
    if (iwip_plant_validate(&o->plant, o->x0, err, n) != 0)
        return -1;
    return 0;
}

/* ---------------------------------------------------------------- the port */

#define TXQ 512
typedef struct {
    uint64_t due;
    uint64_t order;
    size_t n;
    iwip_addr to;
    uint8_t d[IWGP_MAX_SIZE];
} txitem;

typedef struct {
    int fd;
    options *o;
    iwip_bench *bench;
    /* the simulated hardware: the actuated plant, the pending session's, and a scratch one that a new
     * HELLO's plant is prepared in, so that neither a pending session nor a refused HELLO disturbs the
     * others (hal.h, prepare) */
    iwip_plant plant[3];
    int act, pend, spare; /* a permutation of 0, 1, 2 */
    double tau, d1, d2;
    /* fault injection */
    uint64_t rng;
    int stopped;
    txitem txq[TXQ];
    size_t ntx;
    uint64_t txorder;
    /* port counters */
    uint64_t sent, send_errors, recv_errors, drop_rx, drop_tx, ignored_stopped, txq_full;
} port;

static port P;
static volatile sig_atomic_t stop_flag;

static void on_signal(int sig)
{
    (void)sig;
    stop_flag = 1;
}

static uint64_t mono_us(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000u + (uint64_t)ts.tv_nsec / 1000u;
}

static uint64_t hal_now(void *ctx)
{
    (void)ctx;
    return mono_us();
}

/* splitmix64: the fault-injection stream (drops, jitter); not for anything secret */
static double frand(port *p)
{
    uint64_t z = (p->rng += 0x9e3779b97f4a7c15ull);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
    z ^= z >> 31;
    return (double)(z >> 11) * (1.0 / 9007199254740992.0);
}

static int hal_prepare(void *ctx, const iwip_plant_config *cfg, const double x0[4], double y0[4], char *err,
                       size_t errlen)
{
    port *p = (port *)ctx;
    iwip_plant *pl = &p->plant[p->spare];
    int t, i;
    if (cfg) {
        if (iwip_plant_init(pl, cfg, x0, err, errlen) != 0)
            return -1;
    } else if (iwip_plant_init(pl, &p->o->plant, p->o->x0, err, errlen) != 0) {
        return -1;
    }
    iwip_plant_measurement(pl, y0);
    for (i = 0; i < 4; i++)
        if (!isfinite(y0[i])) { /* refused: the pending plant stays as it was */
            snprintf(err, errlen, "initial measurement is not finite");
            return -1;
        }
    t = p->pend; /* keep it: the scratch plant becomes the pending one */
    p->pend = p->spare;
    p->spare = t;
    return cfg ? 1 : 0;
}

static void hal_activate(void *ctx)
{
    port *p = (port *)ctx;
    int t = p->act;
    p->act = p->pend;
    p->pend = t;
}

static void hal_apply(void *ctx, double tau, double d1, double d2)
{
    port *p = (port *)ctx;
    p->tau = tau;
    p->d1 = d1;
    p->d2 = d2;
}

static int hal_advance(void *ctx, double h)
{
    port *p = (port *)ctx;
    double y[4];
    return iwip_plant_step(&p->plant[p->act], p->tau, p->d1, p->d2, h, y);
}

static void hal_read(void *ctx, double y[4])
{
    port *p = (port *)ctx;
    iwip_plant_measurement(&p->plant[p->act], y);
}

static int hal_random(void *ctx, uint8_t *buf, size_t n)
{
    (void)ctx;
    while (n) {
        ssize_t r = getrandom(buf, n, 0);
        if (r < 0) {
            if (errno == EINTR)
                continue;
            return -1;
        }
        buf += r;
        n -= (size_t)r;
    }
    return 0;
}

static void raw_send(port *p, const uint8_t *d, size_t n, const iwip_addr *to)
{
    struct sockaddr_in sa;
    memset(&sa, 0, sizeof sa);
    sa.sin_family = AF_INET;
    memcpy(&sa.sin_addr, to->b, 4);
    memcpy(&sa.sin_port, to->b + 4, 2);
    if (sendto(p->fd, d, n, 0, (struct sockaddr *)&sa, sizeof sa) == (ssize_t)n)
        p->sent++;
    else
        p->send_errors++;
}

static void logf_(const char *fmt, const char *a)
{
    fprintf(stderr, "bench: ");
    fprintf(stderr, fmt, a);
    fputc('\n', stderr);
    fflush(stderr);
}

static double bench_time(const port *p)
{
    return p->bench->active.used ? p->bench->active.bench_time : 0.0;
}

/* --stop-after / --crash-after, judged on the bench time after each step (finite values only). */
static void check_faults(port *p)
{
    double t = bench_time(p);
    char num[64];
    if (!isfinite(t))
        return;
    if (isfinite(p->o->crash_after) && t >= p->o->crash_after - 1e-9) {
        snprintf(num, sizeof num, "%.6f", t);
        logf_("fault injection: crashing at bench time %s s (no exit log)", num);
        _exit(3);
    }
    if (isfinite(p->o->stop_after) && t >= p->o->stop_after - 1e-9 && !p->stopped) {
        p->stopped = 1;
        snprintf(num, sizeof num, "%.6f", t);
        logf_("fault injection: stopped answering at bench time %s s", num);
    }
}

static void hal_send(void *ctx, const uint8_t *d, size_t n, const iwip_addr *to)
{
    port *p = (port *)ctx;
    const options *o = p->o;
    double delay_ms = 0.0;
    check_faults(p);
    if (p->stopped)
        return;
    if (o->drop > 0.0 && frand(p) < o->drop) {
        p->drop_tx++;
        return;
    }
    if (o->latency > 0.0 || o->jitter > 0.0) {
        delay_ms = o->latency + (o->jitter > 0.0 ? (2.0 * frand(p) - 1.0) * o->jitter : 0.0);
        if (delay_ms < 0.0)
            delay_ms = 0.0;
    }
    if (delay_ms > 0.0 && n <= IWGP_MAX_SIZE) {
        txitem *t;
        if (p->ntx == TXQ) {
            p->txq_full++;
            raw_send(p, d, n, to);
            return;
        }
        t = &p->txq[p->ntx++];
        t->due = mono_us() + (uint64_t)(delay_ms * 1000.0);
        t->order = p->txorder++;
        t->n = n;
        t->to = *to;
        memcpy(t->d, d, n);
        return;
    }
    raw_send(p, d, n, to);
}

static void flush_tx(port *p, uint64_t now, int all)
{
    size_t i = 0;
    while (i < p->ntx) {
        txitem *t = &p->txq[i];
        if (all || t->due <= now) {
            raw_send(p, t->d, t->n, &t->to);
            p->txq[i] = p->txq[--p->ntx];
        } else {
            i++;
        }
    }
}

static uint64_t next_tx_due(const port *p)
{
    uint64_t m = UINT64_MAX;
    size_t i;
    for (i = 0; i < p->ntx; i++)
        if (p->txq[i].due < m)
            m = p->txq[i].due;
    return m;
}

static void hal_log(void *ctx, const char *line)
{
    (void)ctx;
    logf_("%s", line);
}

/* ---------------------------------------------------------------- exit counts */

typedef struct {
    const char *name;
    uint64_t v;
} kv;

static int kv_cmp(const void *a, const void *b)
{
    return strcmp(((const kv *)a)->name, ((const kv *)b)->name);
}

static void write_counts(FILE *f, const port *p, int pretty)
{
    kv items[IWIP_C_N + 16];
    size_t n = 0, i;
    const iwip_bench *b = p->bench;
    for (i = 0; i < IWIP_C_N; i++)
        if (b->counts[i])
            items[n].name = iwip_counter_names[i], items[n++].v = b->counts[i];
#define PORTC(nm, field) if (p->field) items[n].name = nm, items[n++].v = p->field
    PORTC("sent", sent);
    PORTC("send_errors", send_errors);
    PORTC("recv_errors", recv_errors);
    PORTC("injected.drop_rx", drop_rx);
    PORTC("injected.drop_tx", drop_tx);
    PORTC("ignored.stopped", ignored_stopped);
    PORTC("injected.txq_full", txq_full);
#undef PORTC
    items[n].name = "accepted", items[n++].v = iwip_bench_accepted(b);
    items[n].name = "rejected", items[n++].v = iwip_bench_rejected(b);
    qsort(items, n, sizeof items[0], kv_cmp);
    fputc('{', f);
    for (i = 0; i < n; i++)
        fprintf(f, "%s%s\"%s\": %llu", i ? "," : "", pretty ? "\n " : (i ? " " : ""), items[i].name,
                (unsigned long long)items[i].v);
    fputs(pretty ? "\n}\n" : "}", f);
}

/* ---------------------------------------------------------------- main loop */

static iwip_bench the_bench;

int main(int argc, char **argv)
{
    options o;
    char err[256], kid[9];
    uint8_t key[IWIP_KEY_SIZE];
    struct sockaddr_in sa;
    socklen_t slen = sizeof sa;
    struct sigaction act;
    sigset_t block, orig;
    iwip_hal hal;
    uint64_t t_start;
    int one = 1 << 20, rc = parse_args(argc, argv, &o);
    if (rc)
        return rc > 0 ? 0 : 2;
    if (check_options(&o, err, sizeof err) != 0)
        return die(err);
    memset(&sa, 0, sizeof sa); /* every option is checked before --gen-key writes a key */
    if (inet_pton(AF_INET, o.host, &sa.sin_addr) != 1) {
        snprintf(err, sizeof err, "--host must be an IPv4 address, got '%s'", o.host);
        return die(err);
    }
    if (o.gen_key && iwip_key_generate(o.key_file, o.force, err, sizeof err) != 0)
        return die(err);
    if (iwip_key_load(o.key_file, key, err, sizeof err) != 0)
        return die(err);

    memset(&P, 0, sizeof P);
    P.o = &o;
    P.rng = o.fault_seed;
    P.bench = &the_bench;
    P.act = 0;
    P.pend = 1;
    P.spare = 2;
    if (iwip_plant_init(&P.plant[0], &o.plant, o.x0, err, sizeof err) != 0)
        return die(err);
    P.fd = socket(AF_INET, SOCK_DGRAM | SOCK_CLOEXEC, 0);
    if (P.fd < 0)
        return die(strerror(errno));
    setsockopt(P.fd, SOL_SOCKET, SO_RCVBUF, &one, sizeof one);
    sa.sin_family = AF_INET;
    sa.sin_port = htons((uint16_t)o.port);
    if (bind(P.fd, (struct sockaddr *)&sa, sizeof sa) != 0) {
        snprintf(err, sizeof err, "cannot bind %s:%ld: %s", o.host, o.port, strerror(errno));
        return die(err);
    }
    getsockname(P.fd, (struct sockaddr *)&sa, &slen);

    memset(&hal, 0, sizeof hal);
    hal.ctx = &P;
    hal.prepare = hal_prepare;
    hal.activate = hal_activate;
    hal.apply_torque = hal_apply;
    hal.advance = hal_advance;
    hal.read_sensors = hal_read;
    hal.now_us = hal_now;
    hal.random = hal_random;
    hal.send = hal_send;
    hal.log = hal_log;
    iwip_bench_init(&the_bench, &o.bench, &hal, key, sizeof key);
    iwip_key_id(key, sizeof key, kid);
    iwip_wipe(key, sizeof key);

    prctl(PR_SET_TIMERSLACK, 1000UL); /* 1 us instead of 50 us: ticks wake up on time (best effort) */
    if (o.rt_priority > 0) {
        struct sched_param sp;
        sp.sched_priority = o.rt_priority;
        if (sched_setscheduler(0, SCHED_FIFO, &sp) == 0)
            fprintf(stderr, "bench: SCHED_FIFO priority %d\n", o.rt_priority);
        else
            fprintf(stderr, "bench: --rt-priority %d not applied: %s\n", o.rt_priority, strerror(errno));
    }
    /* signals are delivered only inside ppoll: no race between the flag test and the wait */
    memset(&act, 0, sizeof act);
    act.sa_handler = on_signal;
    sigemptyset(&act.sa_mask);
    sigaction(SIGTERM, &act, NULL);
    sigaction(SIGINT, &act, NULL);
    sigemptyset(&block);
    sigaddset(&block, SIGTERM);
    sigaddset(&block, SIGINT);
    sigprocmask(SIG_BLOCK, &block, &orig);
    sigdelset(&orig, SIGTERM); /* the wait mask: both signals deliverable even if inherited blocked */
    sigdelset(&orig, SIGINT);

    {
        char host[INET_ADDRSTRLEN];
        inet_ntop(AF_INET, &sa.sin_addr, host, sizeof host);
        printf("bench: ready host=%s port=%u protocol=IWGP/%d modes=%s key-id=%s\n", host, ntohs(sa.sin_port),
               IWGP_VERSION,
               o.bench.modes == 3 ? "lockstep,realtime" : o.bench.modes == 1 ? "lockstep" : "realtime", kid);
        fflush(stdout);
    }

    t_start = mono_us();
    while (!stop_flag) {
        struct pollfd pfd;
        struct timespec ts;
        uint64_t now = mono_us(), due = iwip_bench_next_due_us(&the_bench), txd = next_tx_due(&P), wait_us;
        if (P.stopped)
            due = UINT64_MAX;
        if (txd < due)
            due = txd;
        wait_us = 50000;
        if (due != UINT64_MAX)
            wait_us = due > now ? (due - now < wait_us ? due - now : wait_us) : 0;
        ts.tv_sec = (time_t)(wait_us / 1000000u);
        ts.tv_nsec = (long)(wait_us % 1000000u) * 1000L;
        pfd.fd = P.fd;
        pfd.events = POLLIN;
        pfd.revents = 0;
        if (ppoll(&pfd, 1, &ts, &orig) < 0 && errno != EINTR) {
            P.recv_errors++;
            continue;
        }
        if (pfd.revents & POLLIN) {
            int k;
            for (k = 0; k < 64 && !stop_flag; k++) {
                uint8_t buf[IWGP_MAX_SIZE + 1];
                struct sockaddr_in from;
                socklen_t flen = sizeof from;
                iwip_addr a;
                ssize_t r = recvfrom(P.fd, buf, sizeof buf, MSG_DONTWAIT | MSG_TRUNC, (struct sockaddr *)&from,
                                     &flen);
                uint64_t rx = mono_us();
                if (r < 0) {
                    if (errno != EAGAIN && errno != EWOULDBLOCK && errno != EINTR)
                        P.recv_errors++;
                    break;
                }
                if (P.stopped) {
                    P.ignored_stopped++;
                    continue;
                }
                if (o.drop > 0.0 && frand(&P) < o.drop) {
                    P.drop_rx++;
                    continue;
                }
                memset(&a, 0, sizeof a);
                a.len = 6;
                memcpy(a.b, &from.sin_addr, 4);
                memcpy(a.b + 4, &from.sin_port, 2);
                /* MSG_TRUNC gives the real length; anything longer than the buffer is oversized */
                iwip_bench_receive(&the_bench, buf, (size_t)r > sizeof buf ? sizeof buf : (size_t)r, &a, rx);
                check_faults(&P);
            }
        }
        if (!P.stopped) {
            iwip_bench_poll(&the_bench);
            check_faults(&P);
        }
        flush_tx(&P, mono_us(), 0);
        if (isfinite(o.exit_after) && (double)(mono_us() - t_start) * 1e-6 > o.exit_after) {
            fprintf(stderr, "bench: exit after %g s\n", o.exit_after);
            break;
        }
    }
    flush_tx(&P, 0, 1);
    iwip_bench_shutdown(&the_bench);
    close(P.fd);
    fprintf(stderr, "bench: counts ");
    write_counts(stderr, &P, 0);
    fputc('\n', stderr);
    fflush(stderr);
    if (o.stats) {
        FILE *f = fopen(o.stats, "w");
        if (!f)
            return die("cannot write --stats file");
        write_counts(f, &P, 1);
        fclose(f);
    }
    return 0;
}
