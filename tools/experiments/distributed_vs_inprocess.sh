#!/usr/bin/env bash
# Does distributed training learn what in-process training learns? The tiny square (the learning test's
# scenario and settings), seeds 0-2, each trained in one process, with 2 rollout worker processes on-policy
# (--max-policy-lag 0, the default) and with chunks up to one update old accepted (--max-policy-lag 1), the
# same budget; metrics into docs/data/distributed-tiny/, curves on one set of axes into
# docs/distributed-tiny.png. Run from the repository root after `cargo build --release`:
#   tools/experiments/distributed_vs_inprocess.sh [STEPS] [MODES...]
set -euo pipefail
steps=${1:-40000}
shift || true
modes=("$@")
[ ${#modes[@]} -eq 0 ] && modes=(in-process distributed distributed-lag1)
bin=./target/release/tender
out=runs/distributed-tiny
data=docs/data/distributed-tiny
mkdir -p "$out" "$data"
flags=(--scenario trainer/tests/data/tiny-square.toml --stage 2 --steps "$steps" --envs 8 --time-horizon 32
       --buffer-size 1000 --batch-size 256 --learning-rate 0.001 --no-curiosity --eval-every 4 --eval-seeds 4)
curves=()
for seed in 0 1 2; do
  for mode in in-process distributed distributed-lag1; do
    dir="$out/$mode-s$seed"
    extra=()
    [ "$mode" = distributed ] && extra=(--rollout-workers 2)
    [ "$mode" = distributed-lag1 ] && extra=(--rollout-workers 2 --max-policy-lag 1)
    curves+=("$mode-s$seed=$data/$mode-s$seed")
    # Runs of the modes not asked for are kept as they are (their data is already in docs/data).
    [[ " ${modes[*]} " == *" $mode "* ]] || continue
    echo "== $mode seed $seed"
    rm -rf "$dir"
    "$bin" train "${flags[@]}" --seed "$seed" --out "$dir" "${extra[@]}" | tail -2
    mkdir -p "$data/$mode-s$seed"
    cp "$dir/metrics.csv" "$data/$mode-s$seed/"
    if [ -f "$dir/chunks.json" ]; then cp "$dir/chunks.json" "$data/$mode-s$seed/"; fi
  done
done
"$bin" curves --out docs/distributed-tiny.png "${curves[@]}"
