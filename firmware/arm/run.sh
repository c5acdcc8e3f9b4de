#!/usr/bin/env bash
# Build an exported firmware and its golden vectors with their replay.c (written beside them:
# DIR/check/, from `lmsel export --with-check`, or DIR itself) for a Cortex-M board, and
# replay them under QEMU. Exit status: the harness's (0 only when every step is
# bit-identical), 3 on a fault, 124 on the wall-clock timeout.
#   firmware/arm/run.sh DIR MACHINE CPU_FLAGS... [-- EXTRA_CFLAGS...]
# LMSEL_LIB=path/liblmsel.a links a library built otherwise (the CMake package) instead of
# compiling DIR/lmsel.c.
set -euo pipefail
dir=$1; machine=$2; shift 2
cpu_flags=(); extra=()
while [ $# -gt 0 ]; do
    if [ "$1" = "--" ]; then shift; extra=("$@"); break; fi
    cpu_flags+=("$1"); shift
done
here=$(cd "$(dirname "$0")" && pwd)
check=$dir/check; [ -f "$check/golden_vectors.c" ] || check=$dir
elf=$dir/replay-$machine.elf
${ARM_CC:-arm-none-eabi-gcc} "${cpu_flags[@]}" -mthumb -mfloat-abi=hard \
    -std=c99 -ffp-contract=off -fno-fast-math -Os -ffunction-sections -fdata-sections \
    -Wall -Wextra -Werror -DLMSEL_ARM "${extra[@]}" \
    -I"$dir" -I"$check" -I"$here" \
    "$here/startup.c" "$check/replay.c" "${LMSEL_LIB:-$dir/lmsel.c}" "$check/golden_vectors.c" \
    -nostartfiles -T "$here/mps2.ld" -Wl,--gc-sections --specs=nano.specs -lm -o "$elf"
echo "== $machine: $elf"
timeout "${QEMU_TIMEOUT:-300}" qemu-system-arm -M "$machine" -nographic -monitor none \
    -semihosting-config enable=on,target=native -kernel "$elf"
