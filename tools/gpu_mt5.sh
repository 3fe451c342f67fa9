#!/usr/bin/env bash
# One device call of the MT5 training (issue 6): TE-PPO and ATE-PPO GPU presets (sweep --protocol gpu), SEEDS seeds
# each, fused into one program (--fuse-algos: one compile, the two algorithms' members on one vmapped axis), for about
# MINUTES (compile included; the sweep stops at the first 2-iteration chunk boundary after that, with checkpoints).
# It resumes runs/mt5-gpu where that holds a sweep (a warm machine), else the checkpoints committed in
# results/gpu/mt5-gpu-runs.tgz, else starts afresh. The sweep folder comes back as $OUT/mt5-gpu-runs.tgz: copy it over
# results/gpu/mt5-gpu-runs.tgz and commit it, so the next call, on any machine, goes on from there.
# The persistent compilation cache (runs/.jax-cache, with the programs' exported traces in exported/) travels too: it comes back as $OUT/jax-cache.tgz.NN (15 MB
# parts, when it packs under 34 MB: with the 24 MB of slim wheels and the tree it must fit the 64 MiB a call carries); put them in .gpu-cache/ and carry that folder, and a call on the same card type
# loads the programs instead of tracing and compiling them (about 2 min of each call otherwise). Carrying both .whl and .gpu-cache
# fits the 64 MiB only with the slimmed metaworld wheel (tools/slim_metaworld_wheel.py).
# FRESH=1 ignores the warm folder and the committed checkpoints and starts afresh (the committed checkpoints' 2 iterations predate the contact diet).
# ENV_OPTIONS (KEY=VALUE[,KEY=VALUE]) sets the env's options of a fresh sweep, e.g. solver_loop=scan; a resumed sweep
# keeps those it was started with.
#   usage (on the GPU machine, .whl and .gpu-cache carried): [FRESH=1] [ENV_OPTIONS=...] tools/gpu_mt5.sh MINUTES [SEEDS]
set -u
minutes=${1:-5}
seeds=${2:-3}
source tools/gpu_setup.sh || exit 1
saved=results/gpu/mt5-gpu-runs.tgz
if [ "${FRESH:-0}" = 1 ]; then rm -rf runs/mt5-gpu; saved=; fi
if [ ! -f runs/mt5-gpu/sweep.json ] && [ -f "$saved" ]; then tar xzf "$saved"; fi
if ls .gpu-cache/jax-cache.tgz.* > /dev/null 2>&1 && [ ! -d runs/.jax-cache ]; then
  mkdir -p runs && cat .gpu-cache/jax-cache.tgz.* | tar xzf - -C runs && echo "compile cache carried in: $(du -sh runs/.jax-cache | cut -f1)"
fi
hard=$(python3 -c "print(int($minutes * 60 + 240))")  # a chunk started just before the limit still finishes
if [ -f runs/mt5-gpu/sweep.json ]; then
  timeout -k 10 -s TERM $hard python3 -m experiments.sweep --resume runs/mt5-gpu --fuse-algos --max-minutes $minutes > $OUT/train.log 2>&1
else
  timeout -k 10 -s TERM $hard python3 -m experiments.sweep --env mt5 --protocol gpu --algos te-ppo,ate-ppo --seeds $seeds --fuse-algos ${ENV_OPTIONS:+--env-option $ENV_OPTIONS} \
    --no-analysis --set log_every=2 --checkpoint-every 2 --max-minutes $minutes --out runs/mt5-gpu > $OUT/train.log 2>&1
fi
echo "sweep exit $?"
tar czf $OUT/mt5-gpu-runs.tgz --exclude=.jax-cache runs/mt5-gpu
if [ -d runs/.jax-cache ]; then
  tar czf /tmp/jax-cache.tgz -C runs .jax-cache
  size=$(stat -c %s /tmp/jax-cache.tgz)
  echo "compile cache: $(du -sh runs/.jax-cache | cut -f1), $((size / 1000000)) MB packed"
  if [ $size -lt 34000000 ]; then split -b 15m -d /tmp/jax-cache.tgz $OUT/jax-cache.tgz.; else echo "compile cache too large to return"; fi
fi
grep -v -i warp $OUT/train.log | tail -c 2000
