#!/usr/bin/env bash
# Loop latency with and without the recorder, alternating runs so drifts in machine load hit
# both alike. Prints the median of each figure over the runs (needs python3 for the summary).
#
#   scripts/recorder-overhead.sh [RUNS] [launch options...]
#   scripts/recorder-overhead.sh 6                                  # lockstep, 10 iterations
#   scripts/recorder-overhead.sh 3 --clock realtime --iterations 1 --scenario rt20.toml
#
# where rt20.toml holds "[trajectory]\nduration_s = 20.0". Run it on an idle machine: the
# figures are only as good as the machine is quiet.
set -euo pipefail
cd "$(dirname "$0")/.."
runs=${1:-6}
shift || true
cargo build --release --locked --quiet
out=$(mktemp -d)
for i in $(seq 1 "$runs"); do
  for mode in with without; do
    extra=()
    [ "$mode" = without ] && extra=(--no-recorder)
    "${CARGO_TARGET_DIR:-target}/release/rlilc" launch --domain overhead_ --run-dir "$out/$mode-$i" \
      --summary-json "$out/$mode-$i.json" "${extra[@]}" "$@" > /dev/null 2> "$out/$mode-$i.log"
  done
done
python3 - "$out" "$runs" <<'PY'
import json, statistics, sys
out, runs = sys.argv[1], int(sys.argv[2])
print(f"{'':16}{'loop [s]':>10}{'p50 [us]':>10}{'p99 [us]':>10}{'p99.9 [us]':>12}{'max [us]':>10}{'misses':>8}")
for mode in ("without", "with"):
    rows = [json.load(open(f"{out}/{mode}-{i}.json")) for i in range(1, runs + 1)]
    med = lambda f: statistics.median(f(r) for r in rows)
    lat = lambda k: med(lambda r: r["latency_ns"][k] / 1e3)
    print(f"{mode + ' recorder':16}{med(lambda r: sum(i['wall_s'] for i in r['iterations'])):>10.3f}"
          f"{lat('p50'):>10.1f}{lat('p99'):>10.1f}{lat('p999'):>12.1f}{lat('max'):>10.0f}"
          f"{med(lambda r: r['deadline_misses'] or 0):>8.0f}")
print(f"(medians of {runs} runs each; summaries and logs in {out})")
PY
# The recordings themselves are large and not needed for the figures.
rm -rf "$out"/*/
