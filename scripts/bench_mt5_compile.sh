#!/usr/bin/env bash
# MT5's start: the compile of one MT5 GPU-preset training chunk (ALGO, default ate-ppo; SEEDS seeds, default 3, as
# the MT5 sweep trains them) in three processes, one after another, compile only (bench --train-repeats 0):
#   r0 cold, every program traced in this process in turn (--trace-processes 0), its own cache DIR/cache-r0;
#   r1 cold, the parts traced in worker processes at once (the default on hosts of 8+ cores), filling DIR/cache;
#   r2 from r1's cache: compiled programs and exported traces loaded, under jax's profiler (bench --trace: the host's
#      events by name in its row, the trace in DIR/trace-r2), so the row says where a cached start's seconds go.
# With --carried CACHE (the DIR/cache that r1 wrote, brought from another machine of the same kind) it runs only
#   r3 from a copy of it in DIR/cache-carried, under the profiler as r2 (trace in DIR/trace-r3): the carried start.
# On a GPU with the XLA flags and the grouped programs the MT5 sweep trains with (mt5_gpu_flags in common.sh).
#   usage: scripts/bench_mt5_compile.sh [--out DIR] [--wheels DIR] [--algo ALGO] [--seeds N] [--runs "1 2"] [--programs SPEC] [--carried CACHE]
#   --out DIR   where bench-mt5-r{0,1,2,3}.md (+ .json, .log) and the caches go (default runs/bench-mt5-compile);
#               its cache folders must not exist yet, so that r0 and r1 start cold
#   --runs LIST the runs to make, of 0 1 2 (default all three; "1 2" leaves out the in-turn cold start)
#   --programs SPEC  the chunk's programs instead of the grouped ones (bench --programs, e.g. split: one per physics
#               batch), to compare their start with the grouped programs'
set -u
NAME=bench-mt5-compile
source "$(dirname "$0")/common.sh"
mt5_gpu_flags
algo=ate-ppo
seeds=3
carried=
runs="0 1 2"
set -- ${ARGS[@]+"${ARGS[@]}"}
while [ $# -gt 0 ]; do
  case $1 in
    --algo) algo=$2; shift 2 ;;
    --seeds) seeds=$2; shift 2 ;;
    --carried) carried=$2; shift 2 ;;
    --runs) runs=$2; shift 2 ;;
    --programs) MT5_PROGRAMS=(--programs "$2"); shift 2 ;;
    *) echo "error: unknown argument $1 (see --help)" >&2; exit 2 ;;
  esac
done
case " $runs " in *" 2 "*) case " $runs " in *" 1 "*) ;; *) echo "error: --runs: run 2 loads the cache that run 1 writes: give 1 with it" >&2; exit 2 ;; esac ;; esac
for n in $runs; do case $n in 0|1|2) ;; *) echo "error: --runs $runs: each run is 0, 1 or 2" >&2; exit 2 ;; esac; done
if [ -n "$carried" ]; then
  case $carried in /*) ;; *) carried=$CALLER_DIR/$carried ;; esac
  if [ ! -d "$carried/.jax-cache" ]; then
    echo "error: --carried $carried: no .jax-cache in it (give the cache folder r1 wrote, DIR/cache)" >&2; exit 2
  fi
  runs=3
  mkdir -p "$out" && rm -rf "$out/cache-carried" && cp -r "$carried" "$out/cache-carried" || exit 1
elif [ -e "$out/cache-r0" ] || [ -e "$out/cache" ]; then
  echo "error: $out already holds a cache (cache-r0 or cache): pick a new --out for cold starts" >&2; exit 2
fi
mkdir -p "$out"
for n in $runs; do
  cache=$out/cache; processes=; if [ $n = 0 ]; then cache=$out/cache-r0; processes="--trace-processes 0"; fi
  if [ $n = 3 ]; then cache=$out/cache-carried; fi
  trace=; if [ $n -ge 2 ]; then trace="--trace $out/trace-r$n"; fi
  python3 -m experiments.bench --suite train --train-envs "" --train-presets mt5/$algo/gpu --seeds $seeds \
    --train-iterations 2 --train-repeats 0 --no-peer --compile-cache "$cache" $processes $trace ${MT5_PROGRAMS[@]+"${MT5_PROGRAMS[@]}"} --out "$out/bench-mt5-r$n.md" > "$out/bench-mt5-r$n.log" 2>&1
  echo "run $n exit $? cache_mb=$(du -sm "$cache/.jax-cache" 2>/dev/null | cut -f1)"
  grep -h '^| mt5\|host events' "$out/bench-mt5-r$n.md" 2>/dev/null
  grep -h '"compiled_s"' "$out/bench-mt5-r$n.log" | cut -c1-700
done
