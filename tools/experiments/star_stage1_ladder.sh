#!/usr/bin/env bash
# The lever ladder on star stage I (one worker, one station): the settings before issue 10, then each lever
# added in turn, same seed and budget. Results: docs/learning.md. Usage: tools/experiments/star_stage1_ladder.sh [STEPS]
set -euo pipefail
cd "$(dirname "$0")/../.."
steps=${1:-600000}
bin=./target/release/tender
legacy=(--set decision_period=1 --set gamma=0.99 --set action_mapping=clamp3 --set stall_decisions=0
        --set episode_decisions=0 --set reward.time=-0.005 --set reward.energy=0.01 --set reward.energy_form=paper)
run() {
  local name=$1; shift
  mkdir -p runs/ladder
  "$bin" train --config configs/star.toml --stage 1 --steps "$steps" --out "runs/ladder/$name" "$@" \
    > "runs/ladder/$name.log" 2>&1
}
run l0-legacy "${legacy[@]}"
run l1-period "${legacy[@]}" --set decision_period=5 --set gamma=0.995
run l2-ends "${legacy[@]}" --set decision_period=5 --set gamma=0.995 --set stall_decisions=40 --set episode_decisions=600
run l3-clip "${legacy[@]}" --set decision_period=5 --set gamma=0.995 --set stall_decisions=40 --set episode_decisions=600 --set action_mapping=clip
run l4-reward
