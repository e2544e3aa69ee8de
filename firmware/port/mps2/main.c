/* iwip-bench on a Cortex-M (the MPS2 AN500 board as QEMU emulates it): the IWGP bench core
 * (bench.h) serving the simulated plant (plant.h), datagrams framed on UART0 (frame.h), the
 * CSPRNG an HMAC_DRBG (drbg.h). A host runs `iwip-fmu serial-bridge` between UDP and the serial
 * link; the bridge holds no key.
 *
 * Two builds (firmware/Makefile):
 *   emulator (IWIP_MPS2_EMULATOR, `make mps2`): options on the semihosting command line (the flags of
 *     the Linux bench that make sense on a board), the DRBG seeded from --emulator-seed, the
 *     emulator's stand-in for a TRNG (QEMU has no entropy source to offer the guest);
 *   board (`make mps2-board`): no semihosting, options are the defaults below, and the DRBG is
 *     seeded from board_entropy(); without an entropy source the image refuses to serve.
 * Both read the key from the provisioning page (mps2.ld), written by the flasher (QEMU: -device
 * loader,file=...,addr=0x003FF000), never from the image.
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "board.h"
#include "iwip/bench.h"
#include "iwip/drbg.h"
#include "iwip/frame.h"
#include "iwip/plant.h"

#ifndef IWIP_MPS2_SPIN_US
#define IWIP_MPS2_SPIN_US 0u /* >0: stay awake this long [us] for the rest of a frame instead of sleeping between bytes */
#endif

/* ---------------------------------------------------------------- the provisioning page */

#define PROV_MAGIC "IWIPKEY1"
typedef struct {
    char magic[8];
    uint32_t len; /* key bytes, 16..64 */
    uint8_t key[64];
} provision;
extern const provision __provision;

/* ---------------------------------------------------------------- state */

typedef struct {
    iwip_bench_config bench;
    iwip_plant_config plant;
    double x0[4];
    double drop, stop_after, crash_after;
    uint64_t fault_seed;
    uint8_t seed[48];
    int have_seed;
} options;

typedef struct {
    options o;
    /* the simulated hardware: the actuated plant, the pending session's, and a scratch slot a new
     * HELLO is prepared in (kept only on success: a refused HELLO leaves no state, hal.h) */
    iwip_plant plant[3];
    int act, pend;
    double tau, d1, d2;
    iwip_drbg drbg;
    iwip_frame_rx rx;
    uint64_t rng;
    int stopped;
    uint64_t sent, drop_rx, drop_tx, ignored_stopped, bad_header, bad_kind, rng_errors;
    char kid[9];
} port;

static port P;
static iwip_bench the_bench;

/* ---------------------------------------------------------------- output on the serial link */

static void send_log(const char *a, const char *b)
{
    size_t na = strlen(a), nb = b ? strlen(b) : 0, max = IWIP_FRAME_MAX - IWIP_FRAME_CRC - 1;
    if (na > max)
        na = max;
    if (nb > max - na)
        nb = max - na;
    iwip_frame_write(board_uart_put, NULL, IWIP_FRAME_LOG, (const uint8_t *)a, na, (const uint8_t *)b, nb);
}

static void fatal(const char *msg)
{
    send_log("bench: error: ", msg);
#ifdef IWIP_MPS2_EMULATOR
    semihost_write0("bench: error: ");
    semihost_write0(msg);
    semihost_write0("\n");
    semihost_exit(1);
#else
    for (;;) { /* keep telling the host why, on every INFO request */
        int c = board_uart_get();
        if (c >= 0 && iwip_frame_rx_byte(&P.rx, (uint8_t)c) == 1 && P.rx.buf[0] == IWIP_FRAME_INFO)
            send_log("bench: error: ", msg);
        board_idle();
    }
#endif
}

/* ---------------------------------------------------------------- the HAL */

static uint64_t hal_now(void *ctx)
{
    (void)ctx;
    return board_now_us();
}

static int hal_prepare(void *ctx, const iwip_plant_config *cfg, const double x0[4], double y0[4], char *err,
                       size_t errlen)
{
    port *p = (port *)ctx;
    int s = 3 - p->act - p->pend, i; /* the slot that is neither actuated nor pending */
    iwip_plant *pl = &p->plant[s];
    if (iwip_plant_init(pl, cfg ? cfg : &p->o.plant, cfg ? x0 : p->o.x0, err, errlen) != 0)
        return -1;
    iwip_plant_measurement(pl, y0);
    for (i = 0; i < 4; i++)
        if (!isfinite(y0[i])) {
            const char *m = "the initial measurement is not finite";
            size_t k;
            for (k = 0; err && m[k] && k + 1 < errlen; k++)
                err[k] = m[k];
            if (err && errlen)
                err[k] = 0;
            return -1;
        }
    p->pend = s;
    return cfg ? 1 : 0;
}

static void hal_activate(void *ctx)
{
    port *p = (port *)ctx;
    int old = p->act;
    p->act = p->pend;
    p->pend = old; /* any slot but the actuated one */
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
    port *p = (port *)ctx;
    uint8_t add[8];
    uint64_t t = board_now_us();
    size_t i;
    for (i = 0; i < 8; i++)
        add[i] = (uint8_t)(t >> (8 * i)); /* additional input (SP 800-90A 9.3.1): the request time */
    if (iwip_drbg_generate(&p->drbg, buf, n, add, sizeof add) != 0) {
        uint8_t e[48];
        /* reseed from the TRNG if the board has one; the emulator's seed is used once only */
        if (board_entropy(e, sizeof e) != 0 || iwip_drbg_reseed(&p->drbg, e, sizeof e, NULL, 0) != 0 ||
            iwip_drbg_generate(&p->drbg, buf, n, add, sizeof add) != 0) {
            iwip_wipe(e, sizeof e);
            p->rng_errors++;
            return -1;
        }
        iwip_wipe(e, sizeof e);
    }
    return 0;
}

/* splitmix64: the fault-injection stream (drops); not for anything secret */
static double frand(port *p)
{
    uint64_t z = (p->rng += 0x9e3779b97f4a7c15ull);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
    z ^= z >> 31;
    return (double)(z >> 11) * (1.0 / 9007199254740992.0);
}

static double bench_time(void)
{
    return the_bench.active.used ? the_bench.active.bench_time : 0.0;
}

/* --stop-after / --crash-after on the bench time after each step */
static void check_faults(port *p)
{
    double t = bench_time();
    if (!isfinite(t))
        return;
    if (isfinite(p->o.crash_after) && t >= p->o.crash_after - 1e-9) {
        send_log("bench: fault injection: crashing (the board stops)", NULL);
        board_halt();
    }
    if (isfinite(p->o.stop_after) && t >= p->o.stop_after - 1e-9 && !p->stopped) {
        p->stopped = 1;
        send_log("bench: fault injection: stopped answering", NULL);
    }
}

static void hal_send(void *ctx, const uint8_t *d, size_t n, const iwip_addr *to)
{
    port *p = (port *)ctx;
    uint8_t hdr[1 + IWIP_ADDR_MAX];
    check_faults(p);
    if (p->stopped)
        return;
    if (p->o.drop > 0.0 && frand(p) < p->o.drop) {
        p->drop_tx++;
        return;
    }
    hdr[0] = to->len;
    memcpy(hdr + 1, to->b, to->len);
    if (iwip_frame_write(board_uart_put, NULL, IWIP_FRAME_DATAGRAM, hdr, 1u + to->len, d, n))
        p->sent++;
}

static void hal_log(void *ctx, const char *line)
{
    (void)ctx;
    send_log("bench: ", line);
}

/* ---------------------------------------------------------------- INFO and COUNTS */

static char *put_str(char *o, const char *end, const char *s)
{
    while (*s && o < end)
        *o++ = *s++;
    return o;
}

static char *put_u64(char *o, const char *end, uint64_t v)
{
    char t[21];
    int k = 0;
    do
        t[k++] = (char)('0' + v % 10u);
    while ((v /= 10u) != 0);
    while (k && o < end)
        *o++ = t[--k];
    return o;
}

typedef struct {
    const char *name;
    uint64_t v;
} kv;

static int kv_cmp(const void *a, const void *b)
{
    return strcmp(((const kv *)a)->name, ((const kv *)b)->name);
}

static void send_counts(port *p)
{
    static char line[IWIP_FRAME_MAX - 16];
    kv items[IWIP_C_N + 24];
    size_t n = 0, i;
    char *o = line, *end = line + sizeof line - 2;
    const iwip_bench *b = &the_bench;
    for (i = 0; i < IWIP_C_N; i++)
        if (b->counts[i])
            items[n].name = iwip_counter_names[i], items[n++].v = b->counts[i];
#define PORTC(nm, val)                                                                                                 \
    if (val)                                                                                                           \
    items[n].name = nm, items[n++].v = (val)
    PORTC("sent", p->sent);
    PORTC("injected.drop_rx", p->drop_rx);
    PORTC("injected.drop_tx", p->drop_tx);
    PORTC("ignored.stopped", p->ignored_stopped);
    PORTC("random.errors", p->rng_errors);
    PORTC("serial.frames", p->rx.counts.frames);
    PORTC("serial.dropped.overlong", p->rx.counts.overlong);
    PORTC("serial.dropped.bad_escape", p->rx.counts.bad_escape);
    PORTC("serial.dropped.truncated", p->rx.counts.truncated);
    PORTC("serial.dropped.bad_crc", p->rx.counts.bad_crc);
    PORTC("serial.dropped.bad_header", p->bad_header);
    PORTC("serial.dropped.bad_kind", p->bad_kind);
    PORTC("serial.rx_overruns", (uint64_t)board_uart_overruns());
#undef PORTC
    items[n].name = "accepted", items[n++].v = iwip_bench_accepted(b);
    items[n].name = "rejected", items[n++].v = iwip_bench_rejected(b);
    qsort(items, n, sizeof items[0], kv_cmp);
    o = put_str(o, end, "bench: counts {");
    for (i = 0; i < n; i++) {
        o = put_str(o, end, i ? ", \"" : "\"");
        o = put_str(o, end, items[i].name);
        o = put_str(o, end, "\": ");
        o = put_u64(o, end, items[i].v);
    }
    o = put_str(o, end + 2, "}");
    *o = 0;
    send_log(line, NULL);
}

static void send_info(port *p)
{
    static char line[256];
    char *o = line, *end = line + sizeof line - 1;
    uint8_t m = p->o.bench.modes;
    o = put_str(o, end, "bench: ready protocol=IWGP/");
    o = put_u64(o, end, IWGP_VERSION);
    o = put_str(o, end, m == 3 ? " modes=lockstep,realtime" : m == 1 ? " modes=lockstep" : " modes=realtime");
    o = put_str(o, end, " key-id=");
    o = put_str(o, end, p->kid);
#ifdef IWIP_MPS2_EMULATOR
    o = put_str(o, end, " board=mps2-an500 entropy=emulator-seed");
#else
    o = put_str(o, end, " board=mps2-an500 entropy=trng");
#endif
    *o = 0;
    send_log(line, NULL);
}

/* ---------------------------------------------------------------- one received frame */

static void on_frame(port *p, const uint8_t *f, size_t n, uint64_t rx_us)
{
    switch (f[0]) {
    case IWIP_FRAME_DATAGRAM: {
        iwip_addr a;
        size_t alen = n >= 2 ? f[1] : 0, dn;
        if (n < 2 || alen > IWIP_ADDR_MAX || 2 + alen > n) {
            p->bad_header++;
            return;
        }
        memset(&a, 0, sizeof a);
        a.len = (uint8_t)alen;
        memcpy(a.b, f + 2, alen);
        dn = n - 2 - alen;
        if (p->stopped) {
            p->ignored_stopped++;
            return;
        }
        if (p->o.drop > 0.0 && frand(p) < p->o.drop) {
            p->drop_rx++;
            return;
        }
        /* like a UDP receive into a buffer of IWGP_MAX_SIZE + 1 bytes: longer is oversized (R5) */
        iwip_bench_receive(&the_bench, f + 2 + alen, dn > IWGP_MAX_SIZE + 1 ? IWGP_MAX_SIZE + 1 : dn, &a, rx_us);
        check_faults(p);
        return;
    }
    case IWIP_FRAME_INFO:
        send_info(p);
        return;
    case IWIP_FRAME_COUNTS:
        send_counts(p);
        return;
    default:
        p->bad_kind++;
    }
}

/* ---------------------------------------------------------------- options */

static void default_options(options *o)
{
    memset(o, 0, sizeof *o);
    iwip_bench_default_config(&o->bench);
    iwip_plant_default_config(&o->plant);
    o->stop_after = o->crash_after = INFINITY;
}

#ifdef IWIP_MPS2_EMULATOR
static int hexval(char c)
{
    return c >= '0' && c <= '9' ? c - '0' : c >= 'a' && c <= 'f' ? c - 'a' + 10 : c >= 'A' && c <= 'F' ? c - 'A' + 10 : -1;
}

static char cmdline[1024];
static char errbuf[200];

static const char *bad(const char *what, const char *name)
{
    char *o = errbuf, *end = errbuf + sizeof errbuf - 1;
    o = put_str(o, end, name);
    o = put_str(o, end, what);
    *o = 0;
    return errbuf;
}

/* The semihosting command line: the Linux bench's flags that make sense on a board.
 * Returns NULL or an error message. */
static const char *parse_cmdline(options *o)
{
    char *argv[128], *s = cmdline;
    int argc = 0, i;
    if (semihost_cmdline(cmdline, sizeof cmdline) != 0)
        return "no semihosting command line (run the emulator build under qemu-system-arm -semihosting-config)";
    while (*s && argc < 128) {
        while (*s == ' ')
            *s++ = 0;
        if (!*s)
            break;
        argv[argc++] = s;
        while (*s && *s != ' ')
            s++;
    }
    for (i = 1; i < argc; i++) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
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
            {"--session-timeout", &o->bench.session_timeout}, {"--drop", &o->drop},
            {"--stop-after", &o->stop_after}, {"--crash-after", &o->crash_after},
        };
        struct {
            const char *name;
            uint32_t *dst;
        } ints[] = {{"--substeps", &o->plant.substeps}, {"--encoder-cpr", &o->plant.encoder_cpr},
                    {"--delay-steps", &o->plant.delay_steps}};
        size_t k;
        int found = 0;
        char *end;
        if (!strcmp(a, "--ignore-config")) {
            o->bench.accept_config = 0;
            continue;
        }
        if (!v)
            return bad(": unknown option or missing value", a);
        i++;
        if (!strcmp(a, "--mode")) {
            if (!strcmp(v, "any"))
                o->bench.modes = 3;
            else if (!strcmp(v, "lockstep"))
                o->bench.modes = 1;
            else if (!strcmp(v, "realtime"))
                o->bench.modes = 2;
            else
                return bad(" must be any, lockstep or realtime", a);
            continue;
        }
        if (!strcmp(a, "--emulator-seed")) {
            size_t j;
            if (strlen(v) != 2 * sizeof o->seed)
                return bad(" expects 96 hex digits (48 bytes)", a);
            for (j = 0; j < sizeof o->seed; j++) {
                int hi = hexval(v[2 * j]), lo = hexval(v[2 * j + 1]);
                if (hi < 0 || lo < 0)
                    return bad(" expects 96 hex digits (48 bytes)", a);
                o->seed[j] = (uint8_t)(hi << 4 | lo);
            }
            o->have_seed = 1;
            continue;
        }
        if (!strcmp(a, "--fault-seed") || !strcmp(a, "--seed")) {
            long long x = strtoll(v, &end, 10);
            if (end == v || *end)
                return bad(" expects an integer", a);
            if (a[2] == 'f')
                o->fault_seed = (uint64_t)x;
            else if (x < INT32_MIN || x > INT32_MAX)
                return bad(" expects an int32", a);
            else
                o->plant.seed = (int32_t)x;
            continue;
        }
        for (k = 0; k < sizeof reals / sizeof reals[0]; k++)
            if (!strcmp(a, reals[k].name)) {
                double r = strtod(v, &end);
                if (end == v || *end)
                    return bad(" expects a number", a);
                *reals[k].dst = r;
                found = 1;
            }
        for (k = 0; k < sizeof ints / sizeof ints[0]; k++)
            if (!strcmp(a, ints[k].name)) {
                unsigned long long x = strtoull(v, &end, 10);
                if (end == v || *end || *v == '-' || x > 0xFFFFFFFFull)
                    return bad(" expects an integer in 0..4294967295", a);
                *ints[k].dst = (uint32_t)x;
                found = 1;
            }
        if (!found)
            return bad(": unknown option (host-only flags such as --latency or --key-file are not "
                       "served by the board)",
                       a);
    }
    /* ms on the command line, seconds in the core */
    o->bench.watchdog *= 1e-3;
    o->bench.period *= 1e-3;
    if (!(o->drop >= 0.0 && o->drop < 1.0))
        return "--drop must be in [0, 1)";
    return NULL;
}
#endif

/* ---------------------------------------------------------------- main */

int main(void)
{
    static const char pers[] = "IWGP bench mps2 HMAC_DRBG";
    char err[256];
    uint8_t key[64], e[48];
    const provision *pv = &__provision;
    iwip_hal hal;
    size_t keylen;

    board_init();
    iwip_frame_rx_init(&P.rx);
    default_options(&P.o);
#ifdef IWIP_MPS2_EMULATOR
    P.o.bench.watchdog *= 1e3; /* the command line takes milliseconds */
    P.o.bench.period *= 1e3;
    {
        const char *msg = parse_cmdline(&P.o);
        if (msg)
            fatal(msg);
    }
#endif
    if (iwip_bench_config_check(&P.o.bench, err, sizeof err) != 0 ||
        iwip_plant_validate(&P.o.plant, P.o.x0, err, sizeof err) != 0 ||
        iwip_plant_init(&P.plant[0], &P.o.plant, P.o.x0, err, sizeof err) != 0)
        fatal(err);
    /* SP 800-90A 11.3: the health test (known answers) before the DRBG is used */
    if (iwip_drbg_selftest() != 0)
        fatal("HMAC_DRBG known-answer test failed");
    if (board_entropy(e, sizeof e) == 0) {
        iwip_drbg_instantiate(&P.drbg, e, 32, e + 32, 16, (const uint8_t *)pers, sizeof pers - 1);
    } else {
#ifdef IWIP_MPS2_EMULATOR
        /* the emulator's stand-in for a TRNG: a seed given at boot; only this build accepts one */
        if (!P.o.have_seed)
            fatal("no entropy source: the emulator build needs --emulator-seed (96 hex digits) on the "
                  "semihosting command line");
        iwip_drbg_instantiate(&P.drbg, P.o.seed, 32, P.o.seed + 32, 16, (const uint8_t *)pers, sizeof pers - 1);
        iwip_wipe(P.o.seed, sizeof P.o.seed);
#else
        fatal("no entropy source: this board has no TRNG (implement board_entropy() in port/mps2/board.c); "
              "a seed given at boot is accepted by the emulator build only");
#endif
    }
    iwip_wipe(e, sizeof e);
    if (memcmp(pv->magic, PROV_MAGIC, 8) != 0 || pv->len < 16 || pv->len > 64)
        fatal("no key provisioned: write the record 'IWIPKEY1' | u32 length | key to the provisioning page "
              "at 0x003FF000 (QEMU: -device loader,file=KEY.bin,addr=0x003FF000)");
    keylen = pv->len;
    memcpy(key, pv->key, keylen);

    P.act = 0;
    P.pend = 1;
    P.rng = P.o.fault_seed;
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
    iwip_bench_init(&the_bench, &P.o.bench, &hal, key, keylen);
    iwip_key_id(key, keylen, P.kid);
    iwip_wipe(key, sizeof key);
    send_info(&P);

    for (;;) {
        int c;
        while ((c = board_uart_get()) >= 0) {
            size_t n = iwip_frame_rx_byte(&P.rx, (uint8_t)c);
            if (n)
                on_frame(&P, P.rx.buf, n, board_now_us());
        }
        if (!P.stopped && board_now_us() >= iwip_bench_next_due_us(&the_bench)) {
            iwip_bench_poll(&the_bench);
            check_faults(&P);
        }
        if (IWIP_MPS2_SPIN_US && (P.rx.n || P.rx.esc)) /* inside a frame: its next byte is on its way */
            board_wait_byte(IWIP_MPS2_SPIN_US);
        else
            board_idle();
    }
}
