/* The board layer of the mps2 port (board.h): SysTick clock, CMSDK UART, semihosting. */
#include "board.h"

#define REG(a) (*(volatile uint32_t *)(a))

/* SysTick (ARMv7-M ARM B3.3) */
#define SYST_CSR REG(0xE000E010u)
#define SYST_RVR REG(0xE000E014u)
#define SYST_CVR REG(0xE000E018u)
#define SYST_TICKS (BOARD_CPU_HZ / 1000u) /* counts per millisecond */

/* CMSDK APB UART0 (Arm DDI 0479, 4.3) */
#define UART0 0x40004000u
#define UART_DATA REG(UART0 + 0x00u)
#define UART_STATE REG(UART0 + 0x04u)
#define UART_CTRL REG(UART0 + 0x08u)
#define UART_INTCLR REG(UART0 + 0x0Cu)
#define UART_BAUDDIV REG(UART0 + 0x10u)
#define UART_STATE_TXFULL 1u
#define UART_STATE_RXFULL 2u
#define UART_CTRL_TX_EN 1u
#define UART_CTRL_RX_EN 2u
#define UART_CTRL_RX_INT 8u
#define UART_INT_RX 2u
#define UART0_RX_IRQ 0u

#define NVIC_ISER0 REG(0xE000E100u)

static volatile uint32_t ms_ticks;
static volatile uint8_t rx_ring[BOARD_RX_RING];
static volatile uint32_t rx_head, rx_tail, rx_overruns;

void SysTick_Handler(void);
void UART0RX_Handler(void);

void SysTick_Handler(void)
{
    ms_ticks++;
}

void UART0RX_Handler(void)
{
    /* clear first, then drain: a byte arriving after the last RXFULL test raises the interrupt
     * again (clearing after the drain could lose that interrupt, and with a one-byte holding
     * register nothing would ever arrive again) */
    UART_INTCLR = UART_INT_RX;
    while (UART_STATE & UART_STATE_RXFULL) {
        uint8_t c = (uint8_t)UART_DATA;
        uint32_t h = rx_head, next = (h + 1u) % BOARD_RX_RING;
        if (next == rx_tail) {
            rx_overruns++;
        } else {
            rx_ring[h] = c;
            rx_head = next;
        }
    }
}

void board_init(void)
{
    SYST_RVR = SYST_TICKS - 1u;
    SYST_CVR = 0;
    SYST_CSR = 7u; /* processor clock, interrupt, enable */
    UART_BAUDDIV = BOARD_CPU_HZ / BOARD_UART_BAUD;
    UART_CTRL = UART_CTRL_TX_EN | UART_CTRL_RX_EN | UART_CTRL_RX_INT;
    NVIC_ISER0 = 1u << UART0_RX_IRQ;
    __asm volatile("cpsie i" ::: "memory");
}

uint64_t board_now_us(void)
{
    uint32_t ms, cvr;
    do { /* a SysTick wrap between the two reads shows as a changed ms count: read again */
        ms = ms_ticks;
        cvr = SYST_CVR;
    } while (ms != ms_ticks);
    return (uint64_t)ms * 1000u + (uint64_t)((SYST_TICKS - 1u - cvr) / (BOARD_CPU_HZ / 1000000u));
}

void board_uart_put(void *ctx, uint8_t c)
{
    (void)ctx;
    while (UART_STATE & UART_STATE_TXFULL) {
    }
    UART_DATA = c;
}

int board_uart_get(void)
{
    uint32_t t = rx_tail;
    int c;
    if (t == rx_head)
        return -1;
    c = rx_ring[t];
    rx_tail = (t + 1u) % BOARD_RX_RING;
    return c;
}

uint32_t board_uart_overruns(void)
{
    return rx_overruns;
}

void board_idle(void)
{
    __asm volatile("cpsid i" ::: "memory");
    if (rx_tail == rx_head)
        __asm volatile("dsb\n\twfi" ::: "memory"); /* a pending interrupt ends the WFI even when masked */
    __asm volatile("cpsie i" ::: "memory");
}

int board_wait_byte(uint32_t max_us)
{
    /* spin on RAM only (the millisecond count of the SysTick interrupt): no device register reads */
    uint32_t start = ms_ticks, ms = max_us / 1000u + 1u;
    while (rx_tail == rx_head)
        if (ms_ticks - start >= ms)
            return 0;
    return 1;
}

__attribute__((weak)) int board_entropy(uint8_t *buf, size_t n)
{
    (void)buf;
    (void)n;
    return -1; /* the MPS2 AN500 has no TRNG */
}

void board_halt(void)
{
    __asm volatile("cpsid i" ::: "memory");
    for (;;)
        __asm volatile("wfi");
}

#ifdef IWIP_MPS2_EMULATOR
/* ARM semihosting: BKPT 0xAB with the operation in r0 and its argument block in r1. */
static int semihost(int op, void *arg)
{
    register int r0 __asm__("r0") = op;
    register void *r1 __asm__("r1") = arg;
    __asm volatile("bkpt 0xAB" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}

int semihost_cmdline(char *buf, size_t n)
{
    struct {
        char *buf;
        int len;
    } blk;
    blk.buf = buf;
    blk.len = (int)n;
    if (semihost(0x15, &blk) != 0) /* SYS_GET_CMDLINE */
        return -1;
    buf[blk.len < (int)n ? blk.len : (int)n - 1] = 0;
    return 0;
}

void semihost_write0(const char *s)
{
    semihost(0x04, (void *)s); /* SYS_WRITE0 */
}

void semihost_exit(int code)
{
    struct {
        uint32_t reason, code;
    } blk;
    blk.reason = 0x20026u; /* ADP_Stopped_ApplicationExit */
    blk.code = (uint32_t)code;
    semihost(0x20, &blk); /* SYS_EXIT_EXTENDED */
    board_halt();
}
#endif
