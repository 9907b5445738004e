# shellcheck shell=bash
# Helpers shared by tests/vcan/*.sh: messages, idempotent installs, kernel lookup, vcan detection.
# Sourced, not run.

# shellcheck disable=SC2034 # KVER, KERNEL, MODROOT, VCAN_CREATED are read by the sourcing script.
VCAN_TAG=${VCAN_TAG:-vcan}

say() { printf '%s: %s\n' "$VCAN_TAG" "$*" >&2; }
die() {
    printf '%s: error: %s\n' "$VCAN_TAG" "$*" >&2
    exit 1
}

is_root() { [ "$(id -u)" -eq 0 ]; }

_APT_UPDATED=0
_apt_update_once() {
    [ "$_APT_UPDATED" -eq 1 ] && return 0
    say "apt-get update (once)"
    apt-get update -qq -o DPkg::Lock::Timeout=300 >/dev/null || die "apt-get update failed"
    _APT_UPDATED=1
}

# ensure_apt PKG...: install the packages that dpkg does not already list as installed.
ensure_apt() {
    local missing=() p
    for p in "$@"; do
        dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q 'install ok installed' || missing+=("$p")
    done
    [ "${#missing[@]}" -eq 0 ] && return 0
    command -v apt-get >/dev/null 2>&1 ||
        die "missing packages (${missing[*]}) and no apt-get here: install them with your package manager"
    is_root || die "missing packages (${missing[*]}): run as root, or: sudo apt-get install ${missing[*]}"
    _apt_update_once
    say "apt-get install ${missing[*]}"
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq -o DPkg::Lock::Timeout=300 --no-install-recommends "${missing[@]}" >/dev/null ||
        die "apt-get install ${missing[*]} failed"
}

# python_exe: the real interpreter behind `python3` (pyenv shims do not work in a read-only chroot).
python_exe() {
    python3 -c 'import sys; print(sys.executable)' 2>/dev/null || die "python3 not found"
}

# ensure_pip MODULE:PACKAGE...: pip-install the packages whose module does not import.
ensure_pip() {
    local py missing=() mp
    py=$(python_exe)
    for mp in "$@"; do
        "$py" -c "import ${mp%%:*}" 2>/dev/null || missing+=("${mp#*:}")
    done
    [ "${#missing[@]}" -eq 0 ] && return 0
    say "pip install ${missing[*]}"
    "$py" -m pip install --quiet --disable-pip-version-check --root-user-action=ignore "${missing[@]}" ||
        die "pip install ${missing[*]} failed; install them yourself (e.g. python3 -m venv ~/.venv-hil && . ~/.venv-hil/bin/activate && pip install ${missing[*]}) and run again with that python3 first in PATH"
}

# busybox_static_ok: /bin/busybox exists and is statically linked (it is the VM's init).
busybox_static_ok() {
    [ -x /bin/busybox ] || return 1
    ! ldd /bin/busybox >/dev/null 2>&1
}

# kernel_af_can: does the running kernel give AF_CAN raw sockets?
kernel_af_can() {
    # The CAN core is loaded (it lists itself in /proc/net/can); otherwise try a socket, which also
    # makes the kernel load can.ko and can-raw.ko on demand where they exist.
    [ -d /proc/net/can ] && return 0
    command -v python3 >/dev/null 2>&1 || return 1
    python3 - <<'EOF' 2>/dev/null
import socket, sys
try:
    socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
except OSError:
    sys.exit(1)
EOF
}

# iface_is_fd_up IFACE: the interface exists, is up, and has the CAN FD MTU (72).
iface_is_fd_up() {
    local d=/sys/class/net/$1
    [ -d "$d" ] || return 1
    [ "$(cat "$d/mtu")" = 72 ] || return 1
    # IFF_UP is bit 0 of flags (a hex number such as 0xc1).
    [ $(($(cat "$d/flags") & 1)) -eq 1 ]
}

# VCAN_CREATED is set to 1 when host_vcan_ready created vcan0 itself (so cleanup removes it).
VCAN_CREATED=0
# host_vcan_ready: vcan0 with CAN FD is usable directly on this host (creating it when root).
host_vcan_ready() {
    kernel_af_can || { is_root && command -v modprobe >/dev/null 2>&1 && modprobe can_raw 2>/dev/null && kernel_af_can; } ||
        return 1
    iface_is_fd_up vcan0 && return 0
    is_root || return 1
    if [ ! -d /sys/class/net/vcan0 ]; then
        command -v modprobe >/dev/null 2>&1 && modprobe vcan 2>/dev/null
        ip link add dev vcan0 type vcan 2>/dev/null || return 1
        VCAN_CREATED=1
    fi
    ip link set vcan0 mtu 72 2>/dev/null && ip link set vcan0 up 2>/dev/null && iface_is_fd_up vcan0
}

# The cache for the extracted guest kernel.
vcan_cache_dir() {
    if [ -n "${VCAN_CACHE:-}" ]; then
        printf '%s\n' "$VCAN_CACHE"
    elif is_root; then
        printf '%s\n' /var/cache/hil-vcan
    else
        printf '%s\n' "${XDG_CACHE_HOME:-$HOME/.cache}/hil-vcan"
    fi
}

# guest_kernel: sets KVER, KERNEL (vmlinuz) and MODROOT (a root with lib/modules/$KVER and modules.dep)
# from Debian's linux-image-amd64: the installed one if there is, otherwise its .deb fetched with
# `apt-get download` and unpacked into the cache (installing a kernel package would pull udev and
# initramfs-tools and rewrite /boot on the host, none of which the VM needs).
guest_kernel() {
    local pkg cache deb tmp
    if dpkg-query -W -f='${Status}' linux-image-amd64 2>/dev/null | grep -q 'install ok installed'; then
        pkg=$(dpkg-query -W -f='${Depends}' linux-image-amd64 | grep -o 'linux-image-[0-9][^ ,]*' | head -n1)
        KVER=${pkg#linux-image-}
        if [ -f "/boot/vmlinuz-$KVER" ] && [ -f "/lib/modules/$KVER/modules.dep" ]; then
            KERNEL=/boot/vmlinuz-$KVER
            MODROOT=/
            return 0
        fi
    fi
    command -v apt-get >/dev/null 2>&1 ||
        die "no apt-get: to boot a VM with vcan, set VCAN_KERNEL=/path/vmlinuz, VCAN_KVER=its modules version and VCAN_MODROOT=a root holding lib/modules/VERSION with modules.dep"
    _apt_cache_has() { apt-cache depends linux-image-amd64 2>/dev/null | grep -o 'linux-image-[0-9][^ ]*' | head -n1; }
    pkg=$(_apt_cache_has)
    if [ -z "$pkg" ]; then
        is_root || die "cannot resolve linux-image-amd64 (apt lists missing); run: sudo apt-get update"
        _apt_update_once
        pkg=$(_apt_cache_has)
    fi
    [ -n "$pkg" ] || die "apt knows no linux-image-amd64: this needs Debian's package lists"
    KVER=${pkg#linux-image-}
    cache=$(vcan_cache_dir)/$pkg
    if [ ! -f "$cache/.complete" ]; then
        ensure_apt kmod
        say "fetching $pkg (guest kernel with vcan.ko) into $cache"
        tmp=$(mktemp -d)
        (cd "$tmp" && apt-get download -qq "$pkg" >/dev/null 2>&1) || {
            [ "$_APT_UPDATED" -eq 0 ] && is_root && _apt_update_once &&
                (cd "$tmp" && apt-get download -qq "$pkg" >/dev/null 2>&1)
        } || {
            rm -rf "$tmp"
            die "apt-get download $pkg failed"
        }
        deb=$(ls "$tmp"/*.deb)
        rm -rf "$cache"
        mkdir -p "$cache"
        dpkg-deb -x "$deb" "$cache" || die "dpkg-deb -x $deb failed"
        rm -rf "$tmp"
        depmod -b "$cache" "$KVER" || die "depmod for $KVER failed"
        touch "$cache/.complete"
    fi
    KERNEL=$cache/boot/vmlinuz-$KVER
    MODROOT=$cache
    [ -f "$KERNEL" ] || die "no kernel image at $KERNEL"
}
