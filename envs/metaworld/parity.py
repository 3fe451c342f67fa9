"""MJX ports held against native metaworld: same variation, same actions, side by side.

For one task and variations 0..n-1 (all variations batched in one vmapped MJX
env, one compile per task):

* reset: max |obs_mjx - obs_native|;
* random actions (uniform in [-1, 1], the same sequence in both): max obs and
  reward error and the fraction of steps whose success flags agree;
* metaworld's scripted expert, each side driven by its own observations over a
  whole episode: the first step with success natively and in MJX, the max obs
  error over the first 100 steps, and whether the expert succeeds at all.

`python -m envs.metaworld.parity --tasks push,drawer-open [--variations 5]` prints
the README table; `tests/test_metaworld_parity.py` (`pytest -m slow`) runs it
for every task.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict, dataclass

import numpy as np

EXPERT_OBS_STEPS = 100  # the obs error is reported over the expert's first steps, before contact-rich drift


@dataclass
class TaskParity:
    task: str
    variations: int
    reset_obs_err: float
    random_steps: int
    random_obs_err: float
    random_reward_err: float
    random_success_agree: float  # fraction of (variation, step) pairs with equal success flags
    expert_steps: int
    native_first_success: list  # per variation: first step with success (None: never)
    mjx_first_success: list
    expert_obs_err: float  # max over variations and the first EXPERT_OBS_STEPS steps

    @property
    def native_successes(self) -> int:
        return sum(s is not None for s in self.native_first_success)

    @property
    def mjx_successes_where_native(self) -> int:
        """Variations where the expert succeeds natively and in MJX."""
        return sum(n is not None and m is not None for n, m in zip(self.native_first_success, self.mjx_first_success))


def _first(flags: np.ndarray) -> int | None:
    hits = np.flatnonzero(flags)
    return int(hits[0]) + 1 if hits.size else None


def measure(
    task_name: str,
    variations: int = 5,
    random_steps: int = 30,
    expert_steps: int = 500,
    seed: int = 0,
    on_step=None,
    options: dict | None = None,
) -> TaskParity:
    """The figures above for one task (a name of envs.metaworld.catalog.TASKS).

    `on_step(phase, state)`, if given, sees the batched MJX state after every step ("random" or "expert");
    `options` are env options of `catalog.make_task` (e.g. {"cholesky": "lapack"})."""
    import jax
    import jax.numpy as jnp
    from metaworld.policies import ENV_POLICY_MAP

    from envs.metaworld import catalog
    from envs.metaworld.native import make_native_env

    env = catalog.make_task(task_name, n_variations=variations, **(options or {}))
    name = env.task.metaworld_name
    reset = jax.jit(jax.vmap(env.reset))
    step = jax.jit(jax.vmap(env.step))
    ids = jnp.arange(variations)
    keys = jax.random.split(jax.random.PRNGKey(seed), variations)

    def natives():
        out = [make_native_env(name, v) for v in range(variations)]
        return out, np.stack([e.reset()[0] for e in out])

    # reset and random actions
    native, native_obs = natives()
    state = reset(keys, ids)
    reset_err = float(np.abs(np.asarray(state.obs) - native_obs).max())
    actions = np.random.default_rng(seed).uniform(-1, 1, (random_steps, variations, 4)).astype(np.float32)
    obs_err = reward_err = 0.0
    agree = []
    for a in actions:
        results = [e.step(a[v]) for v, e in enumerate(native)]
        state = step(state, jnp.asarray(a))
        if on_step:
            on_step("random", state)
        obs_err = max(obs_err, float(np.abs(np.asarray(state.obs) - np.stack([r[0] for r in results])).max()))
        reward_err = max(reward_err, float(np.abs(np.asarray(state.reward) - np.array([r[1] for r in results])).max()))
        agree.extend(np.asarray(state.success) == np.array([bool(r[4]["success"]) for r in results]))

    # the scripted expert, each side on its own observations
    native, native_obs = natives()
    state = reset(keys, ids)
    policy = ENV_POLICY_MAP[name]()
    native_success = np.zeros((expert_steps, variations), bool)
    mjx_success = np.zeros((expert_steps, variations), bool)
    expert_err = 0.0
    for t in range(expert_steps):
        mjx_obs = np.asarray(state.obs, np.float64)
        state = step(state, jnp.asarray(np.stack([policy.get_action(o) for o in mjx_obs]), jnp.float32))
        if on_step:
            on_step("expert", state)
        results = [e.step(policy.get_action(native_obs[v])) for v, e in enumerate(native)]
        native_obs = np.stack([r[0] for r in results])
        native_success[t] = [bool(r[4]["success"]) for r in results]
        mjx_success[t] = np.asarray(state.success)
        if t < EXPERT_OBS_STEPS:
            expert_err = max(expert_err, float(np.abs(np.asarray(state.obs) - native_obs).max()))
    return TaskParity(
        task=task_name,
        variations=variations,
        reset_obs_err=reset_err,
        random_steps=random_steps,
        random_obs_err=obs_err,
        random_reward_err=reward_err,
        random_success_agree=float(np.mean(agree)),
        expert_steps=expert_steps,
        native_first_success=[_first(native_success[:, v]) for v in range(variations)],
        mjx_first_success=[_first(mjx_success[:, v]) for v in range(variations)],
        expert_obs_err=expert_err,
    )


def table(results: list[TaskParity]) -> str:
    """The README's parity table."""
    lines = [
        "| task | reset obs error | obs error, random steps | reward error, random steps | success agreement, random steps "
        "| expert's first success, native / MJX, per variation | expert succeeds in MJX where it does natively "
        f"| max obs error, first {EXPERT_OBS_STEPS} expert steps |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        firsts = ", ".join(
            f"{n if n is not None else '-'}/{m if m is not None else '-'}"
            for n, m in zip(r.native_first_success, r.mjx_first_success)
        )
        lines.append(
            f"| {r.task} | {r.reset_obs_err:.1e} | {r.random_obs_err:.1e} | {r.random_reward_err:.1e} | {r.random_success_agree:.2f} "
            f"| {firsts} | {r.mjx_successes_where_native}/{r.native_successes} | {r.expert_obs_err:.1e} |"
        )
    return "\n".join(lines)


def main(argv=None) -> int:
    from envs.xla_flags import set_mjx_cpu_flags

    set_mjx_cpu_flags()
    from envs.metaworld import catalog

    p = argparse.ArgumentParser(
        prog="python -m envs.metaworld.parity",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--tasks", default=",".join(catalog.TASKS), help="comma-separated task names (default: all nine)")
    p.add_argument("--variations", type=int, default=5, help="variations 0..N-1 per task (default 5)")
    p.add_argument("--random-steps", type=int, default=30)
    p.add_argument("--expert-steps", type=int, default=500)
    p.add_argument("--json", default=None, help="also write the figures here")
    p.add_argument(
        "--env-options",
        default="",
        help="env options for every task, e.g. cholesky=lapack,max_contacts=0 (default: none)",
    )
    args = p.parse_args(argv)
    names = [n for n in args.tasks.split(",") if n]
    for n in names:
        if n not in catalog.TASKS:
            print(f"error: unknown task {n!r}: expected one of {', '.join(catalog.TASKS)}", file=sys.stderr)
            return 2
    from envs.metaworld.sawyer import MAX_PATH_LENGTH

    if (
        not 1 <= args.variations <= catalog.MAX_VARIATIONS
        or not 1 <= args.random_steps <= MAX_PATH_LENGTH
        or not 1 <= args.expert_steps <= MAX_PATH_LENGTH
    ):
        print(
            f"error: --variations must be in 1..{catalog.MAX_VARIATIONS}, steps in 1..{MAX_PATH_LENGTH} (one episode)",
            file=sys.stderr,
        )
        return 2
    from envs import registry

    try:
        options = {n: registry.parse_options(n, args.env_options) for n in names}
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if any("n_variations" in o for o in options.values()):
        print("error: --env-options n_variations: the variations are set by --variations", file=sys.stderr)
        return 2
    results = []
    for n in names:
        results.append(measure(n, args.variations, args.random_steps, args.expert_steps, options=options[n]))
        print(json.dumps(asdict(results[-1])), flush=True)
    print(table(results))
    if args.json:
        with open(args.json, "w") as f:
            json.dump([asdict(r) for r in results], f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
