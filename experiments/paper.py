"""The paper's experiments and the tuned protocol's in one command, collected into results/paper.md.

    python -m experiments.paper [--envs pointmass,navigation] [--protocols paper,tuned] [--seeds N] [--out results]
    python -m experiments.paper --collect     # results/paper.md from the folders already there, nothing trained

Each experiment is a sweep (`experiments.sweep --env <env> --protocol <protocol> --out <out>/<name>`, replacing
earlier results) and the comparison of its two algorithms (`experiments.compare --sweep`: bootstrap intervals,
Welch, Fisher and log-rank tests, the exploration measures, first-discovery curves). paper.md gathers each
experiment's table.md, comparison.md and figures, in the order of EXPERIMENTS. MT5 (`--envs ...,mt5`) needs a GPU.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

from ate_jax.cli import OneLineParser, UsageError, report
from envs import registry
from experiments import compare, sweep


@dataclass(frozen=True)
class Experiment:
    env: str
    protocol: str
    seeds: int  # the statistics the question needs (README "Results"); --seeds replaces it
    name: str  # its folder under --out
    title: str
    sets: tuple[str, ...] = ()  # further `--set field=value` of its sweep


EXPERIMENTS = (
    Experiment("pointmass", "paper", 5, "pointmass-paper", "PointMass, sparse reward (the paper's), paper protocol"),
    Experiment(
        "pointmass",
        "paper",
        5,
        "pointmass-dense-paper",
        "PointMass, dense reward (the reference code's), paper protocol",
        ("env_variant=reference",),
    ),
    Experiment("navigation", "paper", 5, "navigation-paper", "navigation, paper protocol"),
    Experiment("mt5", "gpu", 3, "mt5-paper", "MT5, paper protocol (GPU presets)"),
    Experiment("pointmass", "tuned", 20, "pointmass-sparse-tuned", "PointMass, sparse reward, tuned protocol"),
    Experiment(
        "pointmass",
        "tuned",
        10,
        "pointmass-dense-tuned",
        "PointMass, dense reward (the reference code's), tuned protocol",
        ("env_variant=reference",),
    ),
    Experiment("navigation", "tuned", 10, "navigation-tuned", "navigation, tuned protocol"),
)
PROTOCOLS = tuple(dict.fromkeys(e.protocol for e in EXPERIMENTS))
FIGURES = ("learning_curves.png", "trajectories.png", "importance.png", "discovery.png", "diagnostics.png")


def parse_args(argv=None) -> tuple[argparse.Namespace, list[str]]:
    p = OneLineParser(
        prog="python -m experiments.paper", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--envs", default="pointmass,navigation", help="comma-separated envs (default pointmass,navigation)")
    p.add_argument("--protocols", default="paper,tuned", help="comma-separated, of paper (gpu for MT5), tuned")
    p.add_argument("--seeds", type=int, default=None, help="seeds per algorithm (default: each experiment's own)")
    p.add_argument("--out", default="results", help="results root (default results/)")
    p.add_argument("--collect", action="store_true", help="only write paper.md from the experiments' folders")
    p.add_argument("--debug", action="store_true")
    args, rest = p.parse_known_args(argv)
    envs = [e for e in args.envs.split(",") if e]
    protocols = [q for q in args.protocols.split(",") if q]
    for e in envs:
        registry.check_env_name(e)
    for q in protocols:
        if q not in PROTOCOLS:
            raise UsageError(f"--protocols: unknown protocol {q!r}: expected some of {', '.join(PROTOCOLS)}")
    if args.seeds is not None and args.seeds < 2:
        raise UsageError(f"--seeds {args.seeds}: the tests need at least 2 seeds per algorithm")
    # MT5's paper protocol is its GPU preset (the paper's batches, several per rollout)
    args.experiments = [
        e
        for e in EXPERIMENTS
        if e.env in envs and (e.protocol in protocols or (e.protocol == "gpu" and "paper" in protocols))
    ]
    return args, rest


def run(experiment: Experiment, root: Path, seeds: int | None, rest: list[str]) -> int:
    """The experiment's sweep, then its comparison; the exit code of the first that fails."""
    out = root / experiment.name
    argv = ["--env", experiment.env, "--seeds", str(seeds or experiment.seeds), "--protocol", experiment.protocol]
    argv += [a for s in experiment.sets for a in ("--set", s)]
    code = sweep.main([*argv, "--out", str(out), "--overwrite", *rest])
    return code or compare.main(["--sweep", str(out)])


def section(experiment: Experiment, root: Path) -> list[str]:
    """paper.md's section of one experiment: its tables, two heading levels down, and its figures."""
    out = root / experiment.name
    lines = [f"## {experiment.title}", ""]
    tables = [out / name for name in ("table.md", "comparison.md") if (out / name).is_file()]
    if not tables:
        return lines + [f"Not run yet: `python -m experiments.paper --envs {experiment.env}`.", ""]
    for table in tables:
        text = table.read_text().strip()
        lines += [("##" + text if text.startswith("#") else text).replace("\n#", "\n###"), ""]
    lines += [f"![{experiment.name} {fig}]({experiment.name}/{fig})" for fig in FIGURES if (out / fig).is_file()]
    return lines + [""]


def main(argv=None) -> int:
    try:
        args, rest = parse_args(argv)
    except ValueError as e:  # UsageError, or an unknown env
        return report(e, "--debug" in (argv or sys.argv))
    root = Path(args.out)
    if not args.collect:
        for experiment in args.experiments:
            code = run(experiment, root, args.seeds, rest)
            if code:
                return code
    sections = ["# The paper's experiments and the tuned protocol's, reproduced", ""]
    for experiment in args.experiments:
        sections += section(experiment, root)
    root.mkdir(parents=True, exist_ok=True)
    (root / "paper.md").write_text("\n".join(sections))
    print(f"wrote {root / 'paper.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
