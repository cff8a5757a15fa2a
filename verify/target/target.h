/* Services of startup.c for the programs run under qemu-system-arm (mps2-an386). */
#ifndef HEXA_TARGET_H
#define HEXA_TARGET_H

#include <stdint.h>

int hexa_target_main(void);            /* provided by the program; its return is the exit code */
void hexa_target_puts(const char *s);  /* semihosting SYS_WRITE0 */
void hexa_target_put_hex(uint32_t v);  /* eight hex digits and a space */
void hexa_target_exit(int code);
void hexa_target_ticks_start(void);    /* SysTick from 0 on the processor clock */
uint32_t hexa_target_ticks(void);      /* ticks since hexa_target_ticks_start (24 bits) */

#endif
