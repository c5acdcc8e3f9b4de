/* Start-up for the replay harness on Cortex-M (QEMU mps2-an386 and mps2-an500): the vector
 * table, the reset handler (copy .data, zero .bss, enable the FPU, paint the stack, run main,
 * measure the stack, exit through semihosting with main's status), and fault handlers that
 * exit with status 3 so that a fault can never look like success. */
#include <stdarg.h>
#include <stdint.h>

#include "arm_support.h"

extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _sstack, _estack;
extern int main(void);

#define STACK_PAINT 0xC5C5C5C5u
#define SYS_WRITE0 0x04
#define SYS_EXIT_EXTENDED 0x20
#define ADP_STOPPED_APPLICATION_EXIT 0x20026

static int semihost(int operation, const void *argument)
{
    register int r0 __asm__("r0") = operation;
    register const void *r1 __asm__("r1") = argument;
    __asm__ volatile("bkpt 0xAB" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}

void lmsel_arm_exit(int code)
{
    uint32_t block[2] = {ADP_STOPPED_APPLICATION_EXIT, (uint32_t)code};
    semihost(SYS_EXIT_EXTENDED, block);
    for (;;) {
    }
}

static char *put_text(char *out, char *end, const char *text)
{
    while (*text && out < end) {
        *out++ = *text++;
    }
    return out;
}

static char *put_unsigned(char *out, char *end, unsigned long long value, unsigned base)
{
    char digits[24];
    int n = 0;
    do {
        unsigned d = (unsigned)(value % base);
        digits[n++] = (char)(d < 10 ? '0' + d : 'a' + d - 10);
        value /= base;
    } while (value && n < 24);
    while (n > 0 && out < end) {
        *out++ = digits[--n];
    }
    return out;
}

void lmsel_arm_report(const char *format, ...)
{
    char buffer[256];
    char *out = buffer, *end = buffer + sizeof buffer - 1;
    va_list args;
    va_start(args, format);
    while (*format && out < end) {
        if (*format != '%') {
            *out++ = *format++;
            continue;
        }
        ++format;
        if (format[0] == 's') {
            out = put_text(out, end, va_arg(args, const char *));
            format += 1;
        } else if (format[0] == 'd' || (format[0] == 'l' && format[1] == 'd')) {
            long value = format[0] == 'd' ? va_arg(args, int) : va_arg(args, long);
            if (value < 0 && out < end) {
                *out++ = '-';
                value = -value;
            }
            out = put_unsigned(out, end, (unsigned long)value, 10);
            format += format[0] == 'd' ? 1 : 2;
        } else if (format[0] == 'l' && format[1] == 'u') {
            out = put_unsigned(out, end, va_arg(args, unsigned long), 10);
            format += 2;
        } else if (format[0] == 'l' && format[1] == 'l' && format[2] == 'x') {
            out = put_unsigned(out, end, va_arg(args, unsigned long long), 16);
            format += 3;
        } else {
            *out++ = '%';
            if (*format == '%') {
                ++format;
            }
        }
    }
    va_end(args);
    *out = '\0';
    semihost(SYS_WRITE0, buffer);
}

static uint32_t stack_high_water(void)
{
    const uint32_t *word = &_sstack;
    while (word < &_estack && *word == STACK_PAINT) {
        ++word;
    }
    return (uint32_t)((uintptr_t)&_estack - (uintptr_t)word);
}

void Reset_Handler(void)
{
    uint32_t *src = &_sidata, *dst = &_sdata;
    uint32_t *sp;
    int status;
    while (dst < &_edata) {
        *dst++ = *src++;
    }
    for (dst = &_sbss; dst < &_ebss; ++dst) {
        *dst = 0;
    }
    /* CPACR: full access to CP10 and CP11, the FPU */
    *(volatile uint32_t *)0xE000ED88u |= 0xFu << 20;
    __asm__ volatile("dsb\n\tisb" ::: "memory");
    __asm__ volatile("mov %0, sp" : "=r"(sp));
    for (dst = &_sstack; dst < sp - 16; ++dst) {
        *dst = STACK_PAINT;
    }
    status = main();
    lmsel_arm_report("stack high-water: %lu bytes\n", (unsigned long)stack_high_water());
    lmsel_arm_exit(status);
}

static void fault(const char *name)
{
    lmsel_arm_report("FAULT: %s\n", name);
    lmsel_arm_exit(3);
}

void NMI_Handler(void) { fault("NMI"); }
void HardFault_Handler(void) { fault("HardFault"); }
void MemManage_Handler(void) { fault("MemManage"); }
void BusFault_Handler(void) { fault("BusFault"); }
void UsageFault_Handler(void) { fault("UsageFault"); }
void Other_Handler(void) { fault("unexpected exception"); }

typedef void (*vector)(void);

__attribute__((section(".vectors"), used)) const vector vector_table[16] = {
    (vector)(uintptr_t)&_estack, Reset_Handler, NMI_Handler, HardFault_Handler,
    MemManage_Handler, BusFault_Handler, UsageFault_Handler, Other_Handler,
    Other_Handler, Other_Handler, Other_Handler, Other_Handler,
    Other_Handler, Other_Handler, Other_Handler, Other_Handler,
};
