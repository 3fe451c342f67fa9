#!/usr/bin/env bash
# One device call for issue 7's MT5 figures: the persistent compilation cache's effect on an MT5 GPU-preset
# training process (three short processes: cache empty, cache filled, --no-compile-cache), then the train suite
# on MT5's paper and GPU presets (2 algos x 5 seeds vmapped; compile s and env-steps/s per preset).
# Output in $OUT/cache.log, $OUT/bench-mt5.md / .json, the rows as they come in $OUT/bench-mt5.log.
#   usage (on the GPU machine, .whl carried): tools/gpu_mt5_bench.sh SECONDS
set -u
source tools/gpu_setup.sh || exit 1
start=$(date +%s)
for run in 1:cache-empty 2:cache-filled 3:no-cache; do
  n=${run%%:*}; flag=""; [ "$n" = 3 ] && flag=--no-compile-cache
  t0=$(date +%s.%N)
  timeout -s TERM 200 python3 -m experiments.train --env mt5 --algo ate-ppo --gpu --total-steps 500000 --out /tmp/cc/r$n $flag > $OUT/train-r$n.log 2>&1
  rc=$?
  echo "${run#*:} rc=$rc wall_s=$(python3 -c "print(round($(date +%s.%N) - $t0, 1))") cache_mb=$(du -sm /tmp/cc/.jax-cache 2>/dev/null | cut -f1)" | tee -a $OUT/cache.log
done
left=$(( ${1:-500} - ($(date +%s) - start) ))
timeout -s TERM $left python3 -m experiments.bench --suite train --train-envs mt5 --train-presets mt5/te-ppo/gpu,mt5/ate-ppo/gpu \
  --seeds 5 --train-iterations 1 --no-peer --out $OUT/bench-mt5.md > $OUT/bench-mt5.log 2>&1
echo "bench exit $?"
grep -v -i warp $OUT/bench-mt5.log | tail -c 4000
