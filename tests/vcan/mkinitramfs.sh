#!/usr/bin/env bash
# mkinitramfs.sh MODROOT KVER OUT.cpio
# Builds the initramfs of the vcan VM: static busybox, tests/vcan/guest-init.sh as /init, and the
# CAN, vcan and virtio/9p modules of kernel KVER (from MODROOT/lib/modules/KVER) with their
# dependencies, in load order (resolved here with `modprobe --show-depends`, so the guest only insmods).
set -euo pipefail
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
# shellcheck source=tests/vcan/lib.sh
. "$here/lib.sh"

[ $# -eq 3 ] || die "usage: mkinitramfs.sh MODROOT KVER OUT.cpio"
modroot=$1 kver=$2 outfile=$3
[ -f "$modroot/lib/modules/$kver/modules.dep" ] || die "no modules.dep under $modroot/lib/modules/$kver"
command -v modprobe >/dev/null 2>&1 || die "modprobe not found (apt-get install kmod)"
busybox_static_ok ||
    die "/bin/busybox is missing or not static (apt-get install busybox-static)"

work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
mkdir -p "$work"/{bin,dev,proc,sys,newroot,modules}
cp /bin/busybox "$work/bin/busybox"
cp "$here/guest-init.sh" "$work/init"
chmod 755 "$work/init" "$work/bin/busybox"

# Modules the guest needs; builtins print "builtin NAME" and are skipped.
wanted=(virtio_pci 9pnet_virtio 9p can_raw vcan)
: >"$work/modules/order"
declare -A seen=()
for m in "${wanted[@]}"; do
    deps=$(modprobe -d "$modroot" -S "$kver" --show-depends "$m") ||
        die "module $m not found for kernel $kver"
    while read -r kind path _; do
        [ "$kind" = insmod ] || continue
        name=$(basename "$path")
        [ -n "${seen[$name]:-}" ] && continue
        seen[$name]=1
        case "$path" in
        *.ko) cp "$path" "$work/modules/$name" ;;
        *.ko.xz) xz -dc "$path" >"$work/modules/${name%.xz}" && name=${name%.xz} ;;
        *.ko.zst) zstd -qdc "$path" >"$work/modules/${name%.zst}" && name=${name%.zst} ;;
        *.ko.gz) gzip -dc "$path" >"$work/modules/${name%.gz}" && name=${name%.gz} ;;
        *) die "unknown module file $path" ;;
        esac
        echo "$name" >>"$work/modules/order"
    done <<<"$deps"
done

(cd "$work" && find . -print0 | /bin/busybox cpio -o -H newc -0 2>/dev/null) >"$outfile.tmp" ||
    die "cpio of the initramfs failed"
mv "$outfile.tmp" "$outfile"
