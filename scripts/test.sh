#!/usr/bin/env bash
# The one test command: sets up a fresh machine (scripts/setup.sh) and runs
# every check. Every check runs even if an earlier one fails; the exit status
# is non-zero if any failed.
#
#   FUZZ_SECONDS=N   seconds per fuzz target (default 10)
set -uo pipefail
cd "$(dirname "$0")/.."

FUZZ_SECONDS=${FUZZ_SECONDS:-10}
export CARGO_TERM_COLOR=${CARGO_TERM_COLOR:-never}
# A one-shot run gains nothing from incremental caches, and they are a third
# of a test build's disk (a CI machine has run out of it).
export CARGO_INCREMENTAL=${CARGO_INCREMENTAL:-0}

df -h . 2>/dev/null | awk 'NR == 2 { print "disk: " $4 " free at the start" }'
bash scripts/setup.sh || { echo "setup failed"; echo "checks: 0 passed, 1 failed"; exit 1; }
export PYTHON="$PWD/target/py/bin/python"

passed=0
failed=0
failures=()
check() {
    local name=$1
    shift
    local start=$SECONDS
    printf '\n=== %s\n' "$name"
    if "$@"; then
        passed=$((passed + 1))
        printf '=== %s: ok (%ss)\n' "$name" $((SECONDS - start))
    else
        failed=$((failed + 1))
        failures+=("$name")
        printf '=== %s: FAILED (%ss)\n' "$name" $((SECONDS - start))
    fi
}

THUMB=thumbv7em-none-eabihf

panic_proof() {
    cargo build --locked -p panic-proof --profile firmware --target "$THUMB" || return 1
    # The canary adds one reachable panic: the link must fail, naming the symbol.
    local log
    log=$(cargo build --locked -p panic-proof --profile firmware --target "$THUMB" --features canary 2>&1)
    if [ $? -eq 0 ]; then
        echo "panic-proof: the canary build linked, so the proof cannot detect a panic"
        return 1
    fi
    if ! grep -q 'undefined symbol: firmware_core_panic_is_reachable' <<<"$log"; then
        echo "$log" | tail -20
        echo "panic-proof: the canary build failed for another reason"
        return 1
    fi
    echo "panic-proof: firmware-core links panic-free; the canary's panic fails the link as it must"
}

fuzz_smoke() {
    local dir
    # One target directory for both fuzz workspaces: their locks pin the same
    # libfuzzer-sys and build dependencies, so libFuzzer's C++ builds once.
    local target_dir=$PWD/target/fuzz
    for dir in firmware-core/fuzz can-log/fuzz; do
        (
            cd "$dir" || exit 1
            export RUSTC_BOOTSTRAP=1
            cargo fuzz build -O --target-dir "$target_dir" || exit 1
            for target in $(cargo fuzz list); do
                mkdir -p "corpus/$target"
                echo "fuzz $dir $target for ${FUZZ_SECONDS}s"
                local log="artifacts/$target.log"
                mkdir -p artifacts
                if ! cargo fuzz run -O --target-dir "$target_dir" "$target" "corpus/$target" "seeds/$target" -- \
                    -max_total_time="$FUZZ_SECONDS" -rss_limit_mb=2048 >"$log" 2>&1; then
                    tail -40 "$log"
                    echo "fuzz $target FAILED; the crashing input is under $dir/artifacts/$target/"
                    exit 1
                fi
                grep -E '^Done [0-9]+ runs' "$log" || tail -3 "$log"
            done
        ) || return 1
    done
}

check "cargo fmt" cargo fmt --all -- --check
check "clippy (host, all targets)" cargo clippy --locked --workspace --all-targets -- -D warnings
check "clippy (firmware crates on $THUMB)" cargo clippy --locked -p firmware-core -p ecu-image -p panic-proof --target "$THUMB" -- -D warnings
check "clippy (the ECU image's deploy build)" cargo clippy --locked -p ecu-image --features deploy --target "$THUMB" -- -D warnings
check "clippy (the deploy build, inference only)" cargo clippy --locked -p ecu-image --no-default-features --features deploy --target "$THUMB" -- -D warnings
check "tests" cargo test --locked --workspace
check "experiment A as a Slurm job array" bash tests/slurm/run.sh target/debug/hugdrl
check "docs" env RUSTDOCFLAGS="-D warnings" cargo doc --locked --workspace --no-deps
check "firmware-core for $THUMB" cargo build --locked -p firmware-core --target "$THUMB" --release
check "panic-freedom proof" panic_proof
check "fuzz smoke (${FUZZ_SECONDS}s per target)" fuzz_smoke

echo
# What the run left on disk, so that a machine with little of it can be sized.
du -sh target target/fuzz 2>/dev/null | sed 's/^/disk: /'
if [ "$failed" -gt 0 ]; then
    printf 'failed: %s\n' "${failures[@]}"
fi
echo "checks: $passed passed, $failed failed"
[ "$failed" -eq 0 ]
