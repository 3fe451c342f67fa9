"""make_train(config, env) -> train(key): TE-PPO / ATE-PPO as one pure function.

One iteration (REFERENCE.md order):
  rollout -> augmented reward -> baseline prediction -> GAE + per-step centring
  -> [ATE: adversary updates of the encoder alone] -> protagonist updates of
  policy + encoder -> inference update -> baseline refit.
Everything after the rollout is `Trainer.update_on_batch`. With
`rollouts_per_iteration` = k > 1 one rollout collects k paper batches at once
(k times the envs: a GPU rollout is latency-bound) and `split_rollout` cuts it
into k slices of the paper's layout, each updated in turn (a lax.scan).
The host runs `Trainer.run(state, n)` (a lax.scan of n iterations) in chunks.
"""

from __future__ import annotations

import collections
import functools
from dataclasses import dataclass
from typing import Any, Callable

import jax
import jax.numpy as jnp
import optax
from flax import struct

from ate_jax import advantages, baselines, exploration, losses
from ate_jax.config import Config, Derived, resolve, validate
from ate_jax.networks import Networks, Params, make_networks
from ate_jax.rollout import Batch, observation_windows, rollout
from envs.base import BatchedEnv, BatchPart, Env
from envs.wrappers import compose

# How many times each jitted body was traced (tests assert one trace per config).
TRACE_COUNT: collections.Counter = collections.Counter()

# Config fields the trainer reads as traced values (TrainState.hyper): a sweep
# vmaps over them in one compile. Every other field shapes the program.
TRACED_FIELDS = (
    "discount",
    "gae_lambda",
    "lr_clip_range",
    "policy_ent_coeff",
    "enc_ent_coeff",
    "inf_ent_coeff",
    "ad_mi_coeff",
    "baseline_reg",
    "pr_lr",
    "ad_lr",
    "inf_lr",
    "vf_lr",
)


@struct.dataclass
class Hyper:
    """The traced hyperparameters of one run ([] float32 each; [M] under a sweep's vmap).

    The learning rates are copied into the Adam states at init
    (optax.inject_hyperparams), which is where the updates read them.
    """

    discount: jax.Array
    gae_lambda: jax.Array
    lr_clip_range: jax.Array
    policy_ent_coeff: jax.Array
    enc_ent_coeff: jax.Array
    inf_ent_coeff: jax.Array
    ad_mi_coeff: jax.Array
    baseline_reg: jax.Array
    pr_lr: jax.Array
    ad_lr: jax.Array
    inf_lr: jax.Array
    vf_lr: jax.Array


def hyper_from_config(config: Config) -> Hyper:
    return Hyper(**{name: jnp.asarray(getattr(config, name), jnp.float32) for name in TRACED_FIELDS})


@struct.dataclass
class TrainState:
    hyper: Hyper
    params: Params
    pr_opt: Any  # Adam over (encoder, policy)
    ad_opt: Any  # Adam over encoder (ATE-PPO adversary)
    inf_opt: Any  # Adam over inference
    baseline: baselines.BaselineState
    key: jax.Array
    iteration: jax.Array  # [] int32 iterations done
    env_steps: jax.Array  # [] int32 env steps simulated (episode slots x length)
    # [K, cells] bool: the arena cells each task's episodes have visited so far (ate_jax.exploration; [K, 1]
    # and never set off planar envs). Absent from checkpoints written before it: restored as none visited.
    visited: jax.Array


@struct.dataclass
class PolicyData:
    """What the policy / encoder updates need, per episode (leading axis E)."""

    obs: jax.Array  # [E, T, O]
    actions: jax.Array  # [E, T, A]
    task_id: jax.Array  # [E]
    latent_noise: jax.Array  # [E, D] the rollout latent's eps (policy_latent=reparameterized)
    advantage: jax.Array  # [E, T] centred
    old_logp: jax.Array  # [E, T] log pi_old(a | s, mu_old(task))
    valid: jax.Array  # [E, T]


@struct.dataclass
class InferenceData:
    windows: jax.Array  # [E, T, W*O]
    latent: jax.Array  # [E, D]
    valid: jax.Array  # [E, T]


@struct.dataclass
class ValueData:
    features: jax.Array  # [E, T, F] critic inputs
    target: jax.Array  # [E, T] augmented discounted returns
    valid: jax.Array  # [E, T]


@struct.dataclass
class AdversaryPhase:
    """What the adversary step hands the protagonist: the params, the adversary's optimizer state, the policy data
    (old log-probs per protagonist_old_policy), and the step's metrics and gradient flag."""

    params: Params
    ad_opt: Any
    data: PolicyData
    metrics: losses.AdversaryMetrics
    grads_finite: jax.Array


@struct.dataclass
class ProtagonistPhase:
    """The protagonist's PPO step (encoder and policy): the params, its optimizer state, metrics, gradient flag."""

    params: Params
    pr_opt: Any
    metrics: losses.ProtagonistMetrics
    grads_finite: jax.Array


@struct.dataclass
class InferencePhase:
    """The inference network's step: the params, its optimizer state, loss, log-likelihood, gradient flag."""

    params: Params
    inf_opt: Any
    loss: jax.Array
    loglik: jax.Array
    grads_finite: jax.Array


@struct.dataclass
class Metrics:
    """Per-iteration figures (stacked over iterations by `run`)."""

    env_steps: jax.Array
    train_return: jax.Array  # [K] mean undiscounted env return per episode, per task
    train_success: jax.Array  # [K] fraction of episodes with success at any step
    augmented_return: jax.Array  # [] mean undiscounted augmented return
    episode_length: jax.Array
    protagonist: losses.ProtagonistMetrics
    adversary: losses.AdversaryMetrics
    inference_loss: jax.Array
    inference_loglik: jax.Array
    kl: jax.Array  # mean KL(pi_old || pi_new) on the batch after the update
    policy_entropy: jax.Array
    action_clipped: jax.Array  # share of sampled action coordinates beyond the env's clip (Env.action_bound)
    encoder_std: jax.Array  # mean encoder std over tasks and latent dims
    mutual_information: jax.Array  # H(z) - H(z|task) estimate after the update
    baseline_explained_variance: jax.Array
    exploration: dict  # per task [K] on planar envs (ate_jax.exploration): closest_goal_distance, coverage; else {}
    env: dict  # `<term>/<task>` -> [] the env's diagnostics (reward terms, distances), mean over the task's episodes
    finite: dict  # bool per quantity: {"rollout": {reward, obs}, "loss"/"grad": {per update}, "params": {per network}}
    all_finite: jax.Array  # bool: every entry of `finite` and every metric


def minibatch_sgd(
    loss_fn: Callable[[Any, Any, jax.Array], tuple[jax.Array, Any]],
    trainable: Any,
    opt_state: Any,
    optimizer: optax.GradientTransformation,
    data: Any,
    n_epochs: int,
    minibatch_size: int,
    key: jax.Array,
) -> tuple[Any, Any, Any]:
    """`n_epochs` passes over episode minibatches (reshuffled per epoch).

    As garage's BatchDataset: ceil(E / m) minibatches per epoch, the last one
    smaller (here: padded with zero-weight episodes). `loss_fn(trainable,
    minibatch, weight[m])` -> (loss, metrics). Returns the trained params, the
    optimizer state, metrics averaged over the last epoch and whether every
    gradient of every step was finite.
    """
    n = jax.tree.leaves(data)[0].shape[0]
    size = min(minibatch_size, n)
    n_mb = -(-n // size)
    pad = n_mb * size - n

    def epoch(carry, epoch_key):
        perm = jnp.concatenate([jax.random.permutation(epoch_key, n), jnp.zeros(pad, jnp.int32)])
        weight = jnp.concatenate([jnp.ones(n), jnp.zeros(pad)])

        def update(carry, batch_index):
            params, opt = carry
            idx, w = batch_index
            minibatch = jax.tree.map(lambda x: x[idx], data)
            (_, metrics), grads = jax.value_and_grad(loss_fn, has_aux=True)(params, minibatch, w)
            updates, opt = optimizer.update(grads, opt, params)
            return (optax.apply_updates(params, updates), opt), (metrics, _all_finite(grads))

        return jax.lax.scan(update, carry, (perm.reshape(n_mb, size), weight.reshape(n_mb, size)))

    (trainable, opt_state), (metrics, grads_finite) = jax.lax.scan(
        epoch, (trainable, opt_state), jax.random.split(key, n_epochs)
    )
    return trainable, opt_state, jax.tree.map(lambda m: m[-1].mean(axis=0), metrics), jnp.all(grads_finite)


# Keys one update (`Trainer.update_on_batch`) draws: augmented reward, adversary, protagonist,
# inference, refit's augmented reward, critic.
N_UPDATE_KEYS = 6


def split_rollout(batch: Batch, n_tasks: int, n_slices: int) -> Batch:
    """Cuts a task-major rollout into `n_slices` batches of the same layout. [E, ...] -> [S, E/S, ...].

    The rollout holds n_tasks contiguous blocks of E / n_tasks episodes (envs.wrappers.compose);
    slice j takes episodes j*m .. (j+1)*m - 1 of every block (m = E / (n_tasks * S)), so each slice is
    task-major with m episodes of every task: exactly what a rollout of m episodes per task gives.
    """
    n = jax.tree.leaves(batch)[0].shape[0]
    if n % (n_tasks * n_slices):
        raise ValueError(f"{n} episodes do not split into {n_slices} slices of {n_tasks} tasks")
    m = n // (n_tasks * n_slices)

    def cut(x):
        x = x.reshape((n_tasks, n_slices, m) + x.shape[1:])
        return jnp.swapaxes(x, 0, 1).reshape((n_slices, n_tasks * m) + x.shape[3:])

    return jax.tree.map(cut, batch)


def combine_slice_metrics(metrics: "Metrics") -> "Metrics":
    """Metrics stacked over an iteration's slices [S, ...] -> one iteration's.

    Per-update figures are averaged over the slices; flags (`finite`, `all_finite`) must hold in
    every slice; what describes the state after the iteration (env_steps, encoder_std,
    mutual_information) is the last slice's.
    """
    combined = jax.tree.map(lambda x: jnp.all(x, axis=0) if x.dtype == jnp.bool_ else jnp.mean(x, axis=0), metrics)
    last = lambda x: x[-1]
    return combined.replace(
        env_steps=last(metrics.env_steps),
        encoder_std=last(metrics.encoder_std),
        mutual_information=last(metrics.mutual_information),
    )


def _all_finite(tree) -> jax.Array:
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in jax.tree.leaves(tree)]))


@dataclass(frozen=True)
class Trainer:
    config: Config
    derived: Derived
    networks: Networks
    env: BatchedEnv  # one iteration's rollout: n_tasks x (episodes_per_task x rollouts_per_iteration), wrapped
    base_env: Env  # the single, unwrapped env (evaluation composes its own batch)
    # NamedSharding of the rollout's episode axis over several devices (ate_jax.distributed.env_sharding;
    # params stay replicated, XLA all-reduces the gradients); None: one device, no constraint. A sweep's
    # trainers keep None: its vmapped members are sharded instead.
    env_sharding: Any = None

    # ---------------------------------------------------------------- pieces
    @property
    def use_adversary(self) -> bool:
        return self.config.algo == "ate-ppo" and self.config.adversary_steps > 0

    def optimizers(self, hyper: Hyper | None = None) -> dict[str, optax.GradientTransformation]:
        """Adam per network. Updates read the learning rate from the optimizer state, so the
        rates given here matter only at init (`hyper`; the config's when None)."""
        h = hyper_from_config(self.config) if hyper is None else hyper
        adam = optax.inject_hyperparams(optax.adam)
        return dict(
            pr=adam(learning_rate=h.pr_lr),
            ad=adam(learning_rate=h.ad_lr),
            inf=adam(learning_rate=h.inf_lr),
            vf=adam(learning_rate=h.vf_lr),
        )

    def critic(self):
        return baselines.make_critic(self.config.vf_hidden_sizes, self.config.hidden_nonlinearity)

    def init(self, key: jax.Array, hyper: Hyper | None = None) -> TrainState:
        """A fresh train state; `hyper` (default: the config's values) may be traced."""
        hyper = hyper_from_config(self.config) if hyper is None else hyper
        k_params, k_critic, key = jax.random.split(key, 3)
        params = self.networks.init(k_params)
        opt = self.optimizers(hyper)
        n_feat = baselines.n_linear_features(self.networks.obs_size, self.derived.n_tasks, self.networks.latent_size)
        critic_params = self.critic().init(k_critic, jnp.zeros(n_feat))
        return TrainState(
            hyper=hyper,
            params=params,
            pr_opt=opt["pr"].init((params.encoder, params.policy)),
            ad_opt=opt["ad"].init(params.encoder),
            inf_opt=opt["inf"].init(params.inference),
            baseline=baselines.BaselineState(jnp.zeros(n_feat), critic_params, opt["vf"].init(critic_params)),
            key=key,
            iteration=jnp.zeros((), jnp.int32),
            env_steps=jnp.zeros((), jnp.int32),
            visited=jnp.zeros((self.derived.n_tasks, exploration.n_cells(self.base_env)), bool),
        )

    def policy_logp(self, encoder: dict, policy: dict, obs, actions, task_id, latent_noise) -> jax.Array:
        """log pi(a | s, z) for the PPO ratio and the entropy bonus. -> [E, T].

        policy_latent="mean" (reference): z = mu(task), the encoder mean, although
        the actions were taken with a sampled latent. "reparameterized": z = mu +
        std * eps with the rollout's eps, i.e. the latent actually used, still
        differentiable in the encoder.
        """
        emb = self.networks.embed(encoder, task_id)  # [E, D]
        z = emb.mean if self.config.policy_latent == "mean" else emb.mean + emb.std * latent_noise
        latent = jnp.broadcast_to(z[:, None, :], obs.shape[:2] + z.shape[-1:])
        return self.networks.act(policy, obs, latent).log_prob(actions)

    def all_task_embeddings(self, encoder: dict):
        return self.networks.embed(encoder, jnp.arange(self.derived.n_tasks))

    def augmented_rewards(
        self, h: Hyper, params: Params, batch: Batch, windows: jax.Array, key: jax.Array
    ) -> jax.Array:
        """[E, T] stop-gradient augmented reward with a fresh encoder sample per step."""
        embedding = self.networks.embed(params.encoder, batch.task_id)  # [E, D]
        shape = batch.rewards.shape + (self.networks.latent_size,)
        z_step = embedding.mean[:, None] + embedding.std[:, None] * jax.random.normal(key, shape)
        inference_ce = -self.networks.infer(params.inference, windows).log_prob(z_step)
        neg_logp = -self.policy_logp(
            params.encoder, params.policy, batch.obs, batch.actions, batch.task_id, batch.latent_noise
        )
        reward = advantages.augmented_reward(
            batch.rewards, inference_ce, neg_logp, batch.valid, h.inf_ent_coeff, h.policy_ent_coeff
        )
        return jax.lax.stop_gradient(reward)

    def value_features(self, batch: Batch) -> jax.Array:
        onehot = jax.nn.one_hot(batch.task_id, self.derived.n_tasks)
        t = batch.obs.shape[1]
        expand = lambda x: jnp.broadcast_to(x[:, None, :], (x.shape[0], t, x.shape[-1]))
        return baselines.linear_features(batch.obs, expand(onehot), expand(batch.latent))

    def predict_values(self, baseline: baselines.BaselineState, features: jax.Array) -> jax.Array:
        if self.config.baseline == "linear":
            return baselines.predict_linear(baseline.linear, features)
        return self.critic().apply(baseline.critic, features)[..., 0]

    # ---------------------------------------------------------------- losses on minibatches
    def _protagonist_loss(self, h: Hyper, trainable, mb: PolicyData, weight):
        encoder, policy = trainable
        c = self.config
        logp = self.policy_logp(encoder, policy, mb.obs, mb.actions, mb.task_id, mb.latent_noise)
        objective, sm = losses.clipped_surrogate(
            logp, mb.old_logp, mb.advantage, mb.valid * weight[:, None], h.lr_clip_range, c.clamp_log_ratio
        )
        entropy = self.all_task_embeddings(encoder).entropy().mean()
        return losses.protagonist_loss(objective, sm, entropy, h.enc_ent_coeff)

    def _adversary_loss(self, h: Hyper, encoder, mb: PolicyData, weight, policy):
        c = self.config
        logp = self.policy_logp(encoder, policy, mb.obs, mb.actions, mb.task_id, mb.latent_noise)
        objective, sm = losses.adversary_surrogate(
            logp,
            mb.old_logp,
            mb.advantage,
            mb.valid * weight[:, None],
            h.lr_clip_range,
            c.clamp_log_ratio,
            c.adversary_trust_region,
        )
        emb = self.all_task_embeddings(encoder)
        mi = losses.task_latent_mutual_information(emb.mean, emb.log_std)
        return losses.adversary_loss(objective, sm, mi, h.ad_mi_coeff, c.mi_stop_gradient)

    def _inference_loss(self, h: Hyper, inference, mb: InferenceData, weight):
        latent = jnp.broadcast_to(mb.latent[:, None, :], mb.windows.shape[:2] + mb.latent.shape[-1:])
        logp = self.networks.infer(inference, mb.windows).log_prob(latent)
        loss, loglik = losses.inference_loss(logp, mb.valid * weight[:, None], h.discount)
        return loss, (loss, loglik)

    def _value_loss(self, critic, mb: ValueData, weight):
        prediction = self.critic().apply(critic, mb.features)[..., 0]
        return losses.value_loss(prediction, mb.target, mb.valid * weight[:, None])

    # ---------------------------------------------------------------- updates
    def _repeat(self, n: int, update, carry, key):
        """`n` update rounds in a scan; metrics of the last."""
        carry, metrics = jax.lax.scan(lambda c, k: update(c, k), carry, jax.random.split(key, n))
        return carry, jax.tree.map(lambda m: m[-1], metrics)

    def adversary_update(self, h: Hyper, params: Params, ad_opt, data: PolicyData, key):
        c, opt = self.config, self.optimizers()["ad"]
        loss = lambda enc, mb, w: self._adversary_loss(h, enc, mb, w, params.policy)

        def one(carry, k):
            enc, o, m, grads_finite = minibatch_sgd(loss, *carry, opt, data, c.opt_epochs, c.ad_batch_size, k)
            return (enc, o), (m, grads_finite)

        (encoder, ad_opt), metrics = self._repeat(c.adversary_steps, one, (params.encoder, ad_opt), key)
        return params.replace(encoder=encoder), ad_opt, metrics

    def protagonist_update(self, h: Hyper, params: Params, pr_opt, data: PolicyData, key) -> ProtagonistPhase:
        c, opt = self.config, self.optimizers()["pr"]
        loss = functools.partial(self._protagonist_loss, h)

        def one(carry, k):
            trainable, o, m, grads_finite = minibatch_sgd(loss, *carry, opt, data, c.opt_epochs, c.pr_batch_size, k)
            return (trainable, o), (m, grads_finite)

        ((encoder, policy), pr_opt), (metrics, grads_finite) = self._repeat(
            c.protagonist_steps, one, ((params.encoder, params.policy), pr_opt), key
        )
        return ProtagonistPhase(params.replace(encoder=encoder, policy=policy), pr_opt, metrics, grads_finite)

    def inference_update(self, h: Hyper, params: Params, inf_opt, data: InferenceData, key) -> InferencePhase:
        c = self.config
        inference, inf_opt, (loss, loglik), grads_finite = minibatch_sgd(
            functools.partial(self._inference_loss, h),
            params.inference,
            inf_opt,
            self.optimizers()["inf"],
            data,
            c.opt_epochs,
            c.inf_batch_size,
            key,
        )
        return InferencePhase(params.replace(inference=inference), inf_opt, loss, loglik, grads_finite)

    def refit_baseline(
        self, h: Hyper, baseline: baselines.BaselineState, data: ValueData, key
    ) -> baselines.BaselineState:
        c = self.config
        if c.baseline == "linear":
            f = data.features.reshape(-1, data.features.shape[-1])
            coeffs = baselines.fit_linear(f, data.target.reshape(-1), data.valid.reshape(-1), h.baseline_reg)
            return baseline.replace(linear=coeffs)
        critic, opt, _, _ = minibatch_sgd(
            self._value_loss,
            baseline.critic,
            baseline.critic_opt,
            self.optimizers()["vf"],
            data,
            c.opt_epochs,
            c.vf_batch_size,
            key,
        )
        return baseline.replace(critic=critic, critic_opt=opt)

    def _zero_adversary_metrics(self, h: Hyper, data: PolicyData, params: Params) -> losses.AdversaryMetrics:
        """Shape-matching placeholder for TE-PPO, whose adversary never runs."""
        _, m = self._adversary_loss(h, params.encoder, jax.tree.map(lambda x: x[:1], data), jnp.ones(1), params.policy)
        return jax.tree.map(jnp.zeros_like, m)

    # ---------------------------------------------------------------- one iteration
    def iteration_keys(self, state: TrainState) -> tuple[jax.Array, jax.Array, jax.Array]:
        """split(state.key, 2 + 6k) = (next key, rollout key, six per slice [k, 6]); k=1: the split of 8
        of the single-rollout trainer, so k=1 reproduces it bit for bit."""
        n_slices = self.config.rollouts_per_iteration
        keys = jax.random.split(state.key, 2 + N_UPDATE_KEYS * n_slices)
        return keys[0], keys[1], keys[2:].reshape((n_slices, N_UPDATE_KEYS) + keys.shape[1:])

    def collect(self, state: TrainState, part: BatchPart, members: bool = False) -> Batch:
        """The iteration's rollout on `part`, one of `self.env.parts` (its slice of the whole rollout).
        `members`: `state` holds stacked members, and the rollout is `jax.vmap`'s over them,
        with the env stepping all members' envs as one batch (`rollout`'s members)."""
        if not members:
            return rollout(self.networks, state.params, part, self.iteration_keys(state)[1])
        k_roll = jax.vmap(lambda s: self.iteration_keys(s)[1])(state)
        return rollout(self.networks, state.params, part, k_roll, members=True)

    def iteration(
        self, state: TrainState, adversary_on: jax.Array | None = None, batch: Batch | None = None
    ) -> tuple[TrainState, Metrics]:
        """Rollout of rollouts_per_iteration * batch_size env steps, then `update_on_batch` per slice.

        `batch`: this iteration's rollout, collected already (`collect` on every part, concatenated);
        None rolls out here. `adversary_on`: as `update_on_batch`.
        """
        TRACE_COUNT["iteration"] += 1
        n_slices = self.config.rollouts_per_iteration
        key, k_roll, update_keys = self.iteration_keys(state)
        if batch is None:
            batch = rollout(self.networks, state.params, self.env, k_roll, sharding=self.env_sharding)
        if n_slices == 1:  # no scan: the paper's iteration exactly
            new_state, metrics = self.update_on_batch(state, batch, update_keys[0], adversary_on=adversary_on)
        else:
            slices = split_rollout(batch, self.derived.n_tasks, n_slices)
            # every slice's PPO ratio is taken against the rollout's policy (state.params), which acted
            new_state, metrics = jax.lax.scan(
                lambda s, xs: self.update_on_batch(s, *xs, behaviour=state.params, adversary_on=adversary_on),
                state,
                (slices, update_keys),
            )
            train_return, train_success = self.task_returns_and_success(batch)  # over all the rollout's episodes
            explored = exploration.exploration_metrics(
                self.base_env, batch.obs, batch.valid, batch.task_id, self.derived.n_tasks
            )
            metrics = combine_slice_metrics(metrics).replace(
                train_return=train_return, train_success=train_success, exploration=explored
            )
        visited, metrics = self.explored_so_far(state, batch, metrics)
        return new_state.replace(key=key, iteration=state.iteration + 1, visited=visited), metrics

    def explored_so_far(self, state: TrainState, batch: Batch, metrics: Metrics) -> tuple[jax.Array, Metrics]:
        """The cells visited so far once this rollout is added, and the metrics with their coverage."""
        visited = state.visited | exploration.task_cells(self.base_env, batch.obs, batch.valid, self.derived.n_tasks)
        explored = exploration.with_cumulative_coverage(self.base_env, metrics.exploration, visited)
        return visited, metrics.replace(exploration=explored)

    def update_on_batch(
        self,
        state: TrainState,
        batch: Batch,
        keys: jax.Array,
        behaviour: Params | None = None,
        adversary_on: jax.Array | None = None,
    ) -> tuple[TrainState, Metrics]:
        """The paper's update on one batch (batch_size env steps, task-major): augmented reward,
        baseline prediction, GAE, centring, [adversary], protagonist, inference, baseline refit.

        `keys` [6, ...] (N_UPDATE_KEYS). `behaviour`: the params that collected `batch` (default
        state.params, as in the paper), whose log-probs are the PPO ratio's old policy (the
        adversary's, and the protagonist's unless protagonist_old_policy=post-adversary recomputes
        them after this update's adversary step). Updates params, optimizer states and baseline,
        adds the batch's env steps; `state.key` and `state.iteration` are neither read nor changed.
        `adversary_on` ([] bool, traced; only where `use_adversary`): False trains this member as TE-PPO
        (the adversary step runs, its results are discarded), so TE-PPO and ATE-PPO members can share
        one compiled program (`ate_jax.sweep.fuse_groups`).
        """
        TRACE_COUNT["update_on_batch"] += 1
        c, h = self.config, state.hyper
        k_aug, k_adv, k_pro, k_inf, k_refit_aug, k_vf = keys
        behaviour = state.params if behaviour is None else behaviour

        windows = jax.vmap(observation_windows, in_axes=(0, 0, None))(batch.obs, batch.valid, c.inference_window)
        reward = self.augmented_rewards(h, state.params, batch, windows, k_aug)
        features = self.value_features(batch)
        values = self.predict_values(state.baseline, features)
        data = self.policy_data(h, batch, reward, values, behaviour)

        adversary = self.adversary_phase(h, state.params, state.ad_opt, data, batch, k_adv, adversary_on)
        protagonist = self.protagonist_update(h, adversary.params, state.pr_opt, adversary.data, k_pro)
        inference = self.inference_update(
            h, protagonist.params, state.inf_opt, InferenceData(windows, batch.latent, batch.valid), k_inf
        )
        params = inference.params

        # refit on returns recomputed with the updated networks, as the reference
        refit_reward = self.augmented_rewards(h, params, batch, windows, k_refit_aug)
        returns = jax.vmap(advantages.discounted_returns, in_axes=(0, 0, None))(refit_reward, batch.valid, h.discount)
        baseline = self.refit_baseline(h, state.baseline, ValueData(features, returns, batch.valid), k_vf)

        metrics = self._metrics(state, batch, reward, values, returns, adversary, protagonist, inference)
        finite = self.finite_flags(batch, baseline, adversary, protagonist, inference)
        metrics = metrics.replace(
            finite=finite, all_finite=metrics.all_finite & jnp.all(jnp.stack(jax.tree.leaves(finite)))
        )
        new_state = state.replace(
            params=params,
            pr_opt=protagonist.pr_opt,
            ad_opt=adversary.ad_opt,
            inf_opt=inference.inf_opt,
            baseline=baseline,
            env_steps=state.env_steps + batch.valid.size,
        )
        return new_state, metrics

    def policy_data(self, h: Hyper, batch: Batch, reward, values, behaviour: Params) -> PolicyData:
        """GAE advantages, centred per time step, and the behaviour policy's log-probs: what both players' PPO
        surrogates read."""
        adv = jax.vmap(advantages.gae, in_axes=(0, 0, 0, None, None))(
            reward, values, batch.valid, h.discount, h.gae_lambda
        )
        adv = advantages.center_per_timestep(adv, batch.valid)
        old_logp = self.policy_logp(
            behaviour.encoder, behaviour.policy, batch.obs, batch.actions, batch.task_id, batch.latent_noise
        )
        return PolicyData(batch.obs, batch.actions, batch.task_id, batch.latent_noise, adv, old_logp, batch.valid)

    def adversary_phase(
        self, h: Hyper, params: Params, ad_opt, data: PolicyData, batch: Batch, key, adversary_on=None
    ) -> AdversaryPhase:
        """ATE-PPO's adversary step (the encoder alone) and the protagonist's data after it: with
        protagonist_old_policy=post-adversary its old log-probs are the post-adversary policy's. TE-PPO: nothing
        changes. `adversary_on` False (a fused sweep's TE-PPO member) keeps the step's shapes but drops its results."""
        unchanged = AdversaryPhase(
            params, ad_opt, data, self._zero_adversary_metrics(h, data, params), jnp.ones((), bool)
        )
        if not self.use_adversary:
            return unchanged
        new_params, new_ad_opt, (metrics, grads_finite) = self.adversary_update(h, params, ad_opt, data, key)
        if self.config.protagonist_old_policy == "post-adversary":
            old_logp = self.policy_logp(
                new_params.encoder, new_params.policy, batch.obs, batch.actions, batch.task_id, batch.latent_noise
            )
            data = data.replace(old_logp=old_logp)
        ran = AdversaryPhase(new_params, new_ad_opt, data, metrics, grads_finite)
        if adversary_on is None:
            return ran
        return jax.tree.map(lambda a, b: jnp.where(adversary_on, a, b), ran, unchanged)

    def finite_flags(
        self,
        batch: Batch,
        baseline: baselines.BaselineState,
        adversary: AdversaryPhase,
        protagonist: ProtagonistPhase,
        inference: InferencePhase,
    ) -> dict:
        """bool per quantity, logged as finite/<group>/<name>: rollout, losses, gradients, parameters (the final ones)."""
        params = inference.params
        return {
            "rollout": {"reward": _all_finite(batch.rewards), "obs": _all_finite(batch.obs)},
            "loss": {
                "adversary": _all_finite(adversary.metrics.loss),
                "protagonist": _all_finite(protagonist.metrics.loss),
                "inference": _all_finite(inference.loss),
            },
            "grad": {
                "adversary": adversary.grads_finite,
                "protagonist": protagonist.grads_finite,
                "inference": inference.grads_finite,
            },
            "params": {
                "encoder": _all_finite(params.encoder),
                "policy": _all_finite(params.policy),
                "inference": _all_finite(params.inference),
                "baseline": _all_finite(baseline.linear if self.config.baseline == "linear" else baseline.critic),
            },
        }

    def task_returns_and_success(self, batch: Batch) -> tuple[jax.Array, jax.Array]:
        """Per task [n_tasks]: mean episode return and success rate of a task-major batch."""
        per_task = lambda x: x.reshape(self.derived.n_tasks, -1).mean(axis=1)
        return per_task(batch.rewards.sum(axis=1)), per_task(batch.success.any(axis=1).astype(jnp.float32))

    def task_env_terms(self, batch: Batch) -> dict[str, jax.Array]:
        """`<term>/<task>` -> [] each of the batch's env terms averaged over that task's episodes (task-major)."""
        task = {name: k for k, name in enumerate(self.base_env.tasks.names)}
        of_task = lambda key, x: x.reshape(self.derived.n_tasks, -1)[task[key.rpartition("/")[2]]].mean()
        return {key: of_task(key, x) for key, x in batch.env_terms.items()}

    def _metrics(
        self,
        state: TrainState,
        batch: Batch,
        reward: jax.Array,
        values: jax.Array,
        returns: jax.Array,
        adversary: AdversaryPhase,
        protagonist: ProtagonistPhase,
        inference: InferencePhase,
    ) -> Metrics:
        params = inference.params  # after every step of the update
        train_return, train_success = self.task_returns_and_success(batch)
        old_mu = self.networks.embed(state.params.encoder, batch.task_id).mean[:, None]
        new_mu = self.networks.embed(params.encoder, batch.task_id).mean[:, None]
        t = batch.obs.shape[1]
        bcast = lambda mu: jnp.broadcast_to(mu, (mu.shape[0], t, mu.shape[-1]))
        old_pi = self.networks.act(state.params.policy, batch.obs, bcast(old_mu))
        new_pi = self.networks.act(params.policy, batch.obs, bcast(new_mu))
        kl = jnp.sum(
            new_pi.log_std
            - old_pi.log_std
            + (old_pi.std**2 + (old_pi.mean - new_pi.mean) ** 2) / (2 * new_pi.std**2)
            - 0.5,
            axis=-1,
        )
        emb = self.all_task_embeddings(params.encoder)
        m = Metrics(
            env_steps=state.env_steps + batch.valid.size,
            train_return=train_return,
            train_success=train_success,
            augmented_return=reward.sum(axis=1).mean(),
            episode_length=batch.valid.sum(axis=1).mean(),
            protagonist=protagonist.metrics,
            adversary=adversary.metrics,
            inference_loss=inference.loss,
            inference_loglik=inference.loglik,
            kl=losses.masked_mean(kl, batch.valid),
            policy_entropy=losses.masked_mean(new_pi.entropy(), batch.valid),
            action_clipped=losses.masked_mean(
                (jnp.abs(batch.actions) > self.base_env.action_bound).mean(axis=-1), batch.valid
            ),
            encoder_std=emb.std.mean(),
            mutual_information=losses.task_latent_mutual_information(emb.mean, emb.log_std),
            baseline_explained_variance=advantages.explained_variance(values, returns, batch.valid),
            exploration=exploration.exploration_metrics(
                self.base_env, batch.obs, batch.valid, batch.task_id, self.derived.n_tasks
            ),
            env=self.task_env_terms(batch),
            finite={},
            all_finite=jnp.zeros((), bool),
        )
        return m.replace(all_finite=_all_finite(m))  # the parameters' flags join in `iteration` (Metrics.finite)

    def run(
        self, state: TrainState, n_iterations: int, adversary_on: jax.Array | None = None
    ) -> tuple[TrainState, Metrics]:
        """`n_iterations` iterations in one lax.scan; metrics stacked [n]. `adversary_on`: as `update_on_batch`."""
        return jax.lax.scan(lambda s, _: self.iteration(s, adversary_on), state, None, length=n_iterations)


def make_trainer(config: Config, env: Env) -> Trainer:
    """Validates `config` against `env` (raises ConfigError) and builds the trainer."""
    config = resolve(config)
    derived = validate(config, env.tasks.n_tasks, env.max_episode_steps)
    networks = make_networks(config, env.tasks.n_tasks, env.obs_size, env.action_size)
    return Trainer(config, derived, networks, compose(env, derived.rollout_episodes_per_task), env)


def make_train(config: Config, env: Env) -> Callable[[jax.Array], tuple[TrainState, Metrics]]:
    """A pure `train(key) -> (final TrainState, Metrics stacked over iterations)`."""
    trainer = make_trainer(config, env)

    def train(key: jax.Array) -> tuple[TrainState, Metrics]:
        return trainer.run(trainer.init(key), trainer.config.n_epochs)

    return train
