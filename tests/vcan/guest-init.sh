#!/bin/busybox sh
# shellcheck shell=dash
# /init of the throwaway VM (tests/vcan/mkinitramfs.sh puts it in the initramfs).
# Loads the CAN and virtio/9p modules, creates vcan0 with the CAN FD MTU, mounts the host root
# read-only and the output directory read-write over 9p, runs the command in a chroot of the host
# root, writes its exit code to <out>/<ctl>/rc and powers off.
# The kernel passes `hilout=<path>` (the output directory) and `hilctl=<name>` (the directory of the
# control files inside it) from its command line in the environment.
/bin/busybox --install -s /bin
export PATH=/bin
mount -t proc proc /proc
mount -t sysfs sysfs /sys
mount -t devtmpfs devtmpfs /dev
# The initramfs has no /dev/console node (building it needs no root): take the console now.
exec </dev/console >/dev/console 2>&1
# Plain LF on the serial console, so the host sees lines as the command wrote them.
stty -onlcr 2>/dev/null

R=/newroot
out=${hilout:-}
ctl=$out/${hilctl:-.vm}

halt_now() {
    sync
    poweroff -f
}
fail() {
    echo "vcan-vm: error: $*" >&2
    if [ -n "$out" ] && [ -d "$R$ctl" ]; then
        echo "$*" >"$R$ctl/init-error"
    fi
    halt_now
}

while read -r m; do
    insmod "/modules/$m" || fail "insmod $m failed"
done </modules/order

ip link set lo up
# Deep socket receive queues, so observers (candump, python-can) that fall behind under TCG do not
# drop frames: 8 MiB for every socket, up to 512 MiB for those that ask (a CAN FD frame takes about
# 1 KiB of queue; a 20 s session is about 110 000 frames).
echo 8388608 >/proc/sys/net/core/rmem_default
echo 536870912 >/proc/sys/net/core/rmem_max
ip link add dev vcan0 type vcan || fail "ip link add vcan0 failed"
ip link set vcan0 mtu 72 || fail "vcan0: cannot set the CAN FD MTU 72"
ip link set vcan0 up || fail "vcan0: cannot bring it up"

mkdir -p "$R"
# The host root barely changes while the VM runs: cache it in the guest (much faster under TCG).
mount -t 9p -o ro,trans=virtio,version=9p2000.L,msize=262144,cache=loose hostroot "$R" ||
    fail "mount of the host root over 9p failed"
mount -t proc proc "$R/proc"
mount -t sysfs sysfs "$R/sys"
mount -t devtmpfs devtmpfs "$R/dev"
mkdir -p "$R/dev/pts" "$R/dev/shm" 2>/dev/null
mount -t devpts devpts "$R/dev/pts"
mount -t tmpfs tmpfs "$R/dev/shm"
# /tmp and /var/tmp: a private, writable tmpfs in the VM, but with the host's entries bound back
# in (read-only, from the host root): the project checkout may itself live under /tmp (a CI clone),
# and the command must still see it.
private_tmp() {
    local d=$1 keep=/hostkeep$1 e
    mkdir -p "$keep"
    mount -o bind "$R$d" "$keep" || fail "bind of the host's $d failed"
    mount -t tmpfs tmpfs "$R$d"
    for e in "$keep"/* "$keep"/.[!.]*; do
        [ -e "$e" ] || continue
        if [ -d "$e" ]; then mkdir -p "$R$d/${e##*/}"; else : >"$R$d/${e##*/}"; fi
        mount -o bind "$e" "$R$d/${e##*/}" 2>/dev/null || true
    done
}
private_tmp /tmp
private_tmp /var/tmp
mount -t tmpfs tmpfs "$R/run"
[ -n "$out" ] || fail "no hilout= on the kernel command line"
mkdir -p "$R$out" 2>/dev/null
# The output directory: no caching, so what the guest writes is on the host at once.
mount -t 9p -o trans=virtio,version=9p2000.L,msize=262144 hostout "$R$out" ||
    fail "mount of the output directory $out over 9p failed"
[ -f "$R$ctl/cmd.sh" ] || fail "no $ctl/cmd.sh"

read -r up _ </proc/uptime
echo "vcan-vm: vcan0 up (CAN FD, mtu 72), host root mounted, ${up}s after boot" >&2
echo "$up" >"$R$ctl/boot-seconds"

chroot "$R" /bin/bash "$ctl/cmd.sh" </dev/null
rc=$?
echo "$rc" >"$R$ctl/rc"
halt_now
