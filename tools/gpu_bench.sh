#!/usr/bin/env bash
# One device call: experiments.bench --suite all (every Meta-World scene at 8192 envs beside native metaworld on
# 1 and all cores, with the stage profile of each scene's physics step; PointMass / navigation paper presets, 2 algos x 5 seeds vmapped; the Brax PPO peer).
# Output in $OUT/bench.md / bench.json, the rows as they come in $OUT/bench.log.
#   usage (on the GPU machine, .whl carried): [PROFILE=] tools/gpu_bench.sh SECONDS [SUITE]   (PROFILE= : no stage profile)
set -u
source tools/gpu_setup.sh || exit 1
envs=push,drawer-open,drawer-close,window-open,window-close,push-wall,coffee-button,push-back,faucet-open,pointmass,navigation
timeout -s TERM ${1:-300} python3 -m experiments.bench --suite ${2:-all} --envs $envs --batch-sizes 8192 --steps 20 --native-steps 500 \
  --jobs 11 ${PROFILE---profile} --train-envs pointmass,navigation --seeds 5 --train-iterations 5 --out $OUT/bench.md > $OUT/bench.log 2>&1
echo "bench exit $?"
grep -v -i warp $OUT/bench.log | tail -c 6000
