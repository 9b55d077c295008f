#!/usr/bin/env bash
# The tools of the PE program's Arm build and its emulated Cortex-M4F: install them (Debian
# packages, as root) when they are missing, or fail at once naming the packages.
set -euo pipefail
. "$(dirname "$0")/../../../tests/require-packages.sh"
missing() {
    for tool in arm-none-eabi-gcc arm-none-eabi-objdump arm-none-eabi-size qemu-system-arm make; do
        command -v "$tool" >/dev/null || { echo "$tool"; return 0; }
    done
    # newlib: the C library routines the program links (memcpy, memset).
    [ -n "$(arm-none-eabi-gcc -print-file-name=libc_nano.a | grep /)" ] || echo "libc_nano.a"
}
require_packages require-tools.sh "gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm make" \
    "the PE program's Arm build and its emulation"
