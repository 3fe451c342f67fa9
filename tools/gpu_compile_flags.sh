#!/usr/bin/env bash
# One device call: what XLA GPU flags do to an MJX scene's compile time and throughput. ENV (default drawer-close,
# the slowest scene; a comma list of bench env names, e.g. push,push@solver_loop=scan, compiles them at once, one
# process each) is compiled at each of BATCHES (default 8192) under each XLA_FLAGS set below that SETS
# picks (e.g. 0,4,5; all by default); rows in $OUT/flags-<i>.md / .json, the summary in $OUT/flags.log. A flag this
# jaxlib doesn't know fails its row only. FLAG_TIMEOUT (default 200 s) caps each set's process.
# The small-batch latency A/B (MJX's solver loop x command buffers that capture loops, at the GPU preset's width of
# 5 seeds of each algorithm; about 300 s): tools/gpu_compile_flags.sh push,push@solver_loop=scan,drawer-close,drawer-close@solver_loop=scan 0,5 2000
#   0 XLA's defaults; 1-3 the autotuners off (measured 2026-12-16: compile 50 -> 46 s, throughput -6.5 %);
#   4 no command buffers (CUDA graphs); 5 command buffers that also capture while loops and conditionals, which
#   is where a small batch's MJX step spends its launches (the solver's and frame skip's loops, the rollout's scan);
#   6 LLVM codegen split over 16 threads (the compile is serial by default).
#   usage (on the GPU machine, .whl carried): tools/gpu_compile_flags.sh [ENV] [SETS] [BATCHES]
set -u
source tools/gpu_setup.sh || exit 1
sets=("" "--xla_gpu_autotune_level=0" "--xla_gpu_experimental_enable_fusion_autotuner=false"
  "--xla_gpu_autotune_level=0 --xla_gpu_experimental_enable_fusion_autotuner=false"
  "--xla_gpu_enable_command_buffer=" "--xla_gpu_enable_command_buffer=FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,CUDNN,WHILE,CONDITIONAL"
  "--xla_gpu_enable_llvm_module_compilation_parallelism=true --xla_gpu_force_compilation_parallelism=16")
jobs=$(echo "${1:-drawer-close}" | tr ',' '\n' | wc -l)  # every env of the list compiles at once
for i in "${!sets[@]}"; do
  case ",${2:-0,1,2,3,4,5,6}," in *",$i,"*) ;; *) continue ;; esac
  XLA_FLAGS="${sets[$i]}" timeout -k 5 ${FLAG_TIMEOUT:-200} python3 -m experiments.bench --suite envs --envs ${1:-drawer-close} --batch-sizes ${3:-8192} --steps 20 \
    --native-steps 0 --jobs ${jobs:-1} --out $OUT/flags-$i.md > $OUT/flags-$i.log 2>&1
  echo "XLA_FLAGS='${sets[$i]}' exit $?" | tee -a $OUT/flags.log
  grep -h '^| ' $OUT/flags-$i.md 2>/dev/null | tail -n +3 | tee -a $OUT/flags.log
done
