#!/usr/bin/env bash
# Installs everything hugdrl's checks need on a fresh machine; idempotent.
# Called by scripts/test.sh; safe to run on its own.
set -euo pipefail
cd "$(dirname "$0")/.."

log() { printf '[setup] %s\n' "$*"; }

# Debian packages, one at a time (a broken dependency then names itself),
# never upgrading what the machine has.
apt_updated=0
apt_install() {
    local pkg
    for pkg in "$@"; do
        if dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q 'install ok installed'; then
            continue
        fi
        if [ "$apt_updated" = 0 ]; then
            log "apt-get update"
            DEBIAN_FRONTEND=noninteractive apt-get update -qq
            apt_updated=1
        fi
        log "apt-get install $pkg"
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-upgrade --no-install-recommends "$pkg"
    done
}

# `setup.sh --cmsis-nn`: only the cross compiler `ecu-bench --against
# cmsis-nn` builds ARM's CMSIS-NN with (gcc and newlib's headers), nothing
# else; the test command never asks for it.
if [ "${1:-}" = "--cmsis-nn" ]; then
    apt_install gcc-arm-none-eabi libnewlib-arm-none-eabi
    log "ready (cmsis-nn)"
    exit 0
fi

# Rust: the toolchain pinned by rust-toolchain.toml with its components and
# targets (Cortex-M4F for firmware-core and the ECU images, musl for the HIL VM).
rustup show active-toolchain >/dev/null
rustup component add rustfmt clippy >/dev/null 2>&1 || rustup component add rustfmt clippy
for target in thumbv7em-none-eabihf x86_64-unknown-linux-musl; do
    if ! rustup target list --installed | grep -qx "$target"; then
        log "rustup target add $target"
        rustup target add "$target"
    fi
done

# cargo-fuzz for the bounded fuzz run (it builds with RUSTC_BOOTSTRAP=1 on
# the stable toolchain: the machine has no other).
CARGO_FUZZ_VERSION=0.13.2
if ! cargo fuzz --version 2>/dev/null | grep -q "$CARGO_FUZZ_VERSION"; then
    log "cargo install cargo-fuzz $CARGO_FUZZ_VERSION"
    cargo install --locked --quiet cargo-fuzz --version "$CARGO_FUZZ_VERSION"
fi
if ! command -v c++ >/dev/null; then
    apt_install g++    # libFuzzer is C++
fi

# QEMU for the Cortex-M4 ECU image (mps2-an386 with semihosting).
if ! command -v qemu-system-arm >/dev/null; then
    apt_install qemu-system-arm
fi

# The vcan HIL VM (tests/hil/run-vm.sh): QEMU for x86-64, a static busybox
# for the initramfs, can-utils for interop. The kernel package is fetched by
# run-vm.sh itself into target/hil/cache.
for pkg in qemu-system-x86 busybox-static can-utils; do
    apt_install "$pkg"
done

# A single-node Slurm for the experiments' job-array test (tests/slurm/run.sh).
for pkg in munge slurm-wlm; do
    apt_install "$pkg"
done

# Headless Chromium and its WebDriver for the `hugdrl drive` page test
# (cli/tests/drive.rs).
for pkg in chromium chromium-driver; do
    apt_install "$pkg"
done

# Python with cantools (the DBC check), scipy (the statistics) and python-can
# (the ASC check), in a virtual environment under target/.
if ! command -v python3 >/dev/null; then
    apt_install python3 python3-venv
fi
VENV=target/py
if [ ! -x "$VENV/bin/python" ]; then
    log "python venv $VENV"
    python3 -m venv "$VENV" 2>/dev/null || { apt_install python3-venv; python3 -m venv "$VENV"; }
fi
if ! "$VENV/bin/python" -c 'import cantools' 2>/dev/null; then
    log "pip install cantools"
    "$VENV/bin/python" -m pip install --quiet --disable-pip-version-check 'cantools>=39,<46'
fi
# scipy: the reference the experiments' statistics are checked against.
if ! "$VENV/bin/python" -c 'import scipy' 2>/dev/null; then
    log "pip install scipy"
    "$VENV/bin/python" -m pip install --quiet --disable-pip-version-check 'scipy>=1.11,<2'
fi
# python-can: the reference the ASC and BLF readers and writers are checked
# against, and the writer of the car log the fine-tune test reads.
if ! "$VENV/bin/python" -c 'import can' 2>/dev/null; then
    log "pip install python-can"
    "$VENV/bin/python" -m pip install --quiet --disable-pip-version-check 'python-can>=4.5,<5'
fi
log "ready"
