#!/usr/bin/env bash
# One device call: what XLA's GPU autotuners cost in MJX compile time, and whether skipping them costs throughput.
# drawer-close (the slowest scene) at 8192 envs, compiled alone, under each XLA_FLAGS set below; the rows land in
# $OUT/flags-<i>.md / .json and the summary in $OUT/flags.log. A flag this jaxlib doesn't know fails its row only.
#   usage (on the GPU machine, .whl carried): tools/gpu_compile_flags.sh [ENV]
set -u
source tools/gpu_setup.sh || exit 1
sets=("" "--xla_gpu_autotune_level=0" "--xla_gpu_experimental_enable_fusion_autotuner=false" "--xla_gpu_autotune_level=0 --xla_gpu_experimental_enable_fusion_autotuner=false")
for i in "${!sets[@]}"; do
  XLA_FLAGS="${sets[$i]}" timeout -k 5 150 python3 -m experiments.bench --suite envs --envs ${1:-drawer-close} --batch-sizes 8192 --steps 20 \
    --native-steps 0 --out $OUT/flags-$i.md > $OUT/flags-$i.log 2>&1
  echo "XLA_FLAGS='${sets[$i]}' exit $? $(grep -h '^| ' $OUT/flags-$i.md 2>/dev/null | tail -1)" | tee -a $OUT/flags.log
done
