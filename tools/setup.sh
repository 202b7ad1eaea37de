#!/usr/bin/env bash
# setup.sh - installs what the project needs on a fresh Debian 12 machine: Debian packages and the Python venv.
set -euo pipefail
cd "$(dirname "$0")/.."

# Debian packages: cross-compiler, qemu (user mode for ARM tests, system mode
# for the HIL guest that brings its own SocketCAN kernel), a kernel with vcan,
# busybox for the guest's initramfs, valgrind (cycle cost), clang (libFuzzer).
APT_PACKAGES=(
    build-essential make git ca-certificates
    python3 python3-venv python3-dev
    gcc-arm-linux-gnueabihf libc6-dev-armhf-cross qemu-user-static
    qemu-system-x86 linux-image-amd64 busybox-static cpio
    valgrind clang libclang-rt-14-dev iproute2 can-utils
)
SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
missing=()
for p in "${APT_PACKAGES[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ "${#missing[@]}" -gt 0 ]; then
    echo "setup: installing Debian packages: ${missing[*]}"
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi

# Python: a project venv with pinned-enough dependencies, the package editable.
PYTHON="${PYTHON:-python3}"
if [ ! -x .venv/bin/python ]; then
    echo "setup: creating .venv with $($PYTHON --version)"
    "$PYTHON" -m venv .venv
fi
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -e '.[dev]'
# Optional, never in CI: the parts of `make hil-armvm` (qemu-system-arm, Debian's armhf kernel and
# busybox; docs/hil.md, "ARM kernel guest").
if [ "${1:-}" = "--armvm" ]; then bash hil/armvm/setup.sh; fi
echo "setup: done"
