#!/usr/bin/env bash
# One device call: MT5's env step under each way of batching its physics (multitask.physics_batches: plan = the
# windows share a batch, 4 scene steps per env step; scene = the drawers too under drawer-close's plan, 3; task = 5),
# at the GPU preset's rollout width per member (1000 envs) and for 6 fused members (6000): whether the small-batch
# step is launch-bound, and which mode to train with. Rows in $OUT/batches.md / .json, the log in $OUT/batches.log.
#   usage (on the GPU machine, .whl carried): tools/gpu_mt5_batches.sh [SECONDS]
set -u
source tools/gpu_setup.sh || exit 1
timeout -s TERM ${1:-480} python3 -m experiments.bench --suite envs --envs "mt5,mt5@physics_batches=scene,mt5@physics_batches=task" \
  --batch-sizes 1000,6000 --steps 20 --native-steps 0 --jobs 6 --out $OUT/batches.md > $OUT/batches.log 2>&1
echo "bench exit $?"
grep '^| ' $OUT/batches.md
