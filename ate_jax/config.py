"""One frozen, typed config; the paper's hyperparameter tables as presets.

Field names follow the paper tables' `argument_name`s. Every field carries a
one-line doc and its allowed range; `validate` checks them all (and the sizes
derived from the env) before anything is traced.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass, field
from typing import Any

ALGOS = ("te-ppo", "ate-ppo")
PROGRAMS = (
    "auto",
    "fused",
    "split",
)  # how a chunk of iterations compiles (ate_jax.programs): not a field, the numbers don't depend on it
GROUPED = "split:"  # `split:TASK+TASK,TASK+...`: split, the parts of each comma-separated group in one program


def check_programs(text: str) -> str:
    """A `--programs` value: one of PROGRAMS, or `split:` and groups of task names (each group's parts then
    compile as one program; which tasks make a part is checked against the env, `ate_jax.programs`);
    ValueError naming what is wrong."""
    if text in PROGRAMS:
        return text
    if not text.startswith(GROUPED):
        raise ValueError(f"programs={text!r}: expected one of {', '.join(PROGRAMS)}, or {GROUPED}TASK+TASK,TASK+...")
    groups = [g.split("+") for g in text[len(GROUPED) :].split(",")]
    if any(not name for g in groups for name in g):
        raise ValueError(f"programs={text!r}: an empty task name or group")
    names = [name for g in groups for name in g]
    if len(set(names)) < len(names):
        raise ValueError(f"programs={text!r}: a task named twice")
    return text


class ConfigError(ValueError):
    """A config value is not allowed; the message names the field."""


def _f(default, doc: str, *, gt=None, ge=None, le=None, choices=None):
    return field(default=default, metadata=dict(doc=doc, gt=gt, ge=ge, le=le, choices=choices))


@dataclass(frozen=True)
class Config:
    # --- what to train
    env: str = _f("pointmass", "registered env name (envs.registry)")
    algo: str = _f("ate-ppo", "te-ppo or ate-ppo", choices=ALGOS)
    env_variant: str = _f(
        "paper", "paper (default) or reference: the env variant of REFERENCE.md", choices=("paper", "reference")
    )
    env_options: str = _f(
        "",
        "the env's own options as KEY=VALUE[,KEY=VALUE], e.g. n_variations=50 (Meta-World); checked by envs.registry.parse_options",
    )
    # --- general (paper tables)
    discount: float = _f(0.99, "discount gamma", gt=0.0, le=1.0)
    gae_lambda: float = _f(0.98, "GAE lambda (reference code: 0.98)", ge=0.0, le=1.0)
    batch_size: int = _f(
        4000,
        "env steps per update (per iteration x rollouts_per_iteration) = episodes x max episode length; a whole number of episodes per task",
        gt=0,
    )
    n_epochs: int = _f(
        600,
        "training iterations (garage's n_epochs); --total-steps sets it to total_steps // (batch_size * rollouts_per_iteration)",
        gt=0,
    )
    rollouts_per_iteration: int = _f(
        1,
        "paper batches collected by one rollout (GPU presets, <env>/<algo>/gpu: a GPU rollout is latency-bound): an iteration "
        "rolls out rollouts_per_iteration x batch_size env steps, cuts them into slices of batch_size (every task equally) and "
        "runs the paper's whole update once per slice, in turn; n_epochs counts these iterations. Trade-off: slice j trains on "
        "data j updates old (the PPO ratio's old policy is the rollout's, so it stays importance-weighted but clips more; "
        "protagonist_old_policy=post-adversary takes this update's post-adversary policy instead) and the adversary/protagonist "
        "alternation runs k times per rollout; 1 = the paper",
        gt=0,
    )
    # --- networks
    enc_hidden_sizes: tuple[int, ...] = _f((20, 20), "encoder hidden sizes")
    inf_hidden_sizes: tuple[int, ...] = _f((20, 20), "inference network hidden sizes")
    pol_hidden_sizes: tuple[int, ...] = _f((32, 16), "policy hidden sizes")
    hidden_nonlinearity: str = _f("tanh", "hidden activation", choices=("tanh", "relu"))
    latent_length: int = _f(4, "skill latent dimension", gt=0)
    inference_window: int = _f(6, "observations per inference window (forward-looking)", gt=0)
    embedding_init_std: float = _f(0.1, "encoder initial std", gt=0.0)
    embedding_max_std: float = _f(0.2, "encoder max std (reference: the std is pinned here)", gt=0.0)
    embedding_min_std: float = _f(1e-6, "encoder min std (learnable std only)", gt=0.0)
    learn_encoder_std: bool = _f(
        True,
        "learnable encoder std (paper; needed for the MI term); False pins it at embedding_max_std as the reference code",
    )
    policy_init_std: float = _f(1.0, "policy initial std", gt=0.0)
    policy_max_std: float = _f(2.0, "policy max std", gt=0.0)
    policy_min_std: float = _f(1e-6, "policy min std", gt=0.0)
    inference_init_std: float = _f(0.1, "inference network initial std", gt=0.0)
    inference_min_std: float = _f(1e-6, "inference network min std (no max; learned inference_std only)", gt=0.0)
    inference_std: str = _f(
        "learned",
        "inference network log-std: learned (the output layer's log-std, clipped below at log inference_min_std) or tanh "
        "(garage's std_share_network with a tanh output layer, which the reference and the paper presets use: log-std = "
        "tanh(.), so the std lies in (0.37, 2.72) and starts at exp(tanh(log inference_init_std)), 0.375 for 0.1)",
        choices=("learned", "tanh"),
    )
    # --- objective
    policy_latent: str = _f(
        "mean",
        "latent fed to the policy in the PPO loss: mean (reference: encoder mean) or reparameterized (mu + std * the rollout's eps)",
        choices=("mean", "reparameterized"),
    )
    lr_clip_range: float = _f(0.2, "PPO likelihood-ratio clip epsilon", gt=0.0, le=1.0)
    policy_ent_coeff: float = _f(1e-3, "policy entropy bonus in the augmented reward", ge=0.0)
    enc_ent_coeff: float = _f(1e-3, "encoder entropy bonus in the protagonist loss", ge=0.0)
    inf_ent_coeff: float = _f(
        5e-2, "inference cross-entropy penalty in the augmented reward (the reference's inference_ce_coeff)", ge=0.0
    )
    # --- ATE-PPO adversary
    ad_mi_coeff: float = _f(
        1e-3, "alpha' on H(z) - H(z|task) in the adversary loss (the reference uses enc_ent_coeff's value)", ge=0.0
    )
    adversary_steps: int = _f(1, "adversary updates (each opt_epochs epochs) per iteration", ge=0)
    protagonist_steps: int = _f(1, "protagonist updates (each opt_epochs epochs) per iteration", gt=0)
    mi_stop_gradient: bool = _f(False, "stop the MI term's gradient (reference code: True, so it has no effect)")
    protagonist_old_policy: str = _f(
        "post-adversary",
        "which policy is 'old' in the protagonist's ratio: post-adversary (paper) or rollout (reference)",
        choices=("post-adversary", "rollout"),
    )
    clamp_log_ratio: bool = _f(False, "clamp log-ratio at log(1+eps) before the clip (reference code)")
    adversary_trust_region: bool = _f(
        True,
        "adversary minimises E[max(rA, clip(r)A)], bounded in the clip range; False minimises the protagonist's min(...) as the reference code",
    )
    reference_mode: bool = _f(
        False,
        "reproduce the authors' code: sets mi_stop_gradient, pinned encoder std, rollout old policy, clamp_log_ratio, no adversary trust region, the tanh inference std and the reference env variant",
    )
    # --- optimisation
    opt_epochs: int = _f(10, "epochs over the batch per update (garage max_optimization_epochs)", gt=0)
    pr_batch_size: int = _f(64, "protagonist minibatch, in episodes", gt=0)
    ad_batch_size: int = _f(64, "adversary minibatch, in episodes", gt=0)
    inf_batch_size: int = _f(64, "inference minibatch, in episodes", gt=0)
    pr_lr: float = _f(1e-3, "protagonist (policy + encoder) Adam learning rate", gt=0.0)
    ad_lr: float = _f(1e-4, "adversary (encoder) Adam learning rate", gt=0.0)
    inf_lr: float = _f(1e-3, "inference network Adam learning rate", gt=0.0)
    # --- baseline
    baseline: str = _f(
        "linear", "linear (reference: ridge on [obs, task, latent] features) or mlp critic", choices=("linear", "mlp")
    )
    baseline_reg: float = _f(1e-5, "ridge coefficient of the linear baseline", gt=0.0)
    vf_hidden_sizes: tuple[int, ...] = _f((32, 32), "MLP critic hidden sizes")
    vf_lr: float = _f(1e-3, "MLP critic Adam learning rate", gt=0.0)
    vf_batch_size: int = _f(64, "MLP critic minibatch, in episodes", gt=0)
    # --- run
    log_every: int = _f(10, "iterations per jitted chunk (progress, metrics, checkpoints between chunks)", gt=0)
    eval_episodes: int = _f(
        10, "stochastic evaluation episodes per task (and deterministic ones, unless eval_deterministic_episodes)", gt=0
    )
    eval_deterministic_episodes: int = _f(
        0,
        "deterministic evaluation episodes per task (0: eval_episodes); 1 where every episode of a task starts alike "
        "(PointMass, navigation), as its deterministic episodes are then identical",
        ge=0,
    )

    def replace(self, **changes) -> "Config":
        return dataclasses.replace(self, **changes)

    def eval_episodes_in(self, deterministic: bool) -> int:
        """Evaluation episodes per task of one mode."""
        return (self.eval_deterministic_episodes or self.eval_episodes) if deterministic else self.eval_episodes

    @property
    def env_steps_per_iteration(self) -> int:
        """Env steps one iteration simulates: batch_size per update, rollouts_per_iteration updates."""
        return self.batch_size * self.rollouts_per_iteration

    @property
    def total_env_steps(self) -> int:
        return self.n_epochs * self.env_steps_per_iteration


FIELDS: dict[str, dataclasses.Field] = {f.name: f for f in dataclasses.fields(Config)}
_HINTS = typing.get_type_hints(Config)


def is_tuple_field(name: str) -> bool:
    """Fields like hidden sizes, whose --set value is itself comma-separated."""
    return _HINTS[name] not in (bool, int, float, str)


def field_doc(name: str) -> str:
    return FIELDS[name].metadata["doc"]


def resolve(config: Config) -> Config:
    """Applies `reference_mode` (which implies every reference-code behaviour)."""
    if not config.reference_mode:
        return config
    return config.replace(
        mi_stop_gradient=True,
        learn_encoder_std=False,
        protagonist_old_policy="rollout",
        clamp_log_ratio=True,
        adversary_trust_region=False,
        env_variant="reference",
        inference_std="tanh",
    )


def _check_value(name: str, value: Any) -> None:
    meta = FIELDS[name].metadata
    hint = _HINTS[name]
    if hint is bool:
        ok = isinstance(value, bool)
    elif hint is int:
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif hint is float:
        ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    elif hint is str:
        ok = isinstance(value, str)
    else:  # tuple[int, ...]
        ok = isinstance(value, tuple) and all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in value)
    if not ok:
        raise ConfigError(f"{name}={value!r}: expected {_type_name(hint)}")
    if meta["choices"] is not None and value not in meta["choices"]:
        raise ConfigError(f"{name}={value!r}: expected one of {', '.join(meta['choices'])}")
    for bound, test, word in (
        ("gt", lambda v, b: v > b, ">"),
        ("ge", lambda v, b: v >= b, ">="),
        ("le", lambda v, b: v <= b, "<="),
    ):
        b = meta[bound]
        if b is not None and not test(value, b):
            raise ConfigError(f"{name}={value!r}: must be {word} {b}")


def _type_name(hint) -> str:
    return {bool: "true or false", int: "an integer", float: "a finite number", str: "a string"}.get(
        hint, "comma-separated positive integers, e.g. 32,16"
    )


@dataclass(frozen=True)
class Derived:
    """Sizes computed from the config and the env, validated together."""

    n_tasks: int
    episode_length: int
    n_episodes: int  # per update (batch_size env steps: one slice of an iteration's rollout), all tasks
    episodes_per_task: int  # per update
    rollouts_per_iteration: int = 1  # updates (slices) per iteration

    @property
    def rollout_episodes_per_task(self) -> int:
        """Episodes per task in one iteration's rollout (the composed env's batch)."""
        return self.episodes_per_task * self.rollouts_per_iteration


def validate(config: Config, n_tasks: int, episode_length: int) -> Derived:
    """Checks every field and the env-dependent sizes; raises ConfigError."""
    for name in FIELDS:
        _check_value(name, getattr(config, name))
    if config.batch_size % episode_length:
        raise ConfigError(f"batch_size={config.batch_size}: must be a multiple of the episode length {episode_length}")
    n_episodes = config.batch_size // episode_length
    if n_episodes % n_tasks:
        raise ConfigError(
            f"batch_size={config.batch_size}: gives {n_episodes} episodes, not a multiple of the {n_tasks} tasks "
            f"(use a multiple of {episode_length * n_tasks})"
        )
    for lo, hi in (("embedding_min_std", "embedding_max_std"), ("policy_min_std", "policy_max_std")):
        if getattr(config, lo) > getattr(config, hi):
            raise ConfigError(f"{lo}={getattr(config, lo)}: must be <= {hi}={getattr(config, hi)}")
    if config.learn_encoder_std and not (
        config.embedding_min_std <= config.embedding_init_std <= config.embedding_max_std
    ):
        raise ConfigError(
            f"embedding_init_std={config.embedding_init_std}: must lie in [embedding_min_std, embedding_max_std]"
        )
    return Derived(n_tasks, episode_length, n_episodes, n_episodes // n_tasks, config.rollouts_per_iteration)


def parse_value(name: str, text: str) -> Any:
    """A `--set name=text` value, typed by the field (checked later by validate)."""
    if name not in FIELDS:
        raise ConfigError(f"unknown config field {name!r}: see --help for the list")
    hint = _HINTS[name]
    try:
        if hint is bool:
            low = text.lower()
            if low not in ("true", "false", "1", "0"):
                raise ValueError
            return low in ("true", "1")
        if hint is int:
            return int(text)
        if hint is float:
            return float(text)
        if hint is str:
            return text
        return tuple(int(v) for v in text.replace("(", "").replace(")", "").split(",") if v.strip())
    except ValueError:
        raise ConfigError(f"{name}={text!r}: expected {_type_name(hint)}") from None


# --- the paper's three hyperparameter tables (appendix), both algorithms.
# batch_size: the paper's 4096 / 3072 / 25000 rounded to whole episodes of
# every task (10 per task in each case); n_epochs as printed.
_TABLES: dict[str, dict[str, dict[str, Any]]] = {
    "pointmass": {
        "common": dict(batch_size=4000, n_epochs=600, policy_ent_coeff=1e-3, enc_ent_coeff=1e-3, inf_ent_coeff=5e-2),
        "te-ppo": dict(latent_length=2, pr_batch_size=32, inf_batch_size=32, pr_lr=1e-4, inf_lr=1e-3),
        "ate-ppo": dict(
            latent_length=4, pr_batch_size=64, ad_batch_size=64, inf_batch_size=64, pr_lr=1e-3, ad_lr=1e-4, inf_lr=1e-3
        ),
    },
    "navigation": {
        "common": dict(
            batch_size=3000,
            n_epochs=400,
            latent_length=4,
            policy_ent_coeff=1e-3,
            enc_ent_coeff=1e-3,
            inf_ent_coeff=5e-2,
        ),
        "te-ppo": dict(pr_batch_size=32, inf_batch_size=32, pr_lr=1e-4, inf_lr=1e-3),
        "ate-ppo": dict(pr_batch_size=64, ad_batch_size=32, inf_batch_size=64, pr_lr=5e-4, ad_lr=1e-4, inf_lr=5e-4),
    },
    "mt5": {
        "common": dict(
            batch_size=25000,
            n_epochs=1000,
            latent_length=4,
            policy_ent_coeff=2e-2,
            enc_ent_coeff=2e-2,
            inf_ent_coeff=5e-2,
            policy_min_std=0.5,
            policy_max_std=1.5,
        ),
        "te-ppo": dict(pr_batch_size=256, inf_batch_size=256, pr_lr=1e-3, inf_lr=1e-3),
        "ate-ppo": dict(pr_batch_size=256, ad_batch_size=256, inf_batch_size=256, pr_lr=5e-4, ad_lr=1e-4, inf_lr=5e-4),
    },
}


def _table_name(env: str) -> str | None:
    """Which table an env trains with, as the env registry says (`envs.registry.paper_table`): its own,
    or MT5's for every single Meta-World task (the paper fine-tunes its transfer tasks with the MT5 settings)."""
    if env in _TABLES:
        return env
    from envs import registry  # here, not at import: the registry imports the env families

    table = registry.paper_table(env)
    return table if table in _TABLES else None


# GPU variants (`<env>/<algo>/gpu`): the paper row collecting k paper iterations per rollout
# (rollouts_per_iteration=k) and n_epochs / k iterations, so the total env steps and every update's
# sample stay the paper's. MT5: 50 x 50 envs = 2500 envs per rollout, 1000 -> 20 iterations (an MT5 step is
# latency-bound, so wider rollouts cost little more per step; docs/algorithms.md, "GPU presets").
GPU_ROLLOUTS_PER_ITERATION: dict[str, int] = {"pointmass": 8, "navigation": 8, "mt5": 50}
GPU_SUFFIX = "gpu"


# What the tables do not give and every row takes: garage's inference std, which the paper's code ran.
_EVERY_TABLE: dict[str, Any] = dict(inference_std="tanh")

# The tuned protocol (`<env>/<algo>/tuned`, `sweep --protocol tuned`): one row for both algorithms, ATE-PPO's
# paper row (so that the rows' differences do not confound the comparison), with these departures from it, each
# a config field; docs/algorithms.md ("The tuned protocol") gives each one's reason and the sweep that chose it.
TUNED_SUFFIX = "tuned"
# PointMass and navigation start every episode of a task alike, so one deterministic episode per task says all the
# deterministic ones would; 100 stochastic ones give Fisher's test over pooled episodes its power
_TOY_EVALUATION = dict(eval_episodes=100, eval_deterministic_episodes=1)
_TUNED: dict[str, dict[str, Any]] = {
    # for every table: score actions under the latent that produced them; the protagonist's ratio against
    # the rollout's policy (the adversary's own step is unchanged)
    "common": dict(policy_latent="reparameterized", protagonist_old_policy="rollout"),
    # a larger policy-entropy bonus: PointMass (tuning sweep: 1e-3 .. 1e-1) and navigation (1e-3, 1e-2) learned more
    # with it; the reference variant of navigation scales the action by 0.1 before the velocity clip, so a
    # unit-std policy is not bang-bang
    "pointmass": dict(policy_ent_coeff=1e-1, **_TOY_EVALUATION),
    "navigation": dict(env_variant="reference", pr_lr=1e-3, policy_ent_coeff=1e-2, **_TOY_EVALUATION),
    "mt5": dict(),
}


def preset_names() -> tuple[str, ...]:
    paper = tuple(f"{env}/{algo}" for env in _TABLES for algo in ALGOS)
    return paper + tuple(f"{name}/{suffix}" for suffix in (GPU_SUFFIX, TUNED_SUFFIX) for name in paper)


def preset(name: str) -> Config:
    """`<env>/<algo>[/gpu]`, e.g. `pointmass/te-ppo`: the paper's table row as a Config.

    A single Meta-World task (`push/te-ppo`, `push-wall/ate-ppo`, ...) takes the MT5 row with its own env name.
    `/gpu` (`mt5/ate-ppo/gpu`): the same row with rollouts_per_iteration = GPU_ROLLOUTS_PER_ITERATION[table]
    and n_epochs divided by it: the paper's total env steps and per-update batch, fewer, wider rollouts.
    `/tuned` (`navigation/te-ppo/tuned`): ATE-PPO's row for either algorithm, with the tuned protocol's
    departures (`_TUNED`).
    """
    env, _, rest = name.partition("/")
    algo, _, variant = rest.partition("/")
    table_name = _table_name(env)
    if table_name is None or algo not in ALGOS or variant not in ("", GPU_SUFFIX, TUNED_SUFFIX):
        raise ConfigError(
            f"unknown preset {name!r}: expected one of {', '.join(preset_names())} (or <meta-world task>/<algo>[/gpu|/tuned])"
        )
    table = _TABLES[table_name]
    row = "ate-ppo" if variant == TUNED_SUFFIX else algo
    values = {**_EVERY_TABLE, **table["common"], **table[row]}
    if variant == TUNED_SUFFIX:
        values.update(_TUNED["common"], **_TUNED[table_name])
    # the adversary's alpha' defaults to the encoder entropy coefficient, as in the reference
    values.setdefault("ad_mi_coeff", values["enc_ent_coeff"])
    if variant == GPU_SUFFIX:
        k = GPU_ROLLOUTS_PER_ITERATION[table_name]
        assert values["n_epochs"] % k == 0, (table_name, k)  # the paper's total env steps exactly
        values.update(rollouts_per_iteration=k, n_epochs=values["n_epochs"] // k)
    return Config(env=env, algo=algo, **values)


def has_preset(env: str) -> bool:
    return _table_name(env) is not None


# Fields added after checkpoints and run folders were first written: `to_dict` leaves them out while
# they hold their default, so a config that doesn't use them serialises as before and older
# checkpoints (whose saved config the restore compares with `to_dict` of the current one) still
# restore; `from_dict` fills any missing field with its default.
_OMITTED_AT_DEFAULT = ("rollouts_per_iteration", "eval_deterministic_episodes")


def to_dict(config: Config) -> dict[str, Any]:
    values = {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(config).items()}
    for name in _OMITTED_AT_DEFAULT:
        if values[name] == FIELDS[name].default and type(values[name]) is type(FIELDS[name].default):
            del values[name]
    return values


def from_dict(values: dict[str, Any]) -> Config:
    """The Config of `to_dict`'s output; missing fields take their defaults (older run folders)."""
    unknown = set(values) - set(FIELDS)
    if unknown:
        raise ConfigError(f"unknown config field(s) {sorted(unknown)}")
    typed = {k: tuple(v) if isinstance(v, list) else v for k, v in values.items()}
    return Config(**typed)
