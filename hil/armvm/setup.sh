#!/usr/bin/env bash
# setup.sh - the optional parts of `make hil-armvm` (run by `bash tools/setup.sh --armvm`): qemu-system-arm, and Debian's armhf kernel + static busybox unpacked into build/hil/armvm/parts.
set -euo pipefail
cd "$(dirname "$0")/../.."
PARTS=build/hil/armvm/parts
SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi

if ! dpkg-query -W -f='${Status}' qemu-system-arm 2>/dev/null | grep -q "install ok installed"; then
    echo "setup --armvm: installing qemu-system-arm"
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends qemu-system-arm
fi

# The armhf packages through apt with a private state directory: the machine's own apt
# configuration (its architectures, its package lists) stays as it is.
APT_DIR=build/hil/armvm/apt
mkdir -p "$APT_DIR/lists/partial" "$APT_DIR/cache/archives/partial" "$APT_DIR/debs" "$PARTS"
APT_OPTS=(-o APT::Architecture=armhf -o APT::Architectures::=armhf
          -o Dir::State::Lists="$PWD/$APT_DIR/lists" -o Dir::Cache="$PWD/$APT_DIR/cache"
          -o Dir::State::status=/dev/null -o Debug::NoLocking=1)
apt-get "${APT_OPTS[@]}" update -qq
# linux-image-armmp names the current kernel package (linux-image-<abi>-armmp).
KPKG=$(apt-cache "${APT_OPTS[@]}" depends linux-image-armmp | awk '/Depends: linux-image-[0-9]/ {print $2; exit}')
if [ -z "$KPKG" ]; then
    echo "setup --armvm: apt cannot resolve linux-image-armmp for armhf" >&2
    exit 1
fi
(cd "$APT_DIR/debs" && rm -f ./*.deb && apt-get "${APT_OPTS[@]}" download "$KPKG" busybox-static:armhf 2>&1 \
    | grep -v "unsandboxed" || true)
rm -rf "$PARTS/kernel" "$PARTS/busybox"
dpkg-deb -x "$APT_DIR"/debs/linux-image-*.deb "$PARTS/kernel"
dpkg-deb -x "$APT_DIR"/debs/busybox-static_*.deb "$PARTS/busybox"
rm -f "$APT_DIR"/debs/*.deb "$APT_DIR"/cache/*.bin
KVER=$(basename "$(ls -d "$PARTS"/kernel/lib/modules/*)")
# The .deb carries no modules.dep (its postinst makes it): depmod reads the ARM modules fine.
/sbin/depmod -b "$PARTS/kernel" "$KVER"
echo "setup --armvm: $KPKG ($(du -sh "$PARTS/kernel" | cut -f1) unpacked), busybox-static:armhf in $PARTS"
