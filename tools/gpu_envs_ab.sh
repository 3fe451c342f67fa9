#!/usr/bin/env bash
# One device call: the A/Bs of the 2-core CPU's open questions, each beside its baseline scene, at 1024 envs (about
# the MT5 GPU preset's width per physics batch, where a step is bound by latency) and 8192: MJX's solver loop as a
# scan (push, drawer-close), the contact-slot cap off (@max_contacts=0: drawer-close, push-wall, coffee-button) and
# MJX's Cholesky unrolled instead of cuSOLVER (@cholesky=unrolled: push, drawer-close). The post-diet table of all
# nine scenes is tools/gpu_bench.sh's. Rows in $OUT/bench.md / .json, the log (a JSON line per row as it lands) in
# $OUT/bench.log.
# ENVS and BATCHES (comma lists) replace the rows and the batch sizes, e.g. the solver-loop A/B alone at the MT5 GPU
# preset's width for 5 seeds of each algorithm: ENVS=push,push@solver_loop=scan BATCHES=2000.
#   usage (on the GPU machine, .whl carried): [ENVS=...] [BATCHES=...] tools/gpu_envs_ab.sh [SECONDS]
set -u
source tools/gpu_setup.sh || exit 1
timeout -s TERM ${1:-300} python3 -m experiments.bench --suite envs \
  --envs ${ENVS:-push,drawer-close,push-wall,coffee-button,push@solver_loop=scan,drawer-close@solver_loop=scan,drawer-close@max_contacts=0,push-wall@max_contacts=0,coffee-button@max_contacts=0,push@cholesky=unrolled,drawer-close@cholesky=unrolled} \
  --batch-sizes ${BATCHES:-1024,8192} --steps 20 --native-steps 0 --jobs 16 --out $OUT/bench.md > $OUT/bench.log 2>&1
echo "envs exit $?"
grep '^| ' $OUT/bench.md
