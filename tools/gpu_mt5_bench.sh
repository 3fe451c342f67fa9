#!/usr/bin/env bash
# One device call for issue 7's MT5 compile figures: the compile of one MT5 GPU-preset training chunk (TE-PPO and
# ATE-PPO, 3 seeds each, as tools/gpu_mt5.sh trains them, by ALGO: ate-ppo by default) in three processes, one after
# another (bench --train-repeats 0: compile only; an MT5 iteration takes minutes, the sweep's metrics.csv times those):
#   r0 cold, every program traced in this process in turn (--trace-processes 0), its own cache /tmp/cc0;
#   r1 cold, the four parts traced in worker processes at once (the default on this host), filling /tmp/cc;
#   r2 from r1's cache: compiled programs and exported traces loaded.
# Output in $OUT/bench-mt5-r{0,1,2}.md (+ .json), the logs beside them. RUN_TIMEOUT (default 200 s) caps each run.
#   usage (on the GPU machine, .whl carried): tools/gpu_mt5_bench.sh [ALGO]
set -u
source tools/gpu_setup.sh || exit 1
for n in 0 1 2; do
  cache=/tmp/cc; processes=; if [ $n = 0 ]; then cache=/tmp/cc0; processes="--trace-processes 0"; fi
  timeout -k 5 ${RUN_TIMEOUT:-200} python3 -m experiments.bench --suite train --train-envs "" --train-presets mt5/${1:-ate-ppo}/gpu --seeds 3 \
    --train-iterations 2 --train-repeats 0 --no-peer --compile-cache $cache $processes --out $OUT/bench-mt5-r$n.md > $OUT/bench-mt5-r$n.log 2>&1
  echo "run $n exit $? cache_mb=$(du -sm $cache/.jax-cache 2>/dev/null | cut -f1)"
  grep -h '^| mt5' $OUT/bench-mt5-r$n.md 2>/dev/null
  grep -h '"compiled_s"' $OUT/bench-mt5-r$n.log | cut -c1-700
done
