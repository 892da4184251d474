#!/usr/bin/env bash
# Does distributed training learn what in-process training learns, on a real test case? Star stage I of the
# shipped config (configs/star.toml: one worker, one station), cut to STEPS decisions, seeds 0-2, each trained in one process and with 2 rollout worker processes (on-policy, the
# default), the same budget; metrics into docs/data/distributed-star1/, curves on one set of axes into
# docs/distributed-star1.png. Run from the repository root after `cargo build --release`:
#   tools/experiments/distributed_vs_inprocess_star.sh [STEPS]
# SEEDS="1 2" trains only those seeds (a run cut off part way goes on); the curves take every seed in $data.
set -euo pipefail
steps=${1:-163840}
bin=${TENDER_BIN:-./target/release/tender}
out=runs/distributed-star1
data=docs/data/distributed-star1
mkdir -p "$out" "$data"
flags=(--config configs/star.toml --stage 1 --steps "$steps" --eval-every 2 --eval-seeds 4)
for seed in ${SEEDS:-0 1 2}; do
  for mode in in-process distributed; do
    dir="$out/$mode-s$seed"
    extra=()
    [ "$mode" = distributed ] && extra=(--rollout-workers 2)
    echo "== $mode seed $seed"
    rm -rf "$dir"
    "$bin" train "${flags[@]}" --seed "$seed" --out "$dir" "${extra[@]}" | tail -2
    mkdir -p "$data/$mode-s$seed"
    cp "$dir/stage1/metrics.csv" "$data/$mode-s$seed/"
    if [ -f "$dir/stage1/chunks.json" ]; then cp "$dir/stage1/chunks.json" "$data/$mode-s$seed/"; fi
  done
done
curves=()
for seed in 0 1 2; do
  for mode in in-process distributed; do
    if [ -f "$data/$mode-s$seed/metrics.csv" ]; then curves+=("$mode-s$seed=$data/$mode-s$seed"); fi
  done
done
"$bin" curves --out docs/distributed-star1.png "${curves[@]}"
