#!/usr/bin/env bash
# What a SIGKILLed recorder loses: realtime flights whose recorder is killed at a random moment;
# per trial, the time between the last state in the file and the kill (both CLOCK_MONOTONIC).
#
#   scripts/recorder-kill-loss.sh [TRIALS]        default 10
#
# Needs python3 for the stamps. Run it on an idle machine.
set -euo pipefail
cd "$(dirname "$0")/.."
trials=${1:-10}
cargo build --release --locked --quiet
rlilc="${CARGO_TARGET_DIR:-target}/release/rlilc"
out=$(mktemp -d)
printf '[trajectory]\nduration_s = 8.0\n' > "$out/short.toml"
for i in $(seq 1 "$trials"); do
  dir="$out/run-$i"
  "$rlilc" launch --domain killloss_ --no-learner --clock realtime --iterations 1 \
    --scenario "$out/short.toml" --run-dir "$dir" > /dev/null 2> "$out/$i.log" &
  launcher=$!
  until grep -q "flying from iteration 0" "$out/$i.log" 2> /dev/null; do sleep 0.05; done
  sleep "$(python3 -c "import random; print(round(random.uniform(1.0, 5.0), 3))")"
  pid=$(sed -n 's/.*started recorder (pid \([0-9]*\)).*/\1/p' "$out/$i.log")
  killed_ns=$(python3 -c "import time; print(time.monotonic_ns())")
  kill -KILL "$pid"
  wait "$launcher" || true
  "$rlilc" export csv "$dir/run.mcap" --out "$dir/csv" > /dev/null 2>&1
  python3 - "$dir/csv/state.csv" "$killed_ns" "$i" <<'PY'
import csv, sys
rows = list(csv.DictReader(open(sys.argv[1])))
last = max(int(r["published_ns"]) for r in rows)
print(f"trial {sys.argv[3]:>3}: {len(rows):>5} states recorded, lost the last {(int(sys.argv[2]) - last) / 1e6:6.1f} ms")
PY
done
rm -rf "$out"
