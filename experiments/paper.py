"""The paper's tables in one command: the sweep of each env, collected into results/paper.md.

    python -m experiments.paper [--envs pointmass,navigation] [--seeds 5] [--protocol paper] [--out results]

Runs `experiments.sweep --env <env> --out <out>/<env>-<protocol>` for each env
(replacing earlier results) and writes <out>/paper.md: every table.md and its figures.
MT5 (`--envs ...,mt5`) needs a GPU.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from envs import registry
from experiments import sweep


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m experiments.paper", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--envs", default="pointmass,navigation", help="comma-separated envs (default pointmass,navigation)")
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--protocol", default="paper", choices=("paper", "matched"))
    p.add_argument("--out", default="results", help="results root (default results/)")
    args, rest = p.parse_known_args(argv)
    envs = [e for e in args.envs.split(",") if e]
    for e in envs:
        if e not in registry.env_names():
            print(f"error: unknown env {e!r}: expected one of {', '.join(registry.env_names())}", file=sys.stderr)
            return 2
    root = Path(args.out)
    sections = ["# The paper's experiments, reproduced", ""]
    for e in envs:
        out = root / f"{e}-{args.protocol}"
        code = sweep.main(
            [
                "--env",
                e,
                "--seeds",
                str(args.seeds),
                "--protocol",
                args.protocol,
                "--out",
                str(out),
                "--overwrite",
                *rest,
            ]
        )
        if code:
            return code
        sections += [(out / "table.md").read_text().replace("\n# ", "\n## ", 1).replace("# ", "## ", 1), ""]
        for fig in ("learning_curves.png", "trajectories.png", "importance.png"):
            if (out / fig).is_file():
                sections.append(f"![{e} {fig}]({out.name}/{fig})")
        sections.append("")
    root.mkdir(parents=True, exist_ok=True)
    (root / "paper.md").write_text("\n".join(sections))
    print(f"wrote {root / 'paper.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
