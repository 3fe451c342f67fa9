#!/usr/bin/env bash
# One device call for issue 7's MT5 compile figures: the compile of one MT5 GPU-preset training chunk (TE-PPO and
# ATE-PPO, 3 seeds each, as tools/gpu_mt5.sh trains them, by ALGO: ate-ppo by default) in two processes that share
# jax's persistent compilation cache in /tmp/cc: the first compiles cold and fills it, the second loads from it
# (bench --train-repeats 0: compile only; an MT5 iteration takes minutes, the sweep's metrics.csv times those).
# Output in $OUT/bench-mt5-r1.md / -r2.md (+ .json), the logs beside them.
#   usage (on the GPU machine, .whl carried): tools/gpu_mt5_bench.sh [ALGO]
set -u
source tools/gpu_setup.sh || exit 1
for n in 1 2; do
  timeout -k 5 400 python3 -m experiments.bench --suite train --train-envs "" --train-presets mt5/${1:-ate-ppo}/gpu --seeds 3 \
    --train-iterations 2 --train-repeats 0 --no-peer --compile-cache /tmp/cc --out $OUT/bench-mt5-r$n.md > $OUT/bench-mt5-r$n.log 2>&1
  echo "run $n exit $? cache_mb=$(du -sm /tmp/cc/.jax-cache 2>/dev/null | cut -f1)"
  grep -h '^| mt5' $OUT/bench-mt5-r$n.md 2>/dev/null
done
