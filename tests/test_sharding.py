"""A sweep's members spread over several devices (4 CPU devices forced) give the unsharded numbers."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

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
print("max_param_gap", json.dumps({"sweep": gap}))
"""


@pytest.fixture(scope="module")
def max_param_gaps_on_4_devices(tmp_path_factory) -> dict:
    """Both scripts in one process on 4 forced CPU devices (one process start); the max parameter gap each prints."""
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "PYTHONPATH": str(ROOT)}
    # XLA's CPU collectives abort the process when a device's thread joins an all-reduce 40 s late, which the
    # suite's other worker compiling beside this one on 2 cores once caused: wait as long as the test may run
    flags = " --xla_force_host_platform_device_count=4 --xla_cpu_collective_call_terminate_timeout_seconds=900"
    env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + flags).strip()
    out = tmp_path_factory.mktemp("sharding")
    script = SCRIPT + "\n" + SINGLE_RUN_SCRIPT
    done = subprocess.run(
        [sys.executable, "-c", script, str(out)], cwd=ROOT, env=env, capture_output=True, text=True, timeout=900
    )
    assert done.returncode == 0, done.stderr[-3000:]
    gaps = {}
    for line in done.stdout.splitlines():
        if line.startswith("max_param_gap "):
            gaps.update(json.loads(line.removeprefix("max_param_gap ")))
    return gaps


@pytest.mark.processes
def test_sharded_sweep_matches_the_unsharded_one(max_param_gaps_on_4_devices):
    gap = max_param_gaps_on_4_devices["sweep"]
    assert gap < 1e-5, gap  # XLA fuses the per-device programs differently: close, not bitwise


SINGLE_RUN_SCRIPT = r"""
import json, sys, dataclasses
from pathlib import Path
import jax, numpy as np
from ate_jax import config as cfg, distributed
from ate_jax.rollout import rollout
from ate_jax.train import make_trainer
from experiments import train
from experiments.analyze import load_run
from envs import registry

assert jax.device_count() == 4, jax.devices()
assert distributed.env_sharding(6) is None  # 6 episodes do not divide over 4 devices: one device, as before
c = cfg.preset("pointmass/ate-ppo").replace(batch_size=800, n_epochs=2, opt_epochs=1)
trainer = make_trainer(c, registry.make("pointmass"))
assert trainer.env_sharding is None  # off unless asked (a sweep's trainers keep it off: members are sharded)
sharding = distributed.env_sharding(trainer.env.n_envs)
sharded = dataclasses.replace(trainer, env_sharding=sharding)
state = distributed.place(jax.jit(sharded.init)(jax.random.PRNGKey(0)), distributed.replicated(sharding))
batch = jax.jit(lambda p, k: rollout(sharded.networks, p, sharded.env, k, sharding=sharded.env_sharding))(state.params, jax.random.PRNGKey(1))
leaves = [(jax.tree_util.keystr(k), v) for k, v in jax.tree_util.tree_flatten_with_path(batch)[0]]
spread = {k: len(v.sharding.device_set) for k, v in leaves if not v.sharding.is_fully_replicated}
assert spread == {k: 4 for k, _ in leaves}, spread  # every Batch leaf split over the 4 devices along episodes
new_state, _ = jax.jit(sharded.run, static_argnums=1)(state, 1)
assert all(x.sharding.is_fully_replicated for x in jax.tree.leaves(new_state.params))  # params replicated

out = Path(sys.argv[1]) / "train"  # beside the sweep's folders
args = ["--env", "pointmass", "--algo", "ate-ppo", "--no-compile-cache",
        "--set", "batch_size=800", "--set", "n_epochs=2", "--set", "log_every=1", "--set", "opt_epochs=1", "--set", "eval_episodes=1"]
assert train.main(args + ["--out", str(out / "sharded")]) == 0
assert train.main(args + ["--out", str(out / "single"), "--no-shard"]) == 0
a, b = jax.tree.leaves(load_run(out / "sharded")[1]), jax.tree.leaves(load_run(out / "single")[1])
print("max_param_gap", json.dumps({"single_run": max(float(np.abs(np.asarray(x) - np.asarray(y)).max()) for x, y in zip(a, b))}))
"""


@pytest.mark.processes
def test_sharded_single_run_matches_the_unsharded_one(max_param_gaps_on_4_devices):
    """experiments.train spreads the rollout's episodes over 4 devices (params replicated): same numbers."""
    gap = max_param_gaps_on_4_devices["single_run"]
    print(f"max |sharded - unsharded| parameter difference: {gap:.3g}")
    assert gap < 1e-5, gap
