#!/usr/bin/env bash
# One row of docs/results' recipe and budget screens: train READ on a task with the given
# flags, then execute its plans (N = the model's, and N = 0, its retrieval alone) on the
# task's *validation* split. The test split is never touched.
#
#   docs/examples/validation_screen.sh NAME TASK TRAIN_EPISODES [read-cli train flags...]
#
# The datasets are built once under $SCREEN (default targets/screen) with
#   cargo xtask datasets --tasks TASK --train N --validation 50 --test 50 --resolution 64
# (the seeds of the quick profile: train from 0, validation from 2 000 000 000), the model
# goes to $SCREEN/models/TASK/NAME and the reports to $SCREEN/evals/TASK/NAME{,-n0}.json.
# Example (the 1000-demonstration, 4800-step row):
#   docs/examples/validation_screen.sh d1000s4800 PB 1000 --vae-steps 600 --steps 4800 \
#       --batch-size 8 --learning-rate 1e-3 --lr-schedule step --select last
set -euo pipefail
name=$1; task=$2; episodes=$3; shift 3
root=${SCREEN:-targets/screen}
cli=${CARGO_TARGET_DIR:-target}/release/read-cli
cargo build --release -p read-cli --quiet
data=$root/data$episodes
if [ ! -d "$data/$task/train" ]; then
  cargo xtask datasets --tasks "$task" --train "$episodes" --validation 50 --test 50 \
    --resolution 64 --out "$data"
fi
out=$root/models/$task/$name
mkdir -p "$root/models/$task" "$root/evals/$task"
RAYON_NUM_THREADS=1 $cli train --method "${METHOD:-read}" --data "$data/$task/train" \
  --validation "$data/$task/validation" --preset small --out "$out" --quiet "$@"
for steps in default 0; do
  suffix=$([ "$steps" = 0 ] && echo "-n0" || echo "")
  flags=$([ "$steps" = 0 ] && echo "--inference-steps 0" || echo "")
  # shellcheck disable=SC2086
  RAYON_NUM_THREADS=1 $cli eval --model "$out" --data "$data/$task/validation" $flags \
    --json "$root/evals/$task/$name$suffix.json" --quiet
done
