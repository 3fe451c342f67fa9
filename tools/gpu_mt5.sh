#!/usr/bin/env bash
# One device call: MT5 TE-PPO and ATE-PPO, GPU presets (sweep --protocol gpu), SEEDS seeds each, two
# processes sharing the GPU, for MINUTES; checkpoints every 2 iterations; the sweep folders come back
# in $OUT/runs.tgz. Where runs/mt5-gpu-<algo> already holds a sweep (a warm machine, or runs/ unpacked here and
# carried), it resumes that sweep instead.
#   usage (on the GPU machine, .whl carried): tools/gpu_mt5.sh MINUTES [SEEDS]
set -u
minutes=${1:-6}
seeds=${2:-3}
source tools/gpu_setup.sh || exit 1
export XLA_PYTHON_CLIENT_MEM_FRACTION=0.45
hard=$(python3 -c "print(int($minutes * 60 + 40))")
for a in te-ppo ate-ppo; do
  if [ -f runs/mt5-gpu-$a/sweep.json ]; then  # a warm machine, or runs/ carried back: continue
    timeout -s TERM $hard python3 -m experiments.sweep --resume runs/mt5-gpu-$a --max-minutes $minutes > $OUT/train-$a.log 2>&1 &
  else
    timeout -s TERM $hard python3 -m experiments.sweep --env mt5 --protocol gpu --algos $a --seeds $seeds --no-analysis \
      --set log_every=2 --checkpoint-every 2 --max-minutes $minutes --out runs/mt5-gpu-$a > $OUT/train-$a.log 2>&1 &
  fi
done
wait
tar czf $OUT/runs.tgz --exclude=.jax-cache runs
ls -la $OUT
for a in te-ppo ate-ppo; do tail -c 1500 $OUT/train-$a.log; done
