#!/usr/bin/env bash
# The paper's transfer experiment from a trained MT5 sweep: both source models (te-ppo/s<SEED> and ate-ppo/s<SEED> of
# the sweep folder) fine-tuned with TE-PPO on each of the four unseen tasks (python -m experiments.transfer: 10
# epochs, 5 seeds per source, the two sources' seeds as one vmapped call, then its MJX evaluation). The four tasks
# run at once, one process each.
#   usage: scripts/transfer_all.sh --from SWEEP_DIR [--out DIR] [--wheels DIR] [--seed S] [--seconds N] [-- TRANSFER FLAGS]
#   --from SWEEP_DIR  the trained sweep (e.g. results/mt5-paper)
#   --out DIR         where the results go (default runs/transfer): DIR/<task>-from-<algo>/ and one log per task
#   --seed S          the source members' seed (default 0)
#   --seconds N       give up on what has not finished after N seconds (default: no limit)
#   -- FLAGS          further flags of experiments.transfer (e.g. --native-episodes 50)
set -u
NAME=transfer
source "$(dirname "$0")/common.sh"
source_dir=
seed=0
seconds=
extra=()
set -- ${ARGS[@]+"${ARGS[@]}"}
while [ $# -gt 0 ]; do
  case $1 in
    --from) source_dir=$2; shift 2 ;;
    --seed) seed=$2; shift 2 ;;
    --seconds) seconds=$2; shift 2 ;;
    --) shift; extra=("$@"); break ;;
    *) echo "error: unknown argument $1 (see --help)" >&2; exit 2 ;;
  esac
done
[ -n "$source_dir" ] || { echo "error: --from SWEEP_DIR is required (see --help)" >&2; exit 2; }
for algo in te-ppo ate-ppo; do
  [ -d "$source_dir/$algo/s$seed" ] || { echo "error: no source run $source_dir/$algo/s$seed" >&2; exit 2; }
done
export XLA_PYTHON_CLIENT_PREALLOCATE=false  # four processes share the GPU's memory
mkdir -p "$out"
end=$((SECONDS + ${seconds:-1000000000}))
one_task() {
  timeout -k 10 $((end - SECONDS)) python3 -m experiments.transfer --task "$1" --out "$out" --overwrite \
    --from "$source_dir/te-ppo/s$seed" --from "$source_dir/ate-ppo/s$seed" ${extra[@]+"${extra[@]}"} > "$out/$1.log" 2>&1
  echo "$1: exit $? after ${SECONDS} s"
}
for task in push-wall coffee-button push-back faucet-open; do one_task $task & done
wait
echo "tables: $out/<task>-from-<algo>/table.md"
