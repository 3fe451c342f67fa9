"""One jitted rollout of whole episodes, episode-major, plus inference windows.

Every iteration resets all n_tasks * episodes_per_task envs and runs
max_episode_steps steps; steps after an episode's end are masked by `valid`
(garage's padded paths). The latent is sampled once per episode.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
from flax import struct

from ate_jax.distributed import constrain
from ate_jax.networks import Networks, Params
from envs.base import BatchPart, concatenate_terms


@struct.dataclass
class Batch:
    """Episodes of one iteration; E = episodes, T = max episode length."""

    obs: jax.Array  # [E, T, O] observation before each action
    actions: jax.Array  # [E, T, A] unclipped sampled actions
    rewards: jax.Array  # [E, T] env reward, 0 where not valid
    valid: jax.Array  # [E, T] float: 1 up to and including the episode's last step
    terminated: jax.Array  # [E, T] bool
    truncated: jax.Array  # [E, T] bool
    success: jax.Array  # [E, T] bool, success flag after each step
    task_id: jax.Array  # [E] int32
    latent: jax.Array  # [E, D] the episode's latent
    latent_noise: jax.Array  # [E, D] eps with latent = mu + std * eps (0 when not sampled)
    env_terms: dict  # `<term>/<task>` -> [E] the env's diagnostics averaged over the episode (BatchPart.terms)


@struct.dataclass
class _StepOut:
    obs: jax.Array
    action: jax.Array
    reward: jax.Array
    terminated: jax.Array
    truncated: jax.Array
    success: jax.Array
    terms: dict


@dataclass(frozen=True)
class _Members:
    """The rollout's view of sweep members: params, keys and the Batch carry a leading axis of
    `count` members, while the env steps all count x E envs as one batch. `count` None: no members axis."""

    count: int | None

    def map(self, f, in_axes=0):
        """`f` per member."""
        return f if self.count is None else jax.vmap(f, in_axes=in_axes)

    def flat(self, tree):
        """[M, E, ..] -> [M * E, ..], the env's view (no -1: MJX has empty leaves)."""
        if self.count is None:
            return tree
        return jax.tree.map(lambda x: x.reshape((x.shape[0] * x.shape[1],) + x.shape[2:]), tree)

    def unflat(self, tree):
        """[M * E, ..] -> [M, E, ..], the policy's view."""
        if self.count is None:
            return tree
        return jax.tree.map(lambda x: x.reshape((self.count, x.shape[0] // self.count) + x.shape[1:]), tree)


def valid_mask(done: jax.Array) -> jax.Array:
    """[.., T] bool done -> [.., T] float, 1 up to and including the first done."""
    done_before = jnp.cumsum(done.astype(jnp.int32), axis=-1) - done.astype(jnp.int32)
    return (done_before == 0).astype(jnp.float32)


def _depending_on(tree, key: jax.Array):
    """`tree` plus a zero computed from `key`: the same numbers, but every leaf now depends on the key.

    Why: under an outer vmap (a sweep's members) the MJX state's constant leaves (time, warm starts, ...)
    enter the step scan unbatched and leave it batched, and the scan's batching rule then batches the
    whole step body a second time. With every leaf batched at entry it batches it once: lowering an MT5
    physics batch's vmapped rollout took 0.73x the time (2-core CPU, four batches, tools/trace_parts.py: 72.9 -> 53.4 s).
    """
    data = jax.random.key_data(key) if jnp.issubdtype(key.dtype, jax.dtypes.prng_key) else key
    zero = data.ravel()[0] * 0

    def add(x):
        if not isinstance(x, jax.Array) or jnp.issubdtype(x.dtype, jax.dtypes.prng_key):
            return x
        return x | zero.astype(bool) if x.dtype == jnp.bool_ else x + zero.astype(x.dtype)

    return jax.tree.map(add, tree)


def rollout(
    networks: Networks,
    params: Params,
    env: BatchPart,
    key: jax.Array,
    sample_latent: bool | jax.Array = True,
    sample_action: bool | jax.Array = True,
    latent_override: jax.Array | None = None,
    sharding=None,
    members: bool = False,
) -> Batch:
    """Runs one episode in each of env.n_envs slots (of a batch, or of one of its `parts`).

    Training samples both; deterministic evaluation uses the encoder mean and
    the policy mean. The two flags may be traced (one compile serves both
    evaluation modes): not sampling is sampling with zero noise.
    `latent_override` [E, D] replaces the latent (analysis). `sharding` (a NamedSharding of the
    episode axis, `ate_jax.distributed.env_sharding`): the env state and the Batch are spread over
    its devices; None leaves the program as on one device.
    `members`: params and key carry a leading axis of M sweep members, and so does the Batch;
    the numbers are those of `jax.vmap` over members, but the env steps all M x E envs as one batch, so
    the MJX step is traced once and never batched over members (a third less tracing for MT5's parts).
    """
    axis = _Members(key.shape[0] if members else None)
    per_member = axis.map
    k_reset, k_latent, k_steps = per_member(lambda k: tuple(jax.random.split(k, 3)))(key)
    state = constrain(_depending_on(axis.flat(per_member(env.reset)(k_reset)), k_reset), sharding)
    embedding = per_member(networks.embed, (0, None))(params.encoder, env.task_ids)
    first, total = env.span

    def normal(k, like: jax.Array) -> jax.Array:
        """Noise drawn for the whole batch, this part's rows kept: a part's rollout is its slice of the whole one."""
        return jax.random.normal(k, (total,) + like.shape[1:], like.dtype)[first : first + like.shape[0]]

    noise = per_member(normal)(k_latent, embedding.mean) * jnp.asarray(sample_latent, embedding.mean.dtype)
    latent = embedding.mean + embedding.std * noise
    if latent_override is not None:
        latent = latent_override

    def step(state, step_key):
        obs = axis.unflat(state.obs)
        dist = per_member(networks.act)(params.policy, obs, latent)
        action = dist.mean + dist.std * per_member(normal)(step_key, dist.mean) * jnp.asarray(
            sample_action, dist.mean.dtype
        )
        next_state = constrain(env.step(state, axis.flat(action)), sharding)
        out = _StepOut(
            obs,
            action,
            *axis.unflat(
                (
                    next_state.reward,
                    next_state.terminated,
                    next_state.truncated,
                    next_state.success,
                    env.terms(next_state),
                )
            ),
        )
        return next_state, out

    keys = per_member(lambda k: jax.random.split(k, env.max_episode_steps))(k_steps)
    _, traj = jax.lax.scan(step, state, jnp.swapaxes(keys, 0, 1) if members else keys)
    traj = jax.tree.map(lambda x: jnp.moveaxis(x, 0, 2 if members else 1), traj)  # [T, (M,) E, ..] -> [(M,) E, T, ..]
    valid = valid_mask(traj.terminated | traj.truncated)
    per_episode = lambda x: (x * valid).sum(axis=-1) / valid.sum(axis=-1)
    batch = Batch(
        obs=traj.obs,
        actions=traj.action,
        rewards=traj.reward * valid,
        valid=valid,
        terminated=traj.terminated & (valid > 0),
        truncated=traj.truncated & (valid > 0),
        success=traj.success & (valid > 0),
        task_id=jnp.broadcast_to(env.task_ids, latent.shape[:-1]),
        latent=latent,
        latent_noise=noise,
        env_terms={name: per_episode(x) for name, x in traj.terms.items()},
    )
    return constrain(batch, sharding)


def concatenate(parts: list[Batch] | tuple[Batch, ...], axis: int = 0) -> Batch:
    """The rollouts of a batch's `parts`, in order, as the rollout of the whole batch (episode axis
    `axis`: 1 under a leading members axis)."""
    terms = concatenate_terms([p.env_terms for p in parts], [p.rewards[..., 0] for p in parts], axis)
    parts = [p.replace(env_terms={}) for p in parts]
    return jax.tree.map(lambda *xs: jnp.concatenate(xs, axis=axis), *parts).replace(env_terms=terms)


def observation_windows(obs: jax.Array, valid: jax.Array, window: int) -> jax.Array:
    """Forward windows w_t = obs[t : t+window], zero past the episode's end.

    obs [T, O], valid [T] -> [T, window * O] (row-major flatten).
    """
    T, O = obs.shape
    padded = jnp.concatenate([obs * valid[:, None], jnp.zeros((window - 1, O), obs.dtype)], axis=0)
    idx = jnp.arange(T)[:, None] + jnp.arange(window)[None, :]
    return padded[idx].reshape(T, window * O)
