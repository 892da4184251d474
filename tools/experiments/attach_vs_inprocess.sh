#!/usr/bin/env bash
# Does training on a world-server's episodes (`tender rollout --attach`) learn what in-process training
# learns? The tiny square (the distributed learning test's settings), seeds 0-2: in one process, and as a
# learner fed by one rollout worker attached to a world-server of 8 worlds in soft energy; the same budget.
# Metrics into docs/data/attach-tiny/, curves on one set of axes into docs/attach-tiny.png. Run from the
# repository root after `cargo build --release`:
#   tools/experiments/attach_vs_inprocess.sh [STEPS]
set -euo pipefail
steps=${1:-40960}
bin=./target/release/tender
out=runs/attach-tiny
data=docs/data/attach-tiny
tiny=trainer/tests/data/tiny-square.toml
mkdir -p "$out" "$data"
flags=(--scenario "$tiny" --stage 2 --steps "$steps" --envs 8 --time-horizon 32 --buffer-size 1000
       --batch-size 256 --learning-rate 0.001 --no-curiosity --eval-every 4 --eval-seeds 2)
curves=()
for seed in 0 1 2; do
  echo "== in-process seed $seed"
  rm -rf "$out/inprocess-$seed"
  "$bin" train "${flags[@]}" --seed "$seed" --out "$out/inprocess-$seed" | tail -1
  echo "== attached seed $seed"
  rm -rf "$out/attach-$seed"
  cluster="attach-tiny-$$-$seed"
  "$bin" learner --cluster "$cluster" "${flags[@]}" --seed "$seed" --out "$out/attach-$seed" \
    > "$out/attach-$seed.log" 2>&1 &
  learner=$!
  "$bin" world-server --cluster "$cluster-srv" --scenario "$tiny" --worlds 8 --energy soft \
    --episodes 100000000 --seed $((1000 + seed)) --action-timeout 5000 --no-observations \
    > "$out/server-$seed.log" 2>&1 &
  server=$!
  "$bin" rollout --cluster "$cluster" --attach "$cluster-srv" --id 0 | tail -3
  wait "$learner"
  kill "$server" || true
  for run in inprocess attach; do
    mkdir -p "$data/$run-$seed"
    cp "$out/$run-$seed/metrics.csv" "$data/$run-$seed/"
    curves+=("$run-s$seed=$data/$run-$seed")
  done
done
"$bin" curves --out docs/attach-tiny.png "${curves[@]}"
