/*
 * Bare-metal start-up for the on-target equivalence and instruction-count runs under
 * qemu-system-arm -M mps2-an386 (Cortex-M4F). Reset copies .data, clears .bss, turns on
 * the FPU (CPACR: CP10 and CP11 full access), calls hexa_target_main and reports its
 * return value to the host through ARM semihosting (SYS_EXIT_EXTENDED). Output goes through
 * semihosting SYS_WRITE0. Nothing here is part of the generated controller.
 */
#include <stdint.h>

#include "target.h"

extern uint32_t _data_load, _data_start, _data_end, _bss_start, _bss_end, _stack_top;

void hexa_target_reset(void);
static void hexa_target_fault(void);

/* Initial stack pointer, then the exception handlers of the Cortex-M4 core. */
__attribute__((section(".vectors"), used)) static void (*const vectors[16])(void) = {
    (void (*)(void))(&_stack_top), hexa_target_reset, hexa_target_fault, hexa_target_fault,
    hexa_target_fault, hexa_target_fault, hexa_target_fault, 0, 0, 0, 0,
    hexa_target_fault, hexa_target_fault, 0, hexa_target_fault, hexa_target_fault,
};

static int semihost(int op, const void *arg)
{
    register int r0 __asm__("r0") = op;
    register const void *r1 __asm__("r1") = arg;
    __asm__ volatile("bkpt 0xab" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}

void hexa_target_puts(const char *s)
{
    (void)semihost(0x04, s); /* SYS_WRITE0 */
}

void hexa_target_exit(int code)
{
    const uint32_t block[2] = {0x20026u, (uint32_t)code}; /* ADP_Stopped_ApplicationExit */
    (void)semihost(0x20, block);                          /* SYS_EXIT_EXTENDED */
    for (;;) {
    }
}

static void hexa_target_fault(void)
{
    hexa_target_puts("FAULT\n");
    hexa_target_exit(99);
}

void hexa_target_reset(void)
{
    uint32_t *src = &_data_load;
    for (uint32_t *dst = &_data_start; dst < &_data_end;) {
        *dst++ = *src++;
    }
    for (uint32_t *dst = &_bss_start; dst < &_bss_end;) {
        *dst++ = 0u;
    }
    volatile uint32_t *cpacr = (volatile uint32_t *)0xE000ED88u;
    *cpacr |= 0xFu << 20;
    __asm__ volatile("dsb\n\tisb");
    hexa_target_exit(hexa_target_main());
}

/* SysTick on the processor clock, counting down from its 24-bit maximum. */
void hexa_target_ticks_start(void)
{
    volatile uint32_t *syst = (volatile uint32_t *)0xE000E010u;
    syst[0] = 0u;
    syst[1] = 0x00FFFFFFu; /* reload */
    syst[2] = 0u;          /* current */
    syst[0] = 0x5u;        /* enable, processor clock, no interrupt */
}

uint32_t hexa_target_ticks(void)
{
    volatile uint32_t *syst = (volatile uint32_t *)0xE000E010u;
    return 0x00FFFFFFu - (syst[2] & 0x00FFFFFFu);
}

void hexa_target_put_hex(uint32_t v)
{
    char buf[10];
    for (int i = 0; i < 8; ++i) {
        buf[i] = "0123456789abcdef"[(v >> (28 - 4 * i)) & 0xFu];
    }
    buf[8] = ' ';
    buf[9] = '\0';
    hexa_target_puts(buf);
}
