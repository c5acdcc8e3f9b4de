/* Proves the fault path: a call through an invalid address must end QEMU with status 3. */
#include <stdint.h>

int main(void)
{
    void (*invalid)(void) = (void (*)(void))(uintptr_t)0xFFFFFFF0u;
    invalid();
    return 0;
}
