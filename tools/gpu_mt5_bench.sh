#!/usr/bin/env bash
# One device call for issue 7's MT5 figures: the MT5 ATE-PPO GPU preset's train row (5 seeds vmapped, one
# iteration) twice, both with jax's persistent compilation cache in /tmp/cc: the first compiles cold and fills it,
# the second loads from it. compile s of the two rows is the cache's effect.
# Output in $OUT/bench-mt5-r1.md / -r2.md (+ .json), the logs beside them.
#   usage (on the GPU machine, .whl carried): tools/gpu_mt5_bench.sh
set -u
source tools/gpu_setup.sh || exit 1
for n in 1 2; do
  limit=$([ "$n" = 1 ] && echo 330 || echo 200)
  timeout -k 5 $limit python3 -m experiments.bench --suite train --train-envs "" --train-presets mt5/ate-ppo/gpu --seeds 5 \
    --train-iterations 1 --no-peer --compile-cache /tmp/cc --out $OUT/bench-mt5-r$n.md > $OUT/bench-mt5-r$n.log 2>&1
  echo "run $n exit $? cache_mb=$(du -sm /tmp/cc/.jax-cache 2>/dev/null | cut -f1)"
  grep -v -i warp $OUT/bench-mt5-r$n.log | tail -c 1500
done
