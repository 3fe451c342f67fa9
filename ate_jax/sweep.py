"""Seeds x algorithms x hyperparameter points, each group of runs one vmapped train call.

A *group* is one compile: one algorithm and one value of every shape-changing
(static) field. Its *members* are seeds x points of the traced fields
(`train.TRACED_FIELDS`: learning rates, coefficients), stacked on one vmapped
axis. A member is trained exactly as the single-run trainer with seed s and the
same config would train it (same keys), and gets the same run folder.
"""

from __future__ import annotations

import itertools
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from ate_jax import checkpoint, distributed, plots
from ate_jax import config as cfg
from ate_jax.logging import CsvSink, Progress, TensorBoardSink
from ate_jax.programs import ChunkRunner
from ate_jax.runner import (
    EVAL_MODES,
    eval_key,
    eval_programs,
    eval_report,
    first_non_finite,
    metric_rows,
    resume_rows,
    seed_keys,
    train_in_chunks,
    wall_before,
    write_run_config,
    write_summary,
)
from ate_jax.stopping import StopControl
from ate_jax.train import TRACED_FIELDS, Trainer, TrainState, hyper_from_config, make_trainer

PROTOCOLS = ("paper", "matched", "gpu", "tuned")

# What the paper printed (REFERENCE.md "Headline figures"): (mean, std) or a value.
PAPER = {
    "navigation": {
        "return": {"te-ppo": (-170.03, 47.98), "ate-ppo": (-102.39, 44.44)},
        "embedding_efficiency": {"te-ppo": 1.97e-1, "ate-ppo": 8.13e-1},
    },
    "pointmass": {"embedding_efficiency": {"te-ppo": 5.88e-15, "ate-ppo": 1.87e-2}},
    "mt5": {
        "success": {"te-ppo": (0.20, 0.01), "ate-ppo": (0.41, 0.08)},
        "embedding_efficiency": {"te-ppo": 4.99e-16, "ate-ppo": 8.95e-8},
    },
}
# the paper's transfer table: average return after 10 fine-tuning epochs, by the source model's algorithm
PAPER_TRANSFER = {
    "push-wall": {"te-ppo": (2.54, 0.02), "ate-ppo": (2.69, 0.18)},
    "coffee-button": {"te-ppo": (37.21, 0.82), "ate-ppo": (80.91, 2.80)},
    "push-back": {"te-ppo": (0.85, 0.01), "ate-ppo": (0.89, 0.05)},
    "faucet-open": {"te-ppo": (474.41, 269.73), "ate-ppo": (584.29, 237.43)},
}


def _label(items) -> str:
    return ",".join(f"{k}={v}" for k, v in items)


@dataclass(frozen=True)
class Member:
    seed: int
    traced: tuple[tuple[str, Any], ...] = ()  # this member's values of traced fields

    @property
    def point(self) -> str:
        return _label(self.traced)

    @property
    def label(self) -> str:
        return f"{self.point}/s{self.seed}" if self.traced else f"s{self.seed}"


@dataclass(frozen=True)
class Group:
    algo: str
    config: cfg.Config  # static overrides applied; traced fields at their base values
    static: tuple[tuple[str, Any], ...]
    members: tuple[Member, ...]
    folder: str = ""  # a folder above the group's run folders (the transfer experiment: one per source run)

    @property
    def label(self) -> str:
        return self.algo + (f"/{_label(self.static)}" if self.static else "")

    def member_config(self, member: Member) -> cfg.Config:
        return self.config.replace(**dict(member.traced))


def base_config(env: str, algo: str, protocol: str) -> cfg.Config:
    """`paper`: each algorithm's own preset; `matched`: ATE-PPO's preset for both (REFERENCE.md's confound);
    `gpu`: each algorithm's GPU preset (`<env>/<algo>/gpu`: the paper's total env steps and per-update
    batch, rollouts_per_iteration paper batches collected per rollout); `tuned`: the `<env>/<algo>/tuned`
    presets (ATE-PPO's row for both, with the tuned protocol's departures)."""
    if protocol not in PROTOCOLS:
        raise cfg.ConfigError(f"protocol {protocol!r}: expected one of {', '.join(PROTOCOLS)}")
    source = "ate-ppo" if protocol == "matched" else algo
    suffix = {"gpu": f"/{cfg.GPU_SUFFIX}", "tuned": f"/{cfg.TUNED_SUFFIX}"}.get(protocol, "")
    if not cfg.has_preset(env):
        return cfg.Config(env=env, algo=algo)
    return cfg.preset(f"{env}/{source}{suffix}").replace(algo=algo)


def plan(
    env: str,
    algos: Sequence[str],
    seeds: Sequence[int],
    sets: dict[str, tuple],
    protocol: str = "paper",
    changes: dict | None = None,
) -> list[Group]:
    """The groups of a sweep. A field given one value is a plain override; given several, a traced
    field becomes a member axis of each group, any other field separate groups."""
    fixed = {n: v[0] for n, v in sets.items() if len(v) == 1}
    axes = {n: v for n, v in sets.items() if len(v) > 1}
    static_names = [n for n in axes if n not in TRACED_FIELDS]
    traced_names = [n for n in axes if n in TRACED_FIELDS]
    sets = axes
    changes = {**(changes or {}), **fixed}
    groups = []
    for algo in algos:
        if algo not in cfg.ALGOS:
            raise cfg.ConfigError(f"unknown algo {algo!r}: expected one of {', '.join(cfg.ALGOS)}")
        base = base_config(env, algo, protocol).replace(**changes)
        for static_values in itertools.product(*(sets[n] for n in static_names)):
            static = tuple(zip(static_names, static_values))
            members = tuple(
                Member(seed, tuple(zip(traced_names, traced_values)))
                for traced_values in itertools.product(*(sets[n] for n in traced_names))
                for seed in seeds
            )
            groups.append(Group(algo, base.replace(**dict(static)), static, members))
    return groups


def check(groups: list[Group], env) -> list[Trainer]:
    """Every member's config validated against the env (ConfigError) before anything is traced."""
    trainers = []
    for g in groups:
        for m in g.members:
            c = cfg.resolve(g.member_config(m))
            cfg.validate(c, env.tasks.n_tasks, env.max_episode_steps)
        trainers.append(make_trainer(g.config, env))
    return trainers


def place_members(tree, n_members: int):
    """Spreads the members axis (leading) over all devices (every host's, after jax.distributed.initialize)
    with a 1-d Mesh, where it divides evenly; XLA then runs each device's members and keeps the outputs
    sharded. On one device (or when the count does not divide) the tree is left as it is."""
    n = jax.device_count()
    if n < 2 or n_members % n:
        return tree
    return distributed.place(
        tree, jax.sharding.NamedSharding(distributed.mesh("members"), jax.sharding.PartitionSpec("members"))
    )


def _stack(trees):
    return jax.tree.map(lambda *x: jnp.stack(x), *trees)


def init_members(group: "Group", trainer: Trainer) -> TrainState:
    """The group's fresh member states stacked on the members axis (each member's seed and traced values)."""
    return _init_states(
        [m.seed for m in group.members], [cfg.resolve(group.member_config(m)) for m in group.members], trainer
    )


def _init_states(seeds: Sequence[int], configs: Sequence[cfg.Config], trainer: Trainer) -> TrainState:
    k_train = jnp.stack([seed_keys(s)[0] for s in seeds])
    return jax.jit(jax.vmap(trainer.init))(k_train, _stack([hyper_from_config(c) for c in configs]))


# Fields only the adversary step reads: a TE-PPO group may differ from an ATE-PPO group in these
# (and in traced fields) and still share its compiled program.
ADVERSARY_ONLY_FIELDS = (
    "adversary_steps",
    "ad_batch_size",
    "mi_stop_gradient",
    "protagonist_old_policy",
    "adversary_trust_region",
)


def _program_key(config: cfg.Config) -> cfg.Config:
    """What must agree for groups to share one compiled program: the resolved config less its
    algorithm, traced fields and adversary-only fields."""
    default = cfg.Config()
    drop = ("algo",) + TRACED_FIELDS + ADVERSARY_ONLY_FIELDS
    return cfg.resolve(config).replace(**{n: getattr(default, n) for n in drop})


def fuse_groups(
    groups: Sequence[Group], trainers: Sequence[Trainer]
) -> list[tuple[list[Group], list[Trainer], Trainer]]:
    """Batches of groups that run as one vmapped program: each TE-PPO group joins the ATE-PPO group
    of the same static point (same `_program_key`), whose program it runs with its adversary step's
    results discarded (`Trainer.update_on_batch`'s `adversary_on`). Returns (groups, their trainers,
    the program's trainer) per batch, in the order of `groups`; unmatched groups run alone.

    Worth it where a step is latency-bound (MJX on a GPU with a few thousand envs): one program of
    2M members costs about what one of M does, so the two algorithms train in about the time of
    one. Elsewhere (CPU) the TE-PPO members pay for an adversary step they drop."""
    batches: list[tuple[list[Group], list[Trainer], Trainer]] = []
    waiting: dict[tuple[cfg.Config, str], int] = {}  # (program key, the algorithm it waits for) -> batch index
    partner = {"ate-ppo": "te-ppo", "te-ppo": "ate-ppo"}
    for g, t in zip(groups, trainers):
        # an ATE-PPO group without adversary steps has no program to share, nor needs one
        kind = "ate-ppo" if t.use_adversary else ("te-ppo" if g.algo == "te-ppo" else None)
        key = _program_key(g.config)
        i = waiting.pop((key, kind), None) if kind else None
        if i is None:
            batches.append(([g], [t], t))
            if kind:
                waiting[(key, partner[kind])] = len(batches) - 1
        else:
            joined, their_trainers, program = batches[i]
            batches[i] = (joined + [g], their_trainers + [t], t if t.use_adversary else program)
    return batches


def _member(tree, i: int):
    return jax.tree.map(lambda x: x[i], tree)


FAILED_FILE = "non-finite.txt"  # in a member's folder: why it stopped (its checkpoint is its last good state)


def _resume_group(dirs: list[Path], state, metas: list[dict]):
    """(state, rows, failures) of a group from its members' checkpoints, at the latest step all the
    healthy members share (a crash mid-save may leave one a step ahead); a fresh start when one has none."""
    failures = [(d / FAILED_FILE).read_text().strip() if (d / FAILED_FILE).is_file() else None for d in dirs]
    latest = [checkpoint.latest_step(d / "checkpoints") for d in dirs]
    healthy = [s for s, f in zip(latest, failures) if f is None]
    if not healthy or None in latest:
        return state, [[] for _ in dirs], [None] * len(dirs)
    step = min(healthy)
    members, rows = [], []
    for i, d in enumerate(dirs):
        member_state, member_rows = resume_rows(d, _member(state, i), metas[i], None if failures[i] else step)
        members.append(member_state)
        rows.append(member_rows)
    return _stack(members), rows, failures


def run_group(group: Group, trainer: Trainer, root: Path, *args, **kwargs) -> tuple[list[dict] | None, str | None]:
    """`run_groups` of one group: its members as one vmapped call."""
    return run_groups([group], [trainer], trainer, root, *args, **kwargs)


def run_groups(
    groups: Sequence[Group],
    trainers: Sequence[Trainer],
    program: Trainer,
    root: Path,
    prefix: str = "",
    checkpoint_every: int | None = None,
    resume: bool = False,
    stop: StopControl | None = None,
    prepare: Callable[[int, TrainState], TrainState] | None = None,
    shard: bool = True,
    until_now: bool = False,
    programs: str = "auto",
    exports=None,
) -> tuple[list[dict] | None, str | None]:
    """Trains all members of `groups` as one vmapped call of `program` in chunks (one group, or a
    `fuse_groups` batch, `program` the trainer whose program they share; `trainers` each group's own,
    for its run folders); writes each member's run folder.

    `prepare(i, state)` edits member i's fresh state before training (the transfer experiment copies
    its source run's weights in). With `resume`, continues from the members' checkpoints. With
    `shard`, the members are spread over all local devices (`place_members`). With `until_now` (and
    `resume`), trains no further: the members are evaluated where their checkpoints stand. `programs`:
    how a chunk compiles (`ate_jax.programs`), `exports` where the split programs are exported
    (`ate_jax.exported`). Returns (the members' summaries, with
    `label`, `point` and the trained `params` kept out of the JSON; None when `stop` interrupted the
    group) and the stop reason (None when the group finished).
    """
    c = program.config  # what the members share: sizes, iterations, chunking, evaluation
    names = program.base_env.tasks.names
    owners = [(g, t) for g, t in zip(groups, trainers) for _ in g.members]
    members = [m for g in groups for m in g.members]
    configs = [cfg.resolve(g.member_config(m)) for (g, _), m in zip(owners, members)]
    k_eval = jnp.stack([seed_keys(m.seed)[1] for m in members])
    state = _init_states([m.seed for m in members], configs, program)
    if prepare is not None:
        state = _stack([prepare(i, _member(state, i)) for i in range(len(members))])
    adversary_on = [t.use_adversary for _, t in owners]
    if any(adversary_on) and not program.use_adversary:
        raise ValueError("run_groups: an ATE-PPO member needs a program with the adversary step")
    # a fused batch: TE-PPO members drop the adversary's results
    flags = jnp.asarray(adversary_on) if program.use_adversary and not all(adversary_on) else None
    run = ChunkRunner(program, programs, members=True, adversary_on=flags, exports=exports)

    dirs = [root / g.folder / g.label / m.label for (g, _), m in zip(owners, members)]
    metas = [
        {"env": c.env, "algo": mc.algo, "seed": m.seed, "config": cfg.to_dict(mc)} for m, mc in zip(members, configs)
    ]
    rows: list[list[dict]] = [[] for _ in members]
    failures: list[str | None] = [None] * len(members)
    if resume and all((d / "config.json").is_file() for d in dirs):
        state, rows, failures = _resume_group(dirs, state, metas)
    else:
        for d, (g, t), m, meta in zip(dirs, owners, members, metas):
            if distributed.is_writer():
                d.mkdir(parents=True, exist_ok=True)
            write_run_config(d, t, meta, {"sweep_group": g.label, "sweep_point": m.point})
    start = min(len(r) for r, f in zip(rows, failures) if f is None) if any(f is None for f in failures) else c.n_epochs
    prior_wall = [wall_before(r) for r in rows]
    if until_now and start == 0:
        labels = ", ".join(g.label for g in groups)
        raise ValueError(f"--until-now: group {labels} has no checkpoint to evaluate (in {root})")
    end_epoch = start if until_now else c.n_epochs
    if shard:
        state = place_members(state, len(members))
    sinks = [(CsvSink(d / "metrics.csv"), TensorBoardSink(d / "tb")) for d in dirs]
    progress = Progress(c.n_epochs, c.env_steps_per_iteration * len(members), prefix=prefix)
    t_start = time.perf_counter()

    def on_chunk(metrics, done: int) -> bool:
        wall = time.perf_counter() - t_start
        for i, ((csv_sink, tb_sink), d) in enumerate(zip(sinks, dirs)):
            if failures[i] is not None:
                continue
            chunk = metric_rows(_member(metrics, i), names, done, prior_wall[i] + wall)
            bad = first_non_finite(chunk)
            if bad:  # this member stops here; the others go on
                chunk = [r for r in chunk if r["iteration"] <= bad[0]]
                failures[i] = bad[1]
                if distributed.is_writer():
                    (d / FAILED_FILE).write_text(bad[1] + "\n")
            rows[i] += chunk
            csv_sink.write(chunk)
            tb_sink.write(chunk)
        live = [r for r, f in zip(rows, failures) if f is None] or rows
        mean_row = {
            k: float(np.mean([r[-1][k] for r in live]))
            for k in ("env_steps", "train_return/mean", "train_success/mean")
        }
        progress.update(done + jax.tree.leaves(metrics)[0].shape[1], mean_row)  # leaves: [members, chunk, ...]
        return all(f is not None for f in failures)

    def save(state, done: int) -> None:
        if jax.process_count() > 1:  # one gather of the members spread over hosts (a collective), then host slices
            state = distributed.to_host(state)
        for i, d in enumerate(dirs):
            if failures[i] is None:  # a member that went non-finite keeps its last good checkpoint
                checkpoint.save(d / "checkpoints", done, _member(state, i), metas[i], rows[i][:done])

    if start < end_epoch:  # the compile line comes once the last program has compiled
        run.start_compile(state, report=lambda line: print(prefix + line, flush=True))
    try:
        end = train_in_chunks(
            run, state, start, end_epoch, c.log_every, checkpoint_every or 10 * c.log_every, on_chunk, save, stop
        )
    finally:
        for csv_sink, tb_sink in sinks:
            csv_sink.close()
            tb_sink.close()
    wall_s = time.perf_counter() - t_start
    state = (
        end.state if jax.process_count() == 1 else distributed.to_host(end.state)
    )  # hosts: each evaluates on its own devices
    if end.stopped not in (None, "non-finite"):
        return None, end.stopped

    # the evaluation compiles a program of its own (minutes for MJX scenes): say so before the wait
    print(
        f"{prefix}evaluating {len(members)} members after {end.done} iterations: "
        + " and ".join(f"{c.eval_episodes_in(d)} {mode}" for mode, d in EVAL_MODES)
        + " episodes per task",
        flush=True,
    )
    programs = eval_programs(program.networks, program.base_env, c, members=True)
    reports, trajectories = [{} for _ in members], None
    for mode, deterministic in EVAL_MODES:
        eval_keys = jax.vmap(lambda k: eval_key(k, deterministic))(k_eval)
        evaluate, episodes = programs[mode]
        result, batch = jax.device_get(evaluate(state.params, eval_keys, jnp.asarray(deterministic)))
        for i in range(len(members)):
            reports[i][mode] = eval_report(_member(result, i), names, episodes)
        if not deterministic:  # the paper's trajectory plots show sampled rollouts
            trajectories = batch
    embeddings = jax.device_get(jax.vmap(program.all_task_embeddings)(state.params.encoder))

    summaries = []
    for i, (d, (group, _), m, mc) in enumerate(zip(dirs, owners, members, configs)):
        stopped = failures[i]
        if distributed.is_writer():
            np.savez_compressed(
                d / "trajectories.npz",
                obs=trajectories.obs[i],
                valid=trajectories.valid[i],
                task_id=trajectories.task_id[i],
            )
            plots.learning_curve(rows[i], names, d / "learning_curve.png", f"{c.env} {mc.algo} {m.label}")
        extra = {
            "sweep_group": group.label,
            "sweep_point": m.point,
            "encoder_means": np.asarray(embeddings.mean[i]).tolist(),
            "encoder_stds": np.asarray(embeddings.std[i]).tolist(),
        }
        summary = write_summary(
            d,
            mc,
            m.seed,
            rows[i],
            prior_wall[i] + wall_s,
            stopped,
            reports[i] if not stopped else None,
            {**extra, "status": "failed" if stopped else "done"},
        )
        summaries.append({**summary, "rows": rows[i], "params": _member(state.params, i), "member": m, "group": group})
    return summaries, None


# ------------------------------------------------------------------ tables


def _mean_std(values) -> dict:
    v = np.asarray([x for x in values if x is not None], np.float64)
    return {"mean": float(v.mean()) if v.size else None, "std": float(v.std()) if v.size else None, "n": int(v.size)}


def cells(summaries: list[dict]) -> dict[str, list[dict]]:
    """Members grouped by (group, traced point): the runs that differ only in seed."""
    out: dict[str, list[dict]] = {}
    for s in summaries:
        label = s["group"].label + (f"/{s['member'].point}" if s["member"].point else "")
        out.setdefault(label, []).append(s)
    return out


def table(
    env: str, protocol: str, summaries: list[dict], task_names, extra_columns: dict[str, dict] | None = None
) -> dict:
    """table.json: per cell, mean +- std over seeds of the final evaluation and the last training batch."""
    result = {"env": env, "protocol": protocol, "tasks": list(task_names), "cells": {}}
    for label, runs in cells(summaries).items():
        algo = runs[0]["group"].algo
        ok = [r for r in runs if r["eval"] is not None]
        entry = {
            "algo": algo,
            "seeds": [r["seed"] for r in runs],
            "failed_seeds": [r["seed"] for r in runs if r["eval"] is None],
            "eval": {
                mode: {
                    "return": _mean_std(r["eval"][mode]["return_mean"] for r in ok),
                    "success": _mean_std(r["eval"][mode]["success_mean"] for r in ok),
                    "per_task": {
                        t: {
                            "return": _mean_std(r["eval"][mode]["per_task"][t]["return_mean"] for r in ok),
                            "success": _mean_std(r["eval"][mode]["per_task"][t]["success"] for r in ok),
                        }
                        for t in task_names
                    },
                }
                for mode, _ in EVAL_MODES
            },
            "train_last": {
                "return": _mean_std(r["rows"][-1]["train_return/mean"] for r in runs),
                "success": _mean_std(r["rows"][-1]["train_success/mean"] for r in runs),
                "per_task": {
                    t: {
                        "return": _mean_std(r["rows"][-1][f"train_return/{t}"] for r in runs),
                        "success": _mean_std(r["rows"][-1][f"train_success/{t}"] for r in runs),
                    }
                    for t in task_names
                },
            },
            "wall_s": max(r["wall_s"] for r in runs),
            "iterations": min(r["iterations"] for r in runs),
            "planned_iterations": runs[0]["group"].config.n_epochs,
            "paper": {k: v[algo] for k, v in PAPER.get(env, {}).items()},
        }
        for name, per_cell in (extra_columns or {}).items():
            entry[name] = per_cell.get(label)
        result["cells"][label] = entry
    return result


def _fmt(ms: dict | None, digits: int = 2) -> str:
    if not ms or ms.get("mean") is None:
        return "-"
    return f"{ms['mean']:.{digits}f} +- {ms['std']:.{digits}f}"


def _paper(value) -> str:
    if value is None:
        return "-"
    if isinstance(value, tuple):
        return f"{value[0]:g} +- {value[1]:g}"
    return f"{value:.3g}"


def _iterations(e: dict) -> str:
    """'1000', or '180 of 1000' for runs evaluated before the end (`--until-now`)."""
    done, planned = e.get("iterations"), e.get("planned_iterations")
    if done is None:
        return "-"
    return f"{done}" if done == planned else f"{done} of {planned}"


def table_markdown(t: dict, command: str) -> str:
    lines = [
        f"# {t['env']}: protocol `{t['protocol']}`",
        "",
        f"Command: `{command}`",
        "",
        "Final separate evaluation (deterministic: encoder mean and mean action; stochastic: sampled), "
        "and the last training batch (stochastic, what the paper reported); mean +- std over seeds.",
        "",
        "| run | seeds | iterations | eval return (det.) | eval success (det.) | eval return (stoch.) | eval success (stoch.) "
        "| last train-batch return | last train-batch success | paper | wall s |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for label, e in t["cells"].items():
        det, sto = e["eval"]["deterministic"], e["eval"]["stochastic"]
        paper = "; ".join(f"{k}: {_paper(v)}" for k, v in e["paper"].items() if k != "embedding_efficiency") or "-"
        failed = f" ({len(e['failed_seeds'])} non-finite)" if e["failed_seeds"] else ""
        lines.append(
            f"| {label} | {len(e['seeds'])}{failed} | {_iterations(e)} | {_fmt(det['return'])} | {_fmt(det['success'])} | {_fmt(sto['return'])} | {_fmt(sto['success'])} "
            f"| {_fmt(e['train_last']['return'])} | {_fmt(e['train_last']['success'])} | {paper} | {e['wall_s']:.0f} |"
        )
    lines += ["", "Per task (deterministic evaluation, return / success):", ""]
    lines += ["| run | " + " | ".join(t["tasks"]) + " |", "|---|" + "---|" * len(t["tasks"])]
    for label, e in t["cells"].items():
        per = e["eval"]["deterministic"]["per_task"]
        lines.append(
            f"| {label} | "
            + " | ".join(f"{_fmt(per[k]['return'], 1)} / {_fmt(per[k]['success'])}" for k in t["tasks"])
            + " |"
        )
    return "\n".join(lines) + "\n"


def write_table(out: Path, t: dict, command: str, sections: Sequence[str] = ()) -> None:
    (out / "table.json").write_text(json.dumps({**t, "command": command}, indent=1))
    (out / "table.md").write_text(table_markdown(t, command) + "".join("\n" + s for s in sections))


def native_columns(summaries: list[dict], task_names) -> dict[str, dict]:
    """Per cell, mean +- std over seeds of the native bridge's success (s["native"], set where the sweep
    also ran its members natively), overall and per task."""
    out = {}
    for label, runs in cells(summaries).items():
        done = [r["native"] for r in runs if r.get("native")]
        if not done:
            continue
        out[label] = {
            "episodes": done[0]["episodes"],
            "success": _mean_std(n["success_mean"] for n in done),
            "return": _mean_std(n["return_mean"] for n in done),
            "per_task": {t: {"success": _mean_std(n["per_task"][t]["success"] for n in done)} for t in task_names},
        }
    return out
