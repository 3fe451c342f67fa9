"""A sweep's members spread over several devices (4 CPU devices forced) give the unsharded numbers."""
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

SCRIPT = r"""
import json, sys
import jax, numpy as np
from ate_jax.sweep import place_members
from experiments import sweep
from experiments.analyze import load_run

assert jax.device_count() == 4, jax.devices()
placed = place_members(np.zeros((4, 3)), 4)
assert len(placed.sharding.device_set) == 4  # one member per device
assert not hasattr(place_members(np.zeros((3, 3)), 3), "sharding")  # 3 does not divide over 4: left alone

out = sys.argv[1]
args = ["--env", "pointmass", "--algos", "ate-ppo", "--seeds", "4", "--no-analysis", "--no-compile-cache",
        "--set", "batch_size=800", "--set", "n_epochs=2", "--set", "log_every=1", "--set", "opt_epochs=1", "--set", "eval_episodes=1"]
assert sweep.main(args + ["--out", out + "/sharded"]) == 0
assert sweep.main(args + ["--out", out + "/single", "--no-shard"]) == 0
gap = 0.0
for s in ("s0", "s1", "s2", "s3"):
    a = jax.tree.leaves(load_run(__import__("pathlib").Path(out, "sharded", "ate-ppo", s))[1])
    b = jax.tree.leaves(load_run(__import__("pathlib").Path(out, "single", "ate-ppo", s))[1])
    gap = max([gap] + [float(np.abs(np.asarray(x) - np.asarray(y)).max()) for x, y in zip(a, b)])
print(json.dumps({"max_param_gap": gap}))
"""


def test_sharded_sweep_matches_the_unsharded_one(tmp_path):
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "PYTHONPATH": str(ROOT)}
    env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=4").strip()
    done = subprocess.run([sys.executable, "-c", SCRIPT, str(tmp_path)], cwd=ROOT, env=env, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]
    gap = float(done.stdout.strip().splitlines()[-1].split(":")[1].rstrip("}"))
    assert gap < 1e-5, gap  # measured 6e-8: XLA fuses the per-device programs differently, not bitwise
