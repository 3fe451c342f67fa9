"""The paper's transfer experiment: fine-tune trained models on an unseen task.

    python -m experiments.transfer --from RUN_DIR [--from RUN_DIR ...] --task push-wall [--epochs 10]
        [--seeds 5] [--set field=value ...] [--native-episodes N] [--out DIR] [--overwrite] [--debug]

Builds the target task set's trainer (its own preset, 50 goal variations for
the transfer tasks) with the source runs' network shapes, copies every
weight whose path and shape match from a source (the inference network, the
policy and the encoder but for its task one-hot layer: `ate_jax.transfer`),
fine-tunes with TE-PPO for --epochs iterations and evaluates in MJX (and
natively with --native-episodes). Every source's seeds train as one vmapped
call: a latency-bound MJX step costs about the same for two sources as for
one. The sources must share their network fields. Writes, per source,
OUT/<task>-from-<source algo>/ (with -s<seed> where two sources share an
algorithm): table.md and table.json (with the paper's number, which is indexed
by the source model's algorithm), transfer.json (which leaves were copied) and
a run folder per seed. Default OUT: results/transfer.
"""

from __future__ import annotations

from envs.xla_flags import set_mjx_cpu_flags

set_mjx_cpu_flags()

import argparse  # noqa: E402
import json  # noqa: E402
import shutil  # noqa: E402
import sys  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

from ate_jax import config as cfg  # noqa: E402
from ate_jax.cli import OneLineParser, UsageError, enable_program_caches, number, report  # noqa: E402
from ate_jax.stopping import EXIT_OK, StopControl, run_interruptible  # noqa: E402
from envs import registry  # noqa: E402

# fields that shape or parameterise the networks: taken from the source so its weights mean the same
NETWORK_FIELDS = (
    "latent_length",
    "enc_hidden_sizes",
    "inf_hidden_sizes",
    "pol_hidden_sizes",
    "hidden_nonlinearity",
    "inference_window",
    "learn_encoder_std",
    "embedding_max_std",
    "embedding_min_std",
    "policy_min_std",
    "policy_max_std",
    "inference_min_std",
    "inference_std",
)
FINE_TUNE_ALGO = "te-ppo"  # the paper fine-tunes both source models with TE-PPO


def parse_args(argv=None) -> argparse.Namespace:
    p = OneLineParser(
        prog="python -m experiments.transfer", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument(
        "--from",
        dest="sources",
        action="append",
        required=True,
        metavar="RUN_DIR",
        help="a trained source run (experiments.train or a sweep member); repeat it to fine-tune several at once",
    )
    p.add_argument("--task", required=True, help=f"the target env: {', '.join(registry.env_names())}")
    p.add_argument("--epochs", type=number(int), default=10, help="fine-tuning iterations (default 10, as the paper)")
    p.add_argument("--seeds", type=number(int), default=5, help="seeds 0..N-1, vmapped (default 5)")
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="override a target config field (not the network fields, which come from the source)",
    )
    p.add_argument(
        "--native-episodes",
        type=number(int, strict=False),
        default=0,
        metavar="N",
        help="also evaluate each seed in native metaworld, N episodes per task id (default 0: MJX only)",
    )
    p.add_argument(
        "--out",
        default="results/transfer",
        help="results folder, one <task>-from-<algo> per source (default results/transfer)",
    )
    p.add_argument("--overwrite", action="store_true", help="replace a source's existing non-empty results folder")
    p.add_argument("--debug", action="store_true", help="tracebacks on errors")
    return p.parse_args(argv)


def target_config(source: cfg.Config, task: str, epochs: int, overrides: list[str]) -> cfg.Config:
    """The target's preset (TE-PPO) with the source's network fields, `epochs` iterations and overrides."""
    base = cfg.preset(f"{task}/{FINE_TUNE_ALGO}") if cfg.has_preset(task) else cfg.Config(env=task, algo=FINE_TUNE_ALGO)
    changes = {name: getattr(source, name) for name in NETWORK_FIELDS}
    for item in overrides:
        name, sep, text = item.partition("=")
        name = name.strip()
        if not sep:
            raise UsageError(f"--set {item!r}: expected FIELD=VALUE")
        if name in NETWORK_FIELDS or name in ("env", "algo"):
            raise UsageError(f"--set {name}: fixed by the source run / the experiment")
        changes[name] = cfg.parse_value(name, text.strip())
    return base.replace(**changes, n_epochs=epochs)


@dataclass(frozen=True)
class Source:
    run: Path
    trainer: Any
    params: Any
    seed: int
    folder: str  # OUT/<folder>: this source's results


def network_fields(config: cfg.Config) -> dict:
    return {name: getattr(config, name) for name in NETWORK_FIELDS}


def check_shared_networks(runs: list[Path], configs: list[cfg.Config]) -> None:
    """Sources fine-tuned as one vmapped call must agree on every network field."""
    first = network_fields(configs[0])
    for run, config in zip(runs[1:], configs[1:]):
        for name, value in network_fields(config).items():
            if value != first[name]:
                raise UsageError(
                    f"--from {run}: {name}={value!r}, the first source's {first[name]!r}: "
                    "sources fine-tuned together must share their network fields (run them one call each)"
                )


def source_folders(task: str, runs: list[Path], algos: list[str], seeds: list[int]) -> list[str]:
    """<task>-from-<algo>, with -s<seed> where two sources share an algorithm."""
    shared = len(set(algos)) < len(algos)
    folders = [f"{task}-from-{a}" + (f"-s{s}" if shared else "") for a, s in zip(algos, seeds)]
    for i, folder in enumerate(folders):
        if folder in folders[:i]:
            j = folders.index(folder)
            raise UsageError(f"--from {runs[i]}: same algorithm and seed as --from {runs[j]} ({folder})")
    return folders


def plan(args):
    """(sources, target trainer, groups, out) after every check."""
    from ate_jax import sweep
    from ate_jax.train import make_trainer
    from envs.registry import build_env
    from experiments.analyze import load_run

    registry.check_env_name(args.task)
    runs = [Path(r) for r in args.sources]
    loaded = [load_run(run, "--from") for run in runs]
    configs = [trainer.config for trainer, _, _ in loaded]
    check_shared_networks(runs, configs)
    folders = source_folders(args.task, runs, [c.algo for c in configs], [seed for _, _, seed in loaded])
    sources = [Source(r, t, p, s, f) for r, (t, p, s), f in zip(runs, loaded, folders)]
    config = target_config(configs[0], args.task, args.epochs, args.overrides)
    env = build_env(config)
    src_env = sources[0].trainer.base_env
    if (env.obs_size, env.action_size) != (src_env.obs_size, src_env.action_size):
        raise UsageError(
            f"--task {args.task}: obs / action sizes {env.obs_size} / {env.action_size}, the source's {src_env.obs_size} / {src_env.action_size}: nothing to transfer"
        )
    trainer = make_trainer(config, env)
    members = tuple(sweep.Member(s) for s in range(args.seeds))
    groups = [sweep.Group(FINE_TUNE_ALGO, config, (), members, folder=src.folder) for src in sources]
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out}: exists and is not a folder")
    for src in sources:
        folder = out / src.folder
        if folder.is_dir() and any(folder.iterdir()) and not args.overwrite:
            raise UsageError(f"--out {out}: {src.folder} exists and is not empty (pass --overwrite to replace it)")
    return sources, trainer, groups, out


def table(task: str, source_algo: str, summaries: list[dict], native: dict[int, dict]) -> dict:
    from ate_jax.sweep import PAPER_TRANSFER, _mean_std

    ok = [s for s in summaries if s["eval"] is not None]
    return {
        "task": task,
        "source_algo": source_algo,
        "fine_tune_algo": FINE_TUNE_ALGO,
        "seeds": len(summaries),
        "failed_seeds": [s["seed"] for s in summaries if s["eval"] is None],
        "eval_return_det": _mean_std([s["eval_return_mean"] for s in ok]),
        "eval_success_det": _mean_std([s["eval_success_mean"] for s in ok]),
        "train_return_last": _mean_std([s["train_return_mean"] for s in summaries]),
        "native_success": _mean_std([n["success_mean"] for n in native.values()]) if native else None,
        "native_return": _mean_std([n["return_mean"] for n in native.values()]) if native else None,
        "paper_return": PAPER_TRANSFER.get(task, {}).get(source_algo),
    }


def table_markdown(t: dict, command: str) -> str:
    f = lambda m: "-" if not m or m["mean"] is None else f"{m['mean']:.2f} +- {m['std']:.2f}"
    paper = f"{t['paper_return'][0]} +- {t['paper_return'][1]}" if t["paper_return"] else "-"
    lines = [
        f"# Transfer to {t['task']}: {t['source_algo']} source, fine-tuned with {t['fine_tune_algo']}",
        "",
        f"Command: `{command}`",
        "",
        "| task | source | seeds | MJX eval return (det.) | MJX eval success (det.) | last train-batch return | native return | native success | paper return |",
        "|---|---|---|---|---|---|---|---|---|",
        f"| {t['task']} | {t['source_algo']} | {t['seeds']} | {f(t['eval_return_det'])} | {f(t['eval_success_det'])} | {f(t['train_return_last'])} | "
        f"{f(t['native_return'])} | {f(t['native_success'])} | {paper} |",
    ]
    return "\n".join(lines) + "\n"


def run_transfer(args, sources, trainer, groups, out: Path, command: str, stop: StopControl, exports=None) -> int:
    import jax

    from ate_jax import sweep
    from ate_jax.transfer import transfer_params

    for src in sources:
        if (out / src.folder).is_dir():
            shutil.rmtree(out / src.folder)
        (out / src.folder).mkdir(parents=True)
    source_params = [jax.device_get(src.params) for src in sources]
    reports = {}

    def prepare(i, state):
        k = i // args.seeds  # members: the first source's seeds, then the next source's
        params, reports[k] = transfer_params(source_params[k], state.params)
        return state.replace(params=params)

    summaries, stopped = sweep.run_groups(
        groups,
        [trainer] * len(groups),
        trainer,
        out,
        f"[transfer {args.task}] ",
        stop=stop,
        prepare=prepare,
        exports=exports,
    )
    if stopped is not None:
        print(f"stopped ({stopped}); the transfer experiment has no --resume: run it again", file=sys.stderr)
        return stop.exit_code()
    for k, src in enumerate(sources):
        write_source_results(args, src, reports[k], summaries[k * args.seeds : (k + 1) * args.seeds], out, command)
    return EXIT_OK


def write_source_results(args, src: Source, rep, summaries: list[dict], out: Path, command: str) -> None:
    """One source's transfer.json, native evaluation (with --native-episodes) and table."""
    folder = out / src.folder
    (folder / "transfer.json").write_text(
        json.dumps(
            {
                "source": str(src.run),
                "source_seed": src.seed,
                "copied": rep.copied,
                "kept": rep.kept,
                "unused": rep.unused,
            },
            indent=1,
        )
    )
    print(f"{src.folder}: {rep.summary()}")
    native = {}
    if args.native_episodes:
        from experiments import evaluate

        for s in summaries:
            code = evaluate.main(
                ["--run", s["run_dir"], "--backend", "native", "--episodes", str(args.native_episodes)]
            )
            if code == EXIT_OK:
                native[s["seed"]] = json.loads((Path(s["run_dir"]) / "eval-native.json").read_text())
    t = table(args.task, src.trainer.config.algo, summaries, native)
    (folder / "table.json").write_text(json.dumps({**t, "command": command}, indent=1))
    (folder / "table.md").write_text(table_markdown(t, command))
    print((folder / "table.md").read_text())


def main(argv=None) -> int:
    args = parse_args(argv)
    try:
        sources, trainer, groups, out = plan(args)
    except ValueError as e:  # UsageError, ConfigError and CheckpointError are ValueErrors
        return report(e, args.debug)
    command = "python -m experiments.transfer " + " ".join(sys.argv[1:] if argv is None else argv)
    exports = enable_program_caches(out.absolute())
    stop = StopControl()
    return run_interruptible(lambda: run_transfer(args, sources, trainer, groups, out, command, stop, exports), stop)


if __name__ == "__main__":
    sys.exit(main())
