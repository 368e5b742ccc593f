#!/usr/bin/env bash
# The vcan hardware-in-the-loop VM: boots a Debian kernel with the CAN
# modules under QEMU (TCG), runs tests/hil/suite.sh inside with hugdrl's
# static (musl) binaries and can-utils, and copies the results back.
#
#   tests/hil/run-vm.sh RESULTS_DIR [SUITE_ARGS...]
#
# Exit status: the suite's. What it needs is installed by scripts/setup.sh
# (qemu-system-x86, busybox-static, can-utils); the kernel package is
# downloaded once into target/hil/cache (not committed).
set -euo pipefail
cd "$(dirname "$0")/../.."
ROOT=$PWD
RESULTS=${1:?results directory}
shift || true
mkdir -p "$RESULTS"
RESULTS=$(cd "$RESULTS" && pwd)
WORK=$ROOT/target/hil
CACHE=$WORK/cache
mkdir -p "$CACHE"
log() { printf '[hil] %s\n' "$*" >&2; }

# What the VM needs, installed when missing (as scripts/setup.sh does).
need() { # command package
    command -v "$1" >/dev/null && return 0
    log "installing $2"
    if ! DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-upgrade --no-install-recommends "$2" >/dev/null; then
        DEBIAN_FRONTEND=noninteractive apt-get update -qq
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-upgrade --no-install-recommends "$2" >/dev/null
    fi
    command -v "$1" >/dev/null || { log "cannot install $2"; exit 2; }
}
need qemu-system-x86_64 qemu-system-x86
need busybox busybox-static
if ldd "$(command -v busybox)" >/dev/null 2>&1; then
    log "busybox is dynamically linked; installing busybox-static"
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-upgrade busybox-static >/dev/null
fi
for tool in candump canplayer cansend canfdtest cangen; do need "$tool" can-utils; done
rustup target list --installed | grep -qx x86_64-unknown-linux-musl || rustup target add x86_64-unknown-linux-musl

# 1. The kernel and its CAN modules, from Debian's linux-image package.
KDIR=$CACHE/kernel
if [ ! -f "$KDIR/vmlinuz" ] || [ ! -f "$KDIR/can-isotp.ko" ]; then
    pkg=$(apt-cache depends linux-image-amd64 2>/dev/null | awk '/Depends: linux-image-[0-9]/{print $2; exit}')
    if [ -z "$pkg" ]; then
        DEBIAN_FRONTEND=noninteractive apt-get update -qq
        pkg=$(apt-cache depends linux-image-amd64 2>/dev/null | awk '/Depends: linux-image-[0-9]/{print $2; exit}')
    fi
    [ -n "$pkg" ] || { log "cannot resolve linux-image-amd64 (apt-get update?)"; exit 2; }
    log "downloading $pkg"
    (cd "$CACHE" && rm -f ./*.deb && apt-get download "$pkg" >/dev/null 2>&1 || apt-get download "$pkg")
    rm -rf "$KDIR.tmp" && mkdir -p "$KDIR.tmp"
    dpkg-deb -x "$CACHE"/"$pkg"_*.deb "$KDIR.tmp/x"
    cp "$KDIR.tmp"/x/boot/vmlinuz-* "$KDIR.tmp/vmlinuz"
    for m in net/can/can.ko net/can/can-raw.ko net/can/can-isotp.ko drivers/net/can/dev/can-dev.ko drivers/net/can/vcan.ko; do
        f=$(find "$KDIR.tmp/x/lib/modules" -path "*/kernel/$m" -o -path "*/kernel/$m.xz" | head -1)
        [ -n "$f" ] || { log "module $m not in $pkg"; exit 2; }
        case "$f" in *.xz) xz -dc "$f" > "$KDIR.tmp/$(basename "$m")" ;; *) cp "$f" "$KDIR.tmp/" ;; esac
    done
    rm -rf "$KDIR.tmp/x" "$KDIR" && mv "$KDIR.tmp" "$KDIR"
fi

# 2. hugdrl's binaries, static (musl).
log "building the static binaries"
cargo build --quiet --locked --profile hil --target x86_64-unknown-linux-musl \
    -p can-bridge -p hugdrl-tests --bin can-bridge --bin ecu --bin hil-sim
BIN=$ROOT/target/x86_64-unknown-linux-musl/hil

# 3. The initramfs.
IR=$WORK/initramfs
rm -rf "$IR" && mkdir -p "$IR"/{bin,sbin,lib,lib64,usr/bin,proc,sys,dev,tmp,dev/shm,modules,hil,results,etc}
cp "$(command -v busybox)" "$IR/bin/busybox"
cp "$KDIR"/*.ko "$IR/modules/"
for t in can-bridge ecu hil-sim; do strip -o "$IR/usr/bin/$t" "$BIN/$t"; done
for t in candump canplayer cansend canfdtest cangen isotpsend isotprecv; do
    cp "$(command -v $t)" "$IR/usr/bin/"
    for lib in $(ldd "$(command -v $t)" | awk '/=>/{print $3} /ld-linux/{print $1}'); do
        [ -f "$lib" ] || continue
        mkdir -p "$IR$(dirname "$lib")" && cp -L "$lib" "$IR$lib"
    done
done
cp "$ROOT"/tests/hil/suite.sh "$IR/hil/"
printf 'root:x:0:0:root:/root:/bin/sh\n' > "$IR/etc/passwd"
printf 'root:x:0:\n' > "$IR/etc/group"
# Inputs prepared on the host (the reference episode and its steering log).
"$BIN/hil-sim" prepare "$IR/hil/loop" --max-steps 240 >&2
"$BIN/hil-sim" flash-images "$IR/hil/flash" >&2
# The same episode driven by the policy flashed between episodes.
"$BIN/hil-sim" prepare "$IR/hil/swap" --max-steps 240 --policy "$IR/hil/flash/good.hgdl" >&2
case " $* " in *" flash "*) "$BIN/hil-sim" bench-images "$IR/hil/flash" >&2 ;; esac
cp -r "$IR/hil/loop" "$RESULTS/prepared"
cp -r "$IR/hil/swap" "$RESULTS/prepared-swap"
cp "$IR/hil/flash/good.id" "$RESULTS/flash-id"
cp "$IR/hil/flash/third.id" "$RESULTS/flash-third-id"
cat > "$IR/init" <<EOF
#!/bin/busybox sh
/bin/busybox --install -s /bin
export PATH=/usr/bin:/bin:/sbin
mount -t proc proc /proc; mount -t sysfs sys /sys; mount -t devtmpfs dev /dev
mkdir -p /dev/shm; mount -t tmpfs tmpfs /dev/shm; mount -t tmpfs tmpfs /tmp
for m in can can-raw can-isotp can-dev vcan; do insmod /modules/\$m.ko || echo "insmod \$m failed"; done
cd /hil
sh /hil/suite.sh /results $* > /results/suite.log 2>&1
status=\$?
tail -n 60 /results/suite.log
echo "HIL-STATUS: \$status"
# Results back over the second serial port (no block driver needed).
stty -F /dev/ttyS1 raw -echo 2>/dev/null
tar -czf - -C /results . | base64 > /dev/ttyS1
sync
poweroff -f
EOF
chmod +x "$IR/init" "$IR/hil/suite.sh"
(cd "$IR" && find . | busybox cpio -o -H newc 2>/dev/null | gzip -1) > "$WORK/initramfs.cpio.gz"

# 4. Boot.
OUT=$WORK/results.b64
rm -f "$OUT"
log "booting the VM (TCG)"
start=$(date +%s)
timeout 900 qemu-system-x86_64 -accel tcg -cpu max -smp 2 -m 1024 -display none -monitor none -no-reboot \
    -serial stdio -serial file:"$OUT" \
    -kernel "$KDIR/vmlinuz" -initrd "$WORK/initramfs.cpio.gz" \
    -append "console=ttyS0 quiet loglevel=3 panic=-1 rdinit=/init" \
    -nic none > "$WORK/console.log" 2>&1 || true
log "VM ran $(( $(date +%s) - start )) s"
base64 -di "$OUT" 2>/dev/null | tar -xzf - -C "$RESULTS" 2>/dev/null || log "no results came back over ttyS1"
cp "$WORK/console.log" "$RESULTS/console.log"
status=$(sed -n 's/.*HIL-STATUS: \([0-9]*\).*/\1/p' "$WORK/console.log" | tail -1)
if [ -z "$status" ]; then
    log "the VM did not report a status; console:"
    tail -n 40 "$WORK/console.log" >&2
    exit 3
fi
log "suite status $status (results in $RESULTS)"
exit "$status"
