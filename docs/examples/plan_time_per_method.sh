#!/usr/bin/env bash
# docs/performance.md's plan time per method: each Table 1 model of one task and training
# seed, as `cargo xtask ablate --methods ...` left it under WORK, plans the first LIMIT
# test episodes one at a time (batch 1) on one thread; one line per method with the median
# and maximum plan time and the mean network calls per plan (read-cli eval's report).
#
#   docs/examples/plan_time_per_method.sh [WORK] [TASK] [LIMIT] [SEED]
#
# Defaults: targets/ablate/standard, PB, 10 episodes, seed 0. Time it on an otherwise idle
# machine: the load average is printed before and after.
set -euo pipefail
work=${1:-targets/ablate/standard}; task=${2:-PB}; limit=${3:-10}; seed=${4:-0}
cli=${CARGO_TARGET_DIR:-target}/release/read-cli
cargo build --release -p read-cli --quiet
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
uptime
printf '%-14s %10s %10s %14s\n' method median_ms max_ms calls_per_plan
for method in read read-o read-l deterministic ddpm vpsde r2-diff vpsde-cg vinn dmo-ebm; do
  model=$work/models/$task/seed$seed/$method
  if [ ! -d "$model" ]; then
    echo "$method: no model at $model" >&2
    continue
  fi
  RAYON_NUM_THREADS=1 "$cli" eval --model "$model" --data "$work/data/$task/test" \
    --limit "$limit" --batch-size 1 --json "$out/$method.json" --quiet \
    > /dev/null 2> "$out/$method.err" || { cat "$out/$method.err" >&2; exit 1; }
  python3 - "$method" "$out/$method.json" <<'EOF'
import json, sys

def find(node, key):
    """The first value under `key` anywhere in the report."""
    if isinstance(node, dict):
        if key in node:
            return node[key]
        node = list(node.values())
    if isinstance(node, list):
        for child in node:
            found = find(child, key)
            if found is not None:
                return found
    return None

report = json.load(open(sys.argv[2]))
time, calls = find(report, "plan_time_ms"), find(report, "network_calls")
print(f"{sys.argv[1]:<14} {time['median']:>10.1f} {time['max']:>10.1f} {calls['mean']:>14.1f}")
EOF
done
uptime
