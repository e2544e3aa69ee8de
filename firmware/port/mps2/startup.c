/* Startup of the mps2 port: vector table, reset handler (FPU on, .data copied, .bss zeroed),
 * fault handlers, and the two newlib hooks a bare-metal image needs. No heap for the bench:
 * newlib's strtod/snprintf of a double (option parsing, the simulated plant's refusal messages)
 * take their Bigint buffers from a fixed arena of NEWLIB_ARENA bytes; nothing else allocates. */
#include <errno.h>
#include <stddef.h>
#include <stdint.h>

#include "board.h"

extern uint32_t __data_start, __data_end, __data_load, __bss_start, __bss_end, __stack_top;
int main(void);
void Reset_Handler(void);
void Default_Handler(void);
void HardFault_Handler(void);
void SysTick_Handler(void);
void UART0RX_Handler(void);
void *_sbrk(ptrdiff_t incr);
void _exit(int code) __attribute__((noreturn));

void Default_Handler(void)
{
    board_halt();
}

void HardFault_Handler(void)
{
#ifdef IWIP_MPS2_EMULATOR
    semihost_write0("bench: error: hard fault\n");
    semihost_exit(70);
#else
    board_halt();
#endif
}

void Reset_Handler(void)
{
    uint32_t *s, *d;
#if defined(__ARM_FP)
    *(volatile uint32_t *)0xE000ED88u |= 0xFu << 20; /* CPACR: CP10, CP11 full access */
    __asm volatile("dsb\n\tisb" ::: "memory");
#endif
    for (s = &__data_load, d = &__data_start; d < &__data_end;)
        *d++ = *s++;
    for (d = &__bss_start; d < &__bss_end;)
        *d++ = 0;
    _exit(main());
}

__attribute__((section(".vectors"), used)) static void (*const vectors[16 + 32])(void) = {
    (void (*)(void))(uintptr_t)&__stack_top,
    Reset_Handler,
    Default_Handler,   /* NMI */
    HardFault_Handler, /* HardFault */
    HardFault_Handler, /* MemManage */
    HardFault_Handler, /* BusFault */
    HardFault_Handler, /* UsageFault */
    0, 0, 0, 0,
    Default_Handler, /* SVCall */
    Default_Handler, /* DebugMonitor */
    0,
    Default_Handler, /* PendSV */
    SysTick_Handler,
    UART0RX_Handler, /* IRQ 0: UART0 RX */
    Default_Handler, Default_Handler, Default_Handler, Default_Handler, Default_Handler, Default_Handler,
    Default_Handler, Default_Handler, Default_Handler, Default_Handler, Default_Handler, Default_Handler,
    Default_Handler, Default_Handler, Default_Handler, Default_Handler, Default_Handler, Default_Handler,
    Default_Handler, Default_Handler, Default_Handler, Default_Handler, Default_Handler, Default_Handler,
    Default_Handler, Default_Handler, Default_Handler, Default_Handler, Default_Handler, Default_Handler,
    Default_Handler,
};

#ifndef NEWLIB_ARENA
#define NEWLIB_ARENA 16384u
#endif
static uint8_t arena[NEWLIB_ARENA] __attribute__((aligned(8)));
static size_t arena_used;

void *_sbrk(ptrdiff_t incr)
{
    void *p;
    if (incr < 0 || (size_t)incr > NEWLIB_ARENA - arena_used) {
        errno = ENOMEM;
        return (void *)-1;
    }
    p = arena + arena_used;
    arena_used += (size_t)incr;
    return p;
}

void _exit(int code)
{
#ifdef IWIP_MPS2_EMULATOR
    semihost_exit(code);
#else
    (void)code;
    board_halt();
#endif
}

/* newlib's reentrancy layer links these (stdio, abort); the image has no files and no processes */
struct stat;
int _kill(int pid, int sig);
int _getpid(void);
int _write(int fd, const char *p, int n);
int _read(int fd, char *p, int n);
int _close(int fd);
int _fstat(int fd, struct stat *st);
int _isatty(int fd);
int _lseek(int fd, int off, int whence);
int _kill(int pid, int sig)
{
    (void)pid;
    _exit(128 + sig);
}
int _getpid(void)
{
    return 1;
}
int _write(int fd, const char *p, int n)
{
    (void)fd, (void)p, (void)n;
    errno = ENOSYS;
    return -1;
}
int _read(int fd, char *p, int n)
{
    (void)fd, (void)p, (void)n;
    errno = ENOSYS;
    return -1;
}
int _close(int fd)
{
    (void)fd;
    errno = ENOSYS;
    return -1;
}
int _fstat(int fd, struct stat *st)
{
    (void)fd, (void)st;
    errno = ENOSYS;
    return -1;
}
int _isatty(int fd)
{
    (void)fd;
    return 0;
}
int _lseek(int fd, int off, int whence)
{
    (void)fd, (void)off, (void)whence;
    errno = ENOSYS;
    return -1;
}
