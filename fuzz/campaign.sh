#!/usr/bin/env bash
# A fuzzing campaign (docs/fuzzing.md): every target in turn for SECONDS seconds (default 600), new inputs
# kept under runs/fuzz/corpus/<target>/ (the committed seeds in fuzz/corpus/<target>/ are read, not
# written), crashes under runs/fuzz/artifacts/<target>/, one log per target with libFuzzer's counts.
#   fuzz/campaign.sh [SECONDS] [TARGET...]
# Needs cargo-fuzz (`cargo install cargo-fuzz --locked`); runs on the stable toolchain without a
# sanitizer (`-s none`): Rust's own checks (bounds, overflow with debug assertions on) find the panics.
set -euo pipefail
cd "$(dirname "$0")"
seconds=${1:-600}
shift || true
targets=("$@")
if [ ${#targets[@]} -eq 0 ]; then
  mapfile -t targets < <(cargo fuzz list)
fi
out=../runs/fuzz
cargo fuzz build -s none -O --debug-assertions
for t in "${targets[@]}"; do
  mkdir -p "$out/corpus/$t" "$out/artifacts/$t"
  echo "== $t ($seconds s)"
  cargo fuzz run -s none -O --debug-assertions "$t" "$out/corpus/$t" "corpus/$t" -- \
    -max_total_time="$seconds" -rss_limit_mb=2048 -timeout=10 -print_final_stats=1 \
    -artifact_prefix="$out/artifacts/$t/" > "$out/$t.log" 2>&1 || echo "$t: crashed, see $out/$t.log"
  grep -E "stat::number_of_executed_units|stat::peak_rss_mb" "$out/$t.log" | sed "s/^/$t: /" || true
done
