#!/usr/bin/env bash
# Star stage II (the full team) from the ladder's stage-I policies: the paper's reward with the decision
# period and episode ends (l2) against the kept levers of configs/star.toml (l4). Results: docs/learning.md.
set -euo pipefail
cd "$(dirname "$0")/../.."
steps=${1:-1500000}
bin=./target/release/tender
l2=(--set decision_period=5 --set gamma=0.995 --set action_mapping=clamp3 --set stall_decisions=40
    --set episode_decisions=600 --set reward.time=-0.005 --set reward.energy=0.01 --set reward.energy_form=paper)
mkdir -p runs/s2
"$bin" train --config configs/star.toml --stage 2 --steps "$steps" --from runs/ladder/l2-ends/stage1/best.tck \
  --out runs/s2/l2 "${l2[@]}" > runs/s2/l2.log 2>&1
"$bin" train --config configs/star.toml --stage 2 --steps "$steps" --from runs/ladder/l4-reward/stage1/best.tck \
  --out runs/s2/l4 > runs/s2/l4.log 2>&1
