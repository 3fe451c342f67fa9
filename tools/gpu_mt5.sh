#!/usr/bin/env bash
# One device call of the MT5 training (issue 6): TE-PPO and ATE-PPO GPU presets (sweep --protocol gpu), SEEDS seeds
# each, fused into one program (--fuse-algos: one compile, the two algorithms' members on one vmapped axis), for about
# MINUTES (compile included; the sweep stops at the first 2-iteration chunk boundary after that, with checkpoints).
# It resumes runs/mt5-gpu where that holds a sweep (a warm machine), else the checkpoints committed in
# results/gpu/mt5-gpu-runs.tgz, else starts afresh. The sweep folder comes back as $OUT/mt5-gpu-runs.tgz: copy it over
# results/gpu/mt5-gpu-runs.tgz and commit it, so the next call, on any machine, goes on from there.
#   usage (on the GPU machine, .whl carried): tools/gpu_mt5.sh MINUTES [SEEDS]
set -u
minutes=${1:-5}
seeds=${2:-3}
source tools/gpu_setup.sh || exit 1
saved=results/gpu/mt5-gpu-runs.tgz
if [ ! -f runs/mt5-gpu/sweep.json ] && [ -f $saved ]; then tar xzf $saved; fi
hard=$(python3 -c "print(int($minutes * 60 + 240))")  # a chunk started just before the limit still finishes
if [ -f runs/mt5-gpu/sweep.json ]; then
  timeout -k 10 -s TERM $hard python3 -m experiments.sweep --resume runs/mt5-gpu --fuse-algos --max-minutes $minutes > $OUT/train.log 2>&1
else
  timeout -k 10 -s TERM $hard python3 -m experiments.sweep --env mt5 --protocol gpu --algos te-ppo,ate-ppo --seeds $seeds --fuse-algos \
    --no-analysis --set log_every=2 --checkpoint-every 2 --max-minutes $minutes --out runs/mt5-gpu > $OUT/train.log 2>&1
fi
echo "sweep exit $?"
tar czf $OUT/mt5-gpu-runs.tgz --exclude=.jax-cache runs/mt5-gpu
grep -v -i warp $OUT/train.log | tail -c 2000
