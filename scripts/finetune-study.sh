#!/usr/bin/env bash
# The fine-tuning figure of docs/finetune.md: for each seed, record a
# 10-episode session with a proficient participant on the base policy, fine-
# tune from it (Experiment D: then 20 episodes without guidance), and print the
# base and fine-tuned levels (mean noise-free episodic reward, same spawns).
#
#   scripts/finetune-study.sh BASE_RUN_DIR [SEEDS...]   (BASE_RUN_DIR from `hugdrl train`)
set -euo pipefail
BASE=${1:?base run directory (checkpoint.bin, policy.hgdl)}
shift
SEEDS=${*:-1 2 3}
BIN=${HUGDRL:-target/release/hugdrl}
OUT=${OUT:-out/finetune-study}
mkdir -p "$(dirname "$OUT")"
for s in $SEEDS; do
    "$BIN" session --policy "$BASE/policy.hgdl" --out "$OUT/s$s/session" --episodes 10 --seed "$s" > "$OUT.s$s.session.txt"
    "$BIN" finetune --checkpoint "$BASE/checkpoint.bin" --session "$OUT/s$s/session" --out "$OUT/s$s" --seed "$s" | tee "$OUT.s$s.txt"
done
grep -h 'base level' "$OUT".s*.txt
