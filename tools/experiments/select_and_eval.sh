#!/usr/bin/env bash
# The selection used throughout docs/learning.md: `tender select` (world seeds 2000-2009, apart from the
# test seeds) of a stage's five best-evaluated kept policies and its starting policy, then the pick on the
# test seeds 0-9 against the same planners (`tender eval`, hard energy, deterministic actions).
#   tools/experiments/select_and_eval.sh STAGE_DIR START.tck SCENARIO DATA_DIR
# STAGE_DIR is a stage folder of `tender train --keep-policies` (metrics.csv, policies/); the pick, the
# selection and evaluation CSVs and the stage's metrics go into DATA_DIR.
set -euo pipefail
stage=$1 start=$2 scenario=$3 data=$4
bin=${TENDER:-./target/release/tender}
mkdir -p "$data"
# The five kept policies with the best evaluation coverage (column 10 of metrics.csv, agent steps column 2).
best=$(awk -F, 'NR > 1 && $10 != "" { printf "%s %010d\n", $10, $2 }' "$stage/metrics.csv" \
  | sort -rn | head -5 | while read -r _ steps; do echo "$stage/policies/$steps.tck"; done)
# shellcheck disable=SC2086
"$bin" select --seeds 10 --out "$data/pick.tck" --csv "$data/select-seeds2000-2009.csv" $best "$start"
"$bin" eval --scenarios "$scenario" --planners learned,learned/greedy --checkpoint "$data/pick.tck" \
  --seeds 10 --csv "$data/eval-pick-seeds0-9.csv"
cp "$stage/metrics.csv" "$data/stage-metrics.csv"
