"""Train TE-PPO or ATE-PPO on one env and write a run folder.

    python -m experiments.train --env pointmass --algo ate-ppo --seed 0 \
        [--total-steps N] [--out DIR] [--set field=value ...]

The run folder (default runs/<env>-<algo>-s<seed>-<time>/) receives
config.json, metrics.csv, TensorBoard events (tb/), an orbax checkpoint of the
whole train state (checkpoints/), learning_curve.png and summary.json.
"""
from __future__ import annotations

from envs.xla_flags import set_mjx_cpu_flags

set_mjx_cpu_flags()  # before jax starts (MJX on CPU)

import argparse  # noqa: E402
import json
import shutil
import sys
import time
import traceback
from pathlib import Path

from ate_jax import config as cfg
from ate_jax.checkpoint import CheckpointError
from envs import registry

EPILOG_FIELDS = "\n".join(f"  {name:24s} {cfg.field_doc(name)} (default {cfg.FIELDS[name].default})" for name in cfg.FIELDS if name not in ("env", "algo"))


class UsageError(ValueError):
    """Bad command-line input; reported as one line, exit code 2."""


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        prog="python -m experiments.train",
        description="Train TE-PPO / ATE-PPO (paper presets) and write a run folder.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="--set fields (names as the paper tables' argument_name):\n" + EPILOG_FIELDS,
    )
    p.add_argument("--env", default="pointmass", help=f"environment: {', '.join(registry.env_names())} (default pointmass)")
    p.add_argument("--algo", default="ate-ppo", help="te-ppo or ate-ppo (default ate-ppo)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--total-steps", type=int, default=None, help="env steps to train; sets n_epochs = total_steps // batch_size (default: the preset's n_epochs)")
    p.add_argument("--out", default=None, help="run folder (default runs/<env>-<algo>-s<seed>-<time>)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing non-empty --out folder")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="FIELD=VALUE", help="override a config field (repeatable); see the list below")
    p.add_argument("--env-option", dest="env_options", action="append", default=[], metavar="KEY=VALUE", help="an option of the env itself, e.g. n_variations=50 (repeatable; same as --set env_options=...)")
    p.add_argument("--reference-mode", action="store_true", help="the authors' code variants (same as --set reference_mode=true)")
    p.add_argument("--checkpoint-every", type=int, default=None, help="iterations between checkpoints (default: every 10 chunks); one is always written at the end")
    p.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    return p.parse_args(argv)


def build_config(args: argparse.Namespace) -> cfg.Config:
    """Preset for (env, algo) + overrides; raises UsageError / ConfigError before any tracing."""
    registry.check_env_name(args.env)
    if args.algo not in cfg.ALGOS:
        raise UsageError(f"unknown algo {args.algo!r}: expected one of {', '.join(cfg.ALGOS)}")
    config = cfg.preset(f"{args.env}/{args.algo}") if cfg.has_preset(args.env) else cfg.Config(env=args.env, algo=args.algo)
    changes = {}
    for item in args.overrides:
        name, sep, text = item.partition("=")
        if not sep:
            raise UsageError(f"--set {item!r}: expected FIELD=VALUE")
        name = name.strip()
        if name in ("env", "algo"):
            raise UsageError(f"--set {name}: use --{name} instead")
        changes[name] = cfg.parse_value(name, text.strip())
    if args.reference_mode:
        changes["reference_mode"] = True
    if args.env_options:
        changes["env_options"] = ",".join(filter(None, [changes.get("env_options", config.env_options), *args.env_options]))
    config = config.replace(**changes)
    if args.total_steps is not None:
        if args.total_steps < config.batch_size:
            raise UsageError(f"--total-steps {args.total_steps}: must be at least batch_size={config.batch_size}")
        config = config.replace(n_epochs=args.total_steps // config.batch_size)
    if args.seed < 0:
        raise UsageError(f"--seed {args.seed}: must be >= 0")
    if args.checkpoint_every is not None and args.checkpoint_every <= 0:
        raise UsageError(f"--checkpoint-every {args.checkpoint_every}: must be > 0")
    return config


def build_env(config: cfg.Config):
    """The env named by the config with its `env_options`, in the config's variant where the env has variants."""
    options = registry.parse_options(config.env, config.env_options)
    if "variant" in registry.env_fields(config.env):
        options.setdefault("variant", cfg.resolve(config).env_variant)
    return registry.make(config.env, **options)


def prepare_run_dir(args: argparse.Namespace) -> Path:
    if args.out is None:
        stamp = time.strftime("%Y%m%d-%H%M%S")
        out = Path("runs") / f"{args.env}-{args.algo}-s{args.seed}-{stamp}"
    else:
        out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out}: exists and is not a folder")
    if out.is_dir() and any(out.iterdir()):
        if not args.overwrite:
            raise UsageError(f"--out {out}: exists and is not empty (pass --overwrite to replace it)")
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    return out


def main(argv=None) -> int:
    args = parse_args(argv)
    try:
        config = build_config(args)
        env = build_env(config)
        from ate_jax.train import make_trainer  # imports jax: after the cheap checks

        trainer = make_trainer(config, env)
        out = prepare_run_dir(args)
    except (UsageError, cfg.ConfigError, CheckpointError, ValueError) as e:
        if args.debug:
            traceback.print_exc()
        print(f"error: {e}", file=sys.stderr)
        return 2
    from ate_jax.runner import run_training

    summary = run_training(trainer, seed=args.seed, out=out, checkpoint_every=args.checkpoint_every)
    print(json.dumps({k: summary[k] for k in ("run_dir", "env_steps", "wall_s", "eval_return_mean", "eval_success_mean")}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
