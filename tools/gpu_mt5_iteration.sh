#!/usr/bin/env bash
# One device call: where an MT5 GPU-preset iteration's time goes. The ATE-PPO GPU preset with SEEDS members (default 6,
# as tools/gpu_mt5.sh's fused TE-PPO + ATE-PPO program holds) as split programs (ate_jax.programs): their parallel
# compile, one warm-up iteration, then one timed iteration with each physics batch's rollout and the update waited
# for. Rows in $OUT/bench-mt5.md / .json, the log (with the compile time as soon as it is known) in $OUT/bench-mt5.log.
#   usage (on the GPU machine, .whl carried): tools/gpu_mt5_iteration.sh [SECONDS] [SEEDS]
set -u
source tools/gpu_setup.sh || exit 1
timeout -s TERM ${1:-400} python3 -m experiments.bench --suite train --train-envs "" --train-presets mt5/ate-ppo/gpu --seeds ${2:-6} \
  --train-iterations 1 --train-repeats 1 --no-peer --out $OUT/bench-mt5.md > $OUT/bench-mt5.log 2>&1
echo "bench exit $?"
grep -v -i warp $OUT/bench-mt5.log | grep '^{' | tail -3
grep -h '^| mt5\|^mt5' $OUT/bench-mt5.md 2>/dev/null
