#!/usr/bin/env bash
# The paper's ablation study on corridor (docs/learning.md, "Corridor ablations"), each at the shipped run's
# budget (4M agent decisions, seed 0) against `tender train --config configs/corridor.toml`:
#   no-curiosity   the shipped config with the ICM off
#   no-curriculum  the full team from scratch, one 4M stage
#   centralized    centralized PPO (one policy over a map-wide image), from scratch, one 4M stage
# Runs resume where they stopped (each stage folder holds its checkpoint). Pass names to run only some.
set -euo pipefail
cd "$(dirname "$0")/../.."
# A copy of the binary (TENDER_BIN), so that a rebuild during the runs does not change them.
bin=${TENDER_BIN:-./target/release/tender}
runs=${*:-no-curiosity no-curriculum centralized}
mkdir -p runs/ablation
for run in $runs; do
  case "$run" in
    no-curiosity) args=(--config configs/corridor.toml --set use_curiosity=false) ;;
    no-curriculum) args=(--config tools/experiments/corridor-no-curriculum.toml) ;;
    centralized) args=(--config tools/experiments/corridor-no-curriculum.toml --centralized) ;;
    *) echo "unknown ablation run: $run" >&2; exit 2 ;;
  esac
  "$bin" train "${args[@]}" --out "runs/ablation/$run" > "runs/ablation/$run.log" 2>&1
done
