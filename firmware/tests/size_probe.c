/* Size probe (make sizes): the protocol core linked with stub HAL functions and a static bench, so that
 * size(1) of the result is the flash and RAM a port pays for the core (plus the C runtime's minimum). */
#include "iwip/bench.h"

iwip_bench the_bench; /* all of the core's RAM besides the stack */
unsigned char sizeof_bench[sizeof(iwip_bench)], sizeof_session[sizeof(iwip_session)];

static int prep(void *c, const iwip_plant_config *p, const double x0[4], double y0[4], char *e, size_t n)
{
    (void)c; (void)p; (void)x0; (void)e; (void)n;
    y0[0] = y0[1] = y0[2] = y0[3] = 0.0;
    return 0;
}
static void act(void *c) { (void)c; }
static volatile double sink;
static void apply(void *c, double t, double a, double b) { (void)c; sink = t + a + b; }
static int adv(void *c, double h) { (void)c; sink = h; return 0; }
static void rd(void *c, double y[4]) { (void)c; y[0] = y[1] = y[2] = y[3] = sink; }
static volatile uint64_t clock_us;
static uint64_t now(void *c) { (void)c; return clock_us; }
static int rnd(void *c, uint8_t *b, size_t n) { (void)c; while (n--) *b++ = (uint8_t)clock_us; return 0; }
static volatile uint8_t out;
static void snd(void *c, const uint8_t *d, size_t n, const iwip_addr *t) { (void)c; (void)t; out = d[n - 1]; }

static const iwip_hal hal = {0, prep, act, apply, adv, rd, now, rnd, snd, 0};
static const uint8_t key[32] = {1};
static uint8_t rx[IWGP_MAX_SIZE + 1];

int main(void)
{
    iwip_bench_config c;
    iwip_addr a = {6, {127, 0, 0, 1, 0, 1}};
    sink = sizeof_bench[clock_us & 1] + sizeof_session[clock_us & 1]; /* keep the size markers */
    iwip_bench_default_config(&c);
    iwip_bench_init(&the_bench, &c, &hal, key, sizeof key);
    for (;;) {
        iwip_bench_receive(&the_bench, rx, (size_t)out, &a, clock_us);
        iwip_bench_poll(&the_bench);
    }
}
