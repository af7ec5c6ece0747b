#!/usr/bin/env bash
# Install what `hil vm` needs to boot a tiny QEMU guest with a real SocketCAN vcan0:
# QEMU (software emulation works, KVM is used when /dev/kvm is usable), a stock Debian kernel
# (its vcan, can-raw, 9p and overlay modules), a static busybox for the initramfs, and can-utils
# (candump/cansend inside the guest). Idempotent: quick when everything is already installed.
# INITRD=No: `hil vm` builds its own 1.5 MB initramfs; Debian's initramfs-tools would add ~40 s.
set -euo pipefail

PACKAGES=(qemu-system-x86 linux-image-amd64 busybox-static can-utils)

have_all() {
    command -v qemu-system-x86_64 >/dev/null 2>&1 || return 1
    command -v candump >/dev/null 2>&1 || return 1
    [ -x /bin/busybox ] || [ -x /usr/bin/busybox ] || return 1
    compgen -G "/boot/vmlinuz-*" >/dev/null || return 1
    local pkg
    for pkg in "${PACKAGES[@]}"; do
        dpkg-query -W -f='${Status}\n' "$pkg" 2>/dev/null | grep -q '^install ok installed$' || return 1
    done
}

if have_all; then
    echo "vm-deps: already installed (${PACKAGES[*]})"
    exit 0
fi

SUDO=()
if [ "$(id -u)" -ne 0 ]; then
    SUDO=(sudo)
fi

export DEBIAN_FRONTEND=noninteractive
"${SUDO[@]}" apt-get update -qq
"${SUDO[@]}" env INITRD=No DEBIAN_FRONTEND=noninteractive \
    apt-get install -y -qq --no-install-recommends "${PACKAGES[@]}"
have_all || { echo "vm-deps: install finished but something is still missing" >&2; exit 1; }
echo "vm-deps: installed (${PACKAGES[*]})"
