/* The board layer of the mps2 port: what changes from one Cortex-M board to another.
 * The MPS2 AN500 as QEMU emulates it: a 25 MHz core clock, SysTick, CMSDK APB UART0 at
 * 0x40004000 (RX interrupt 0), semihosting (emulator build only). See firmware/README.md. */
#ifndef IWIP_MPS2_BOARD_H
#define IWIP_MPS2_BOARD_H

#include <stddef.h>
#include <stdint.h>

#define BOARD_CPU_HZ 25000000u /* SYSCLK of the MPS2 FPGA images (QEMU: SYSCLK_FRQ) */
#define BOARD_UART_BAUD 115200u
#define BOARD_RX_RING 4096u /* bytes buffered by the UART RX interrupt */

void board_init(void);
/* Monotonic microseconds since board_init (SysTick at 1 kHz + the current count). */
uint64_t board_now_us(void);
/* Blocking write of one byte to the serial link. */
void board_uart_put(void *ctx, uint8_t c);
/* Next received byte, or -1 if none is buffered. */
int board_uart_get(void);
/* Bytes lost because the RX ring was full (the main loop fell behind the line). */
uint32_t board_uart_overruns(void);
/* Sleep until the next interrupt if no byte is buffered (SysTick wakes every millisecond). */
void board_idle(void);
/* Wait (awake) up to max_us for a byte: the rest of a frame arrives faster than a sleep/wake-up
 * per byte (QEMU delivers its UART one byte per main-loop iteration). 1 if a byte is buffered. */
int board_wait_byte(uint32_t max_us);
/* Board entropy source (TRNG) for the DRBG: 0 and n bytes, or -1 if the board has none. The
 * MPS2 FPGA images have no TRNG: the default returns -1; a port to a real board replaces it. */
int board_entropy(uint8_t *buf, size_t n);
/* Stop the core for good with interrupts off (the "dying bench" fault injection). */
void board_halt(void) __attribute__((noreturn));

#ifdef IWIP_MPS2_EMULATOR
/* Semihosting (only under an emulator or a debugger; on a bare board it would fault). */
int semihost_cmdline(char *buf, size_t n);
void semihost_write0(const char *s);
void semihost_exit(int code) __attribute__((noreturn));
#endif

#endif
