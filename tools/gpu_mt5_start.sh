#!/usr/bin/env bash
# One device call that starts issue 6's MT5 training afresh, choosing MJX's solver loop first: the solver-loop A/B
# (push and drawer-close, while vs scan, at ENVS_PER_SCENE envs: the GPU preset's width per physics batch for SEEDS
# seeds of each algorithm) and then `FRESH=1 tools/gpu_mt5.sh MINUTES SEEDS`, with solver_loop=scan when the scan is
# at least 10 % faster on both scenes. The A/B's rows come back as $OUT/bench.md / .json (and the log bench.log),
# the training's files as gpu_mt5.sh returns them; the choice is the line "solver loop: ..." of the output.
#   usage (on the GPU machine, .whl carried): tools/gpu_mt5_start.sh [MINUTES] [SEEDS]
set -u
minutes=${1:-4.5}
seeds=${2:-5}
envs_per_scene=$((seeds * 2 * 200))  # 200 envs per task per member in the MT5 GPU preset
ENVS=push,push@solver_loop=scan,drawer-close,drawer-close@solver_loop=scan BATCHES=$envs_per_scene bash tools/gpu_envs_ab.sh 200
loop=$(python3 - "$OUT/bench.json" <<'EOF'
import json, sys
try:
    rows = {r["env"]: r["steps_per_s"] for r in json.load(open(sys.argv[1]))["envs"]}
    gains = [rows[f"{scene}@solver_loop=scan"] / rows[scene] for scene in ("push", "drawer-close")]
except (OSError, KeyError, ValueError) as e:
    print("while", f"(no A/B: {e!r})")
    sys.exit()
print("scan" if min(gains) >= 1.1 else "while", "(scan / while: " + ", ".join(f"{g:.2f}x" for g in gains) + ")")
EOF
)
echo "solver loop: $loop"
options=
if [ "${loop%% *}" = scan ]; then options=solver_loop=scan; fi
FRESH=1 ENV_OPTIONS=$options bash tools/gpu_mt5.sh "$minutes" "$seeds"
