#!/usr/bin/env bash
# Keeps the metrics of the corridor ablation runs (tools/experiments/corridor_ablations.sh) and of the shipped
# corridor run in docs/data/corridor-ablations/<run>/<stage>/metrics.csv, and draws their learning curves on one
# set of axes into docs/corridor-ablation.png. With `--from-data`, redraws from the kept CSVs alone.
set -euo pipefail
cd "$(dirname "$0")/../.."
bin=${TENDER_BIN:-./target/release/tender}
data=docs/data/corridor-ablations
if [[ "${1:-}" != "--from-data" ]]; then
  keep() { mkdir -p "$data/$1/$2" && cp "$3/metrics.csv" "$data/$1/$2/metrics.csv"; }
  keep poca stage1 runs/corridor-unscaled/stage1
  keep poca stage2 runs/corridor-unscaled/stage2
  keep no-curiosity stage1 runs/ablation/no-curiosity/stage1
  keep no-curiosity stage2 runs/ablation/no-curiosity/stage2
  keep no-curriculum full runs/ablation/no-curriculum/full
  keep centralized full runs/ablation/centralized/full
fi
"$bin" curves \
  "MA-POCA+ICM, curriculum=$data/poca/stage1+$data/poca/stage2" \
  "no curiosity=$data/no-curiosity/stage1+$data/no-curiosity/stage2" \
  "no curriculum=$data/no-curriculum/full" \
  "centralized PPO=$data/centralized/full" \
  --out docs/corridor-ablation.png
