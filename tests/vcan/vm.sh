#!/usr/bin/env bash
# tests/vcan/vm.sh [options] [--] CMD [ARG...]
#
# Runs CMD where a real kernel vcan0 with the CAN FD MTU (72) exists, and exits with CMD's exit code:
#  - directly on this host when its kernel has AF_CAN and vcan (as root it creates vcan0 if missing,
#    and deletes it again afterwards);
#  - otherwise inside a throwaway QEMU/TCG VM running Debian's linux-image-amd64 kernel: the host root
#    is mounted read-only over 9p and CMD runs in a chroot of it, in the current directory, with this
#    environment; only the output directory (a second 9p share) is writable, and what CMD writes there
#    is on the host afterwards. /tmp, /run, /var/tmp, /dev/shm are private tmpfs in the VM: files the
#    command needs must not live there on the host (put them in the output directory).
# CMD finds the output directory in $VCAN_OUT and the interface name in $VCAN_IFACE (vcan0);
# $VCAN_WHERE is "host" or "vm".
#
# Options (or the environment variable in brackets):
#   --out DIR       output directory, created if needed [VCAN_OUT]; default: a new temporary directory,
#                   kept and printed at the end
#   --timeout SECS  whole run, boot included [VCAN_TIMEOUT, default 600]; on expiry: exit 124
#   --mode MODE     auto | host | vm [VCAN_MODE, default auto]
#   VCAN_MEM (MiB, default 1024), VCAN_SMP (default 2): the VM's size; VCAN_CPU (default qemu64: the
#   baseline x86-64 that host binaries are built for; TCG runs it faster than "max").
# It installs what it needs with apt-get when missing (qemu-system-x86, busybox-static, kmod) and
# fetches the guest kernel once into /var/cache/hil-vcan (see lib.sh).
set -euo pipefail
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
VCAN_TAG=vcan-vm
# shellcheck source=tests/vcan/lib.sh
. "$here/lib.sh"

out=${VCAN_OUT:-}
timeout_s=${VCAN_TIMEOUT:-600}
mode=${VCAN_MODE:-auto}
mem=${VCAN_MEM:-1024}
smp=${VCAN_SMP:-2}

usage() { sed -n '2,/^set -euo/{/^set/d;s/^# \{0,1\}//;p}' "$0" >&2; }
while [ $# -gt 0 ]; do
    case "$1" in
    --out) out=${2:?--out needs a directory} && shift 2 ;;
    --timeout) timeout_s=${2:?--timeout needs seconds} && shift 2 ;;
    --mode) mode=${2:?--mode needs auto, host or vm} && shift 2 ;;
    -h | --help) usage && exit 0 ;;
    --) shift && break ;;
    -*) usage && die "unknown option $1" ;;
    *) break ;;
    esac
done
[ $# -gt 0 ] || {
    usage
    die "no command given"
}
case "$timeout_s" in '' | *[!0-9]*) die "--timeout must be a number of seconds, not '$timeout_s'" ;; esac
case "$mode" in auto | host | vm) ;; *) die "--mode must be auto, host or vm, not '$mode'" ;; esac

made_out=0
if [ -z "$out" ]; then
    out=$(mktemp -d "${TMPDIR:-/tmp}/vcan-out.XXXXXX")
    made_out=1
fi
mkdir -p "$out" || die "cannot create the output directory $out"
out=$(cd "$out" && pwd -P)

qpid=""
work=""
ctl=""
# shellcheck disable=SC2317 # called by the EXIT trap
cleanup() {
    local rc=$?
    if [ -n "$qpid" ] && kill -0 "$qpid" 2>/dev/null; then
        kill "$qpid" 2>/dev/null || true
        wait "$qpid" 2>/dev/null || true
    fi
    [ -n "$work" ] && rm -rf "$work"
    [ -n "$ctl" ] && rm -rf "$ctl"
    if [ "$VCAN_CREATED" -eq 1 ]; then
        ip link delete vcan0 2>/dev/null || true
    fi
    [ "$made_out" -eq 1 ] && say "output directory: $out"
    exit "$rc"
}
trap cleanup EXIT
trap 'exit 130' INT
trap 'exit 143' TERM

where=vm
if [ "$mode" != vm ] && host_vcan_ready; then
    where=host
elif [ "$mode" = host ]; then
    die "--mode host: this host has no usable vcan0 with CAN FD (no AF_CAN/vcan in its kernel, or vcan0 missing and not root); create it: sudo modprobe vcan && sudo ip link add dev vcan0 type vcan && sudo ip link set vcan0 mtu 72 up"
fi

if [ "$where" = host ]; then
    say "running on this host (its kernel has AF_CAN and vcan0 is up with the CAN FD MTU)"
    set +e
    VCAN_OUT=$out VCAN_IFACE=vcan0 VCAN_WHERE=host timeout --kill-after=10 "$timeout_s" "$@"
    rc=$?
    set -e
    [ "$rc" -eq 124 ] && say "error: the command timed out after ${timeout_s}s"
    exit "$rc"
fi

# --- in a VM ----------------------------------------------------------------------------------------
case "$out" in *[[:space:]]*) die "the output directory path must have no spaces: '$out'" ;; esac
[ "$out" != / ] || die "the output directory cannot be /"
[ "$(uname -m)" = x86_64 ] || die "the vcan VM needs an x86_64 host (it boots Debian's amd64 kernel and runs host binaries)"
command -v qemu-system-x86_64 >/dev/null 2>&1 || ensure_apt qemu-system-x86
busybox_static_ok || ensure_apt busybox-static
command -v modprobe >/dev/null 2>&1 || ensure_apt kmod
if [ -n "${VCAN_KERNEL:-}" ]; then
    KERNEL=$VCAN_KERNEL
    MODROOT=${VCAN_MODROOT:?VCAN_KERNEL needs VCAN_MODROOT (a root with lib/modules/VERSION)}
    KVER=${VCAN_KVER:?VCAN_KERNEL needs VCAN_KVER (the modules version)}
else
    guest_kernel
fi

work=$(mktemp -d "${TMPDIR:-/tmp}/vcan-vm.XXXXXX")
"$here/mkinitramfs.sh" "$MODROOT" "$KVER" "$work/initrd.cpio"

# The command, its directory and its environment, for the chroot.
# The control files (command, exit code) in a directory of this run's own, inside the output share.
ctl=$(mktemp -d "$out/.vm.XXXXXX")
{
    echo '# written by tests/vcan/vm.sh'
    skip='^(BASH.*|BASHOPTS|SHELLOPTS|SHLVL|PWD|OLDPWD|_|EUID|UID|PPID|TERM|COLUMNS|LINES|VCAN_OUT|VCAN_IFACE|VCAN_WHERE)$'
    while read -r name; do
        [[ "$name" =~ $skip ]] && continue
        printf 'export %s=%q\n' "$name" "${!name}"
    done < <(compgen -e)
    printf 'export TERM=dumb VCAN_OUT=%q VCAN_IFACE=vcan0 VCAN_WHERE=vm\n' "$out"
    # The root is read-only in the VM: no bytecode caches.
    echo 'export PYTHONDONTWRITEBYTECODE=1'
    printf 'cd %q || exit 125\n' "$PWD"
    printf 'exec'
    printf ' %q' "$@"
    printf '\n'
} >"$ctl/cmd.sh"

say "booting the VM (kernel $KVER, TCG, ${smp} vCPU, ${mem} MiB; timeout ${timeout_s}s)"
t0=$(date +%s.%N)
set +e
timeout --kill-after=10 "$timeout_s" qemu-system-x86_64 \
    -machine pc,accel=tcg -cpu "${VCAN_CPU:-qemu64}" -smp "$smp" -m "$mem" \
    -nographic -vga none -no-reboot -nic none \
    -fw_cfg name=etc/sercon-port,string=0 \
    -kernel "$KERNEL" -initrd "$work/initrd.cpio" \
    -append "console=ttyS0 quiet loglevel=3 panic=-1 hilout=$out hilctl=${ctl##*/}" \
    -virtfs "local,path=/,mount_tag=hostroot,security_model=none,readonly=on,multidevs=remap" \
    -virtfs "local,path=$out,mount_tag=hostout,security_model=none,multidevs=remap" \
    </dev/null \
    > >(sed -u -e 's/\r$//' -e '/^\[ *[0-9.]*\] reboot: Power down$/d') \
    2> >(grep --line-buffered -v 'externally provided fw_cfg item names' >&2) &
qpid=$!
wait "$qpid"
qrc=$?
qpid=""
set -e
t1=$(date +%s.%N)
wall=$(awk -v a="$t0" -v b="$t1" 'BEGIN{printf "%.1f", b-a}')

if [ "$qrc" -eq 124 ] || [ "$qrc" -eq 137 ]; then
    say "error: the VM timed out after ${timeout_s}s (raise --timeout / VCAN_TIMEOUT?)"
    exit 124
fi
[ "$qrc" -eq 0 ] || die "qemu-system-x86_64 failed (exit $qrc)"
if [ -f "$ctl/init-error" ]; then
    die "the VM could not set up vcan0 or its mounts: $(cat "$ctl/init-error")"
fi
[ -f "$ctl/rc" ] || die "the VM stopped without reporting the command's exit code (kernel panic or crash? see the console output above)"
rc=$(cat "$ctl/rc")
boot=$(cat "$ctl/boot-seconds" 2>/dev/null || echo '?')
say "VM done in ${wall}s (vcan0 ready ${boot}s after boot); command exit code $rc"
printf '%s\n' "$boot" >"$out/vm-boot-seconds"
exit "$rc"
