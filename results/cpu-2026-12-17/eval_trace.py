import functools, json, time, sys
from envs.xla_flags import set_mjx_cpu_flags
set_mjx_cpu_flags()
import jax, jax.numpy as jnp
from ate_jax.config import preset
from ate_jax.sweep import _stack
from ate_jax.train import make_trainer
from ate_jax.evaluate import evaluation_rollout
from envs import registry
from envs.wrappers import compose
env = registry.make("mt5")
config = preset("mt5/ate-ppo").replace(env="mt5", batch_size=env.tasks.n_tasks * env.max_episode_steps, opt_epochs=1)
trainer = make_trainer(config, env)
params = _stack([trainer.init(jax.random.PRNGKey(0)).params] * 2)
key = jax.random.split(jax.random.PRNGKey(1), 2)
parts = compose(env, config.eval_episodes).parts
for mode in sys.argv[1:]:
    secs = {}
    for part in parts:
        if mode == "vmap":
            f = jax.jit(jax.vmap(functools.partial(evaluation_rollout, trainer.networks, part), in_axes=(0, 0, None)))
        else:
            f = jax.jit(functools.partial(evaluation_rollout, trainer.networks, part, members=True))
        t0 = time.perf_counter(); f.lower(params, key, jnp.asarray(True)); secs[part.label] = round(time.perf_counter() - t0, 2)
    print(json.dumps({"mode": mode, "eval_episodes": config.eval_episodes, "lower_s": secs, "total_s": round(sum(secs.values()), 2)}), flush=True)
