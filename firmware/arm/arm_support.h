/* Bare-metal support for the replay harness on QEMU's MPS2 boards: semihosting output and
 * exit, and the stack high-water mark. */
#ifndef LMSEL_ARM_SUPPORT_H
#define LMSEL_ARM_SUPPORT_H

#include <stdint.h>

/* printf-like, through semihosting SYS_WRITE0; understands %s %d %ld %lu %llx and %%. */
void lmsel_arm_report(const char *format, ...);
/* SYS_EXIT_EXTENDED: QEMU exits with this status (a plain SYS_EXIT would report success). */
void lmsel_arm_exit(int code) __attribute__((noreturn));

#endif
