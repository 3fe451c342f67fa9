#!/usr/bin/env bash
# The benchmark suite in one command: every Meta-World scene at 8192 envs beside native metaworld on one and on all
# cores, with the stage profile of each scene's physics step; the PointMass and navigation paper presets (2
# algorithms x 5 vmapped seeds) and the Brax PPO peer. These are the defaults behind docs/benchmarks.md's H100 tables;
# any experiments.bench flag given after them replaces a default (e.g. --suite envs, --envs LIST, --batch-sizes LIST).
#   usage: scripts/bench.sh [--out DIR] [--wheels DIR] [--no-profile] [BENCH FLAGS]
#   --out DIR        where bench.md, bench.json and bench.log go (default runs/bench)
#   --no-profile     skip the per-stage profile of each scene
#   JOBS=N           compiles at once, one process each (default: the cores, at most 11)
# On a CPU pick small batches, e.g. --batch-sizes 64,256 --steps 10 --jobs 1 (docs/benchmarks.md has the CPU command);
# an A/B of env options is --suite envs --envs push,push@cholesky=lapack --batch-sizes 1024,8192.
set -u
NAME=bench
source "$(dirname "$0")/common.sh"
profile=--profile
flags=()
for a in ${ARGS[@]+"${ARGS[@]}"}; do
  if [ "$a" = --no-profile ]; then profile=; else flags+=("$a"); fi
done
cores=$(nproc 2>/dev/null || echo 1)
jobs=${JOBS:-$(( cores < 11 ? cores : 11 ))}
envs=push,drawer-open,drawer-close,window-open,window-close,push-wall,coffee-button,push-back,faucet-open,pointmass,navigation
mkdir -p "$out"
python3 -m experiments.bench --suite all --envs $envs --batch-sizes 8192 --steps 20 --native-steps 500 --jobs $jobs $profile \
  --train-envs pointmass,navigation --seeds 5 --train-iterations 5 ${flags[@]+"${flags[@]}"} --out "$out/bench.md" 2>&1 | tee "$out/bench.log"
code=${PIPESTATUS[0]}
echo "bench exit $code; tables in $out/bench.md"
exit $code
