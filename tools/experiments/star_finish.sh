#!/usr/bin/env bash
# The end game on star: stage II continued from a stage-II training state for the same budget: (c) as
# before, (log) with the log cover reward, (log-hard) with it and hard energy. Results: docs/learning.md.
# Usage: tools/experiments/star_finish.sh FROM.tck [STEPS] [more tender train flags]
set -euo pipefail
cd "$(dirname "$0")/../.."
from=$1; steps=${2:-1000000}; shift 2 || true
bin=./target/release/tender
mkdir -p runs/finish
variants=${VARIANTS:-c log log-hard}
for variant in $variants; do
  extra=()
  case $variant in
    log) extra=(--set reward.cover_form=log) ;;
    log-hard) extra=(--set reward.cover_form=log --set hard_energy=true) ;;
    goals) extra=(--set "coverage_goals=[0.99, 0.995]") ;;
  esac
  "$bin" train --config tools/experiments/star-finish.toml --stage 3 --steps "$steps" --from "$from" \
    --out "runs/finish/$variant" "$@" "${extra[@]}" > "runs/finish/$variant.log" 2>&1
done
