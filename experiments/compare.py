"""TE-PPO against ATE-PPO over a sweep's seeds: per-task tables with tests, learning curves, diagnostics.

    python -m experiments.compare --sweep results/mt5-paper [--paper-success te-ppo=0.20,ate-ppo=0.41]
    python -m experiments.compare --ablation DIR --against V1[,V2] [--out FILE.md]
    python -m experiments.compare --transfer DIR [--out FILE.md]
    python -m experiments.compare --pool SWEEP,SWEEP[,...] --out FILE.md
    python -m experiments.compare --versus SWEEP_A,SWEEP_B --out FILE.md
    python -m experiments.compare --effects COMPARED,COMPARED[,...] --out FILE.md [--paper-success te-ppo=0.20,ate-ppo=0.41]

Reads every member folder <algo>/s<seed>/ of the sweep: metrics.csv (the per-iteration log) and the
evaluations that `experiments.evaluate` wrote there (eval-<backend>[-stochastic].json; the training's
own MJX evaluation in summary.json where no eval-mjx file is). Writes into the sweep folder:
comparison.md and comparison.json (per task and overall: mean over seeds with a 95 % bootstrap
interval of each algorithm, Welch's test over seeds, Fisher's exact test over the pooled episodes of
a stochastic evaluation, and MJX minus native success), evaluations.json (every evaluation read),
task_curves.png (training-batch success per task, mean +- std over seeds) and diagnostics.png
(mutual information, policy entropy, encoder std, the adversary's clip fraction, KL, inference
log-likelihood per iteration). Its ratio section gives per seed the largest PPO ratio mean each player
logged and, where the members have `experiments.analyze --saturation`'s saturation.json, how many ratios a
small latent step puts beyond the clip at the reset states (`ate_jax.analysis.latent_step_ratios`).

--ablation DIR: DIR holds one sweep per variant (DIR/<variant>/<algo>/s<seed>/, as `experiments.sweep --out
DIR/<variant>` writes); the table gives each variant's deterministic evaluation return with its 95 % bootstrap
interval, Welch's test against each --against variant, success, and the last iteration's MI, policy entropy,
share of actions clipped, encoder std and adversary clip fraction (mean over seeds).

--transfer DIR: DIR holds experiments.transfer's folders, <task>-from-<source algo>/te-ppo/s<seed>/; the table gives,
per task and source, the fine-tuned seeds' native return and success (deterministic and stochastic, from
eval-native[-stochastic].json), the last training batch's MJX return, the MJX evaluation where the run wrote one,
the paper's return, and Welch's test of the two sources' native returns over the fine-tuning seeds.

--pool SWEEP,SWEEP,...: sweeps already compared (each folder's comparison.json and evaluations.json, as --sweep
writes them; results/<sweep> holds them) taken together: per task and mode, every run's native success of all the
sweeps (mean with a 95 % bootstrap interval, Welch's test over the runs, Fisher's over the pooled episodes),
each sweep's mean beside it, and the diagnostics' last values over all runs. It names the seeds that recur in
several sweeps: the same seed under another float rounding is not an independent run, so its p-values are
optimistic.

--versus SWEEP_A,SWEEP_B: two compared sweeps of the same env (two protocols on the same seeds, say): each
algorithm's native success in A against the same algorithm's in B, per task and mode (Welch's test over the
seeds, Fisher's over the pooled episodes), and the ratio rows both sweeps have, per algorithm.

--effects COMPARED,...: compared sweeps (folders with comparison.json) or --pool tables (their .json): for each, per
evaluation, the mean success over tasks as ATE-PPO minus TE-PPO with Welch's 95 % interval over the seeds, the
range of effects the seeds leave open ("not significant" says only that 0 is inside it). With --paper-success,
native rows say whether the paper's difference lies inside the interval or beyond it.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

import numpy as np

from ate_jax import stats
from ate_jax.cli import OneLineParser, UsageError, report
from experiments.evaluate import eval_file_name

ALGOS = ("te-ppo", "ate-ppo")
MODES = ("deterministic", "stochastic")
DIAGNOSTICS = (
    ("mutual_information", "task-latent MI (nats)"),
    ("policy_entropy", "policy entropy"),
    ("action_clipped", "sampled actions beyond the clip"),
    ("encoder_std", "encoder std"),
    ("adversary/surrogate/clip_fraction", "adversary clip fraction"),
    ("kl", "protagonist KL"),
    ("inference_loglik", "inference log-likelihood"),
    ("exploration/coverage/mean", "arena cells visited per iteration"),  # planar envs only
    ("exploration/coverage_so_far/mean", "arena cells visited so far"),
    ("exploration/closest_goal_distance/mean", "closest approach to the goal"),
)


def parse_args(argv=None) -> argparse.Namespace:
    p = OneLineParser(
        prog="python -m experiments.compare", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    which = p.add_mutually_exclusive_group(required=True)
    which.add_argument("--sweep", help="a sweep folder with te-ppo/s*/ and ate-ppo/s*/ members")
    which.add_argument(
        "--transfer", metavar="DIR", help="experiments.transfer's output folder (DIR/<task>-from-<algo>/te-ppo/s*/)"
    )
    which.add_argument(
        "--pool",
        metavar="SWEEP,SWEEP",
        help="compared sweeps (folders with comparison.json and evaluations.json) taken together; needs --out",
    )
    which.add_argument(
        "--versus",
        metavar="SWEEP,SWEEP",
        help="two compared sweeps: each algorithm of the first against the same algorithm of the second; needs --out",
    )
    which.add_argument(
        "--effects",
        metavar="COMPARED,COMPARED",
        help="compared sweeps (folders with comparison.json) or --pool tables (.json): each one's success difference ATE-PPO - TE-PPO with Welch's 95 %% interval; needs --out",
    )
    which.add_argument(
        "--ablation",
        metavar="DIR",
        help="a folder of sweeps, one variant each (DIR/<variant>/<algo>/s*/): a table of every variant against --against",
    )
    p.add_argument(
        "--against",
        default="",
        metavar="V1,V2",
        help="--ablation: the variants every other one is tested against (Welch over seeds)",
    )
    p.add_argument(
        "--out",
        default=None,
        help="--ablation / --transfer / --pool / --versus / --effects: the table's Markdown file (default DIR/ablation.md or DIR/table.md; --pool, --versus, --effects: required; JSON beside it)",
    )
    p.add_argument(
        "--paper-success",
        default="",
        metavar="ALGO=X,...",
        help="the paper's success figure per algorithm, for the table",
    )
    p.add_argument("--debug", action="store_true")
    return p.parse_args(argv)


def paper_success(given: str) -> dict[str, float]:
    """--paper-success ALGO=X,... as {algo: X}."""
    try:
        return {k: float(v) for k, v in (item.split("=") for item in given.split(",") if item)}
    except ValueError:
        raise UsageError(f"--paper-success {given}: give ALGO=X,... (e.g. te-ppo=0.20,ate-ppo=0.41)") from None


def members(sweep: Path) -> dict[str, list[Path]]:
    found = {algo: sorted(sweep.glob(f"{algo}/s*"), key=lambda p: int(p.name[1:])) for algo in ALGOS}
    if not all(found.values()):
        raise UsageError(f"--sweep {sweep}: needs te-ppo/s<seed>/ and ate-ppo/s<seed>/ member folders")
    return found


def read_metrics(run: Path) -> dict[str, np.ndarray]:
    with open(run / "metrics.csv") as f:
        rows = list(csv.DictReader(f))
    return {k: np.array([float(r[k]) if r[k] not in ("", "nan") else np.nan for r in rows]) for k in rows[0]}


def read_evaluations(run: Path) -> dict[str, dict[str, dict]]:
    """backend -> mode -> the evaluation's JSON (per_task, episodes, ...)."""
    out: dict[str, dict[str, dict]] = {}
    for backend in ("native", "mjx"):
        for mode in MODES:
            f = run / eval_file_name(backend, mode == "stochastic")
            if f.exists():
                out.setdefault(backend, {})[mode] = json.loads(f.read_text())
    if "mjx" not in out and (run / "summary.json").exists():
        ev = json.loads((run / "summary.json").read_text())["eval"]
        episodes = json.loads((run / "config.json").read_text())["config"][
            "eval_episodes"
        ]  # summaries before "episodes"
        out["mjx"] = {
            mode: {"episodes": episodes, **ev[mode], "source": "summary.json"} for mode in MODES if mode in ev
        }
    return out


def _success(evaluation: dict, task: str | None) -> float:
    return evaluation["success_mean"] if task is None else evaluation["per_task"][task]["success"]


def compare_cell(evals: dict[str, list[dict]], task: str | None, mode: str, backend: str) -> dict | None:
    """One (task, mode, backend) comparison of the two algorithms, or None where a member lacks it."""
    per_algo = {}
    for algo in ALGOS:
        rows = [e.get(backend, {}).get(mode) for e in evals[algo]]
        if any(r is None for r in rows):
            return None
        per_algo[algo] = rows
    values = {algo: [_success(r, task) for r in rows] for algo, rows in per_algo.items()}
    cell = {algo: stats.as_dict(stats.summarize(v)) | {"per_seed": v} for algo, v in values.items()}
    cell["welch_p"] = stats.welch_p(values["te-ppo"], values["ate-ppo"])
    if mode == "stochastic":
        n_tasks = 1 if task is not None else len(per_algo["te-ppo"][0]["per_task"])
        counts = {
            algo: (round(sum(v) * rows[0]["episodes"] * n_tasks), len(v) * rows[0]["episodes"] * n_tasks)
            for (algo, v), rows in zip(values.items(), per_algo.values())
        }
        cell["fisher_p"] = stats.fisher_p(*counts["te-ppo"], *counts["ate-ppo"])
        cell["pooled"] = {algo: {"successes": c[0], "episodes": c[1]} for algo, c in counts.items()}
    return cell


def comparison(evals: dict[str, list[dict]], tasks: list[str]) -> dict:
    out = {}
    for backend in ("native", "mjx"):
        for mode in MODES:
            cells = {
                name: compare_cell(evals, task, mode, backend)
                for name, task in [(t, t) for t in tasks] + [("mean", None)]
            }
            if all(c is not None for c in cells.values()):
                out.setdefault(backend, {})[mode] = cells
    if "native" in out and "mjx" in out:
        gaps = {}
        for mode in [m for m in MODES if m in out["native"] and m in out["mjx"]]:  # a set would order by hash
            gaps[mode] = {
                name: {
                    algo: out["mjx"][mode][name][algo]["mean"] - out["native"][mode][name][algo]["mean"]
                    for algo in ALGOS
                }
                for name in out["native"][mode]
            }
        out["mjx_minus_native"] = gaps
    return out


def markdown(
    comp: dict,
    tasks: list[str],
    seeds: dict[str, int],
    episodes: dict,
    paper: dict[str, float],
    sweep: Path,
    found: dict,
    diag: dict,
    returns: dict,
    ratios: dict,
) -> str:
    lines = [f"# TE-PPO against ATE-PPO: {sweep.name}", ""]
    lines.append(
        f"Success over {seeds['te-ppo']} TE-PPO and {seeds['ate-ppo']} ATE-PPO seeds: mean over seeds with a 95 % bootstrap interval "
        "[low, high]; Welch's t-test over the per-seed success rates, and for stochastic evaluations Fisher's exact test over the "
        "pooled episodes (which treats episodes of one seed as independent: read it beside Welch's). 'not significant' at p >= 0.05."
    )
    if paper:
        lines += ["", "The paper's MT5 success: " + ", ".join(f"{a} {v:.2f}" for a, v in paper.items()) + "."]
    if returns:
        lines += [
            "",
            "## Return (the trainer's deterministic evaluation)",
            "",
            "| TE-PPO | ATE-PPO | Welch |",
            "|---|---|---|",
        ]
        lines.append(
            f"| {_fmt(returns['te-ppo'])} | {_fmt(returns['ate-ppo'])} | {stats.verdict(returns['welch_p'])} |"
        )
    for backend, modes in comp.items():
        if backend == "mjx_minus_native":
            continue
        for mode, cells in modes.items():
            n = episodes[(backend, mode)]
            count = f"{n[0]}" if len(n) == 1 else f"{n[0]} to {n[-1]}"
            where = (
                "the trainer's evaluation in the JAX env (MJX for Meta-World)"
                if backend == "mjx"
                else "native metaworld"
            )
            noun = "episode" if n == [1] else "episodes"
            lines += ["", f"## Success: {where}, {mode} ({count} {noun} per task and seed)", ""]
            lines += success_table(cells, mode)
    if "mjx_minus_native" in comp:
        for mode, cells in comp["mjx_minus_native"].items():
            lines += ["", f"## MJX minus native success, {mode}", "", "| task | TE-PPO | ATE-PPO |", "|---|---|---|"]
            lines += [f"| {name} | {g['te-ppo']:+.2f} | {g['ate-ppo']:+.2f} |" for name, g in cells.items()]
    lines += [
        "",
        "## First discovery",
        "",
        "The first training batch with a success, per (seed, task); never found counts as censored at the end.",
        "",
    ]
    lines += [
        "| algorithm | (seed, task) pairs found | median env steps to first success (found ones) |",
        "|---|---|---|",
    ]
    for algo in ALGOS:
        f = found[algo]
        hits = [t for t, e in zip(f["env_steps"], f["found"]) if e]
        lines.append(
            f"| {algo} | {sum(f['found'])} of {len(f['found'])} | {np.median(hits):,.0f} |"
            if hits
            else f"| {algo} | 0 of {len(f['found'])} | - |"
        )
    lines += ["", f"Log-rank test of the times to first success: {stats.verdict(found['logrank_p'])}."]
    lines += ["", "![share of (seed, task) pairs not yet solved](discovery.png)"]
    lines += [
        "",
        "## Diagnostics (mean over seeds, first and last logged iteration; Welch over the seeds' last values)",
        "",
        "| quantity | TE-PPO | ATE-PPO | Welch (last) |",
        "|---|---|---|---|",
    ]
    for key, label in DIAGNOSTICS:
        if all(key in diag[a] for a in ALGOS):
            last = [diag[a][key]["last_per_seed"] for a in ALGOS]
            lines.append(
                f"| {label} | "
                + " | ".join(f"{diag[a][key]['first']:.3g} -> {diag[a][key]['last']:.3g}" for a in ALGOS)
                + f" | {stats.verdict(stats.welch_p(*last))} |"
            )
    lines += ratio_markdown(ratios)
    lines += ["", "![success per task](task_curves.png)", "![diagnostics](diagnostics.png)", ""]
    return "\n".join(lines)


def success_table(cells: dict, mode: str, columns: list[str] = (), more=lambda cell: []) -> list[str]:
    """A success table's lines: per task (and the mean) both algorithms with Welch's test, Fisher's over the
    pooled episodes for a stochastic mode, then `columns` filled by `more(cell)`."""
    head = ["task", "TE-PPO", "ATE-PPO", "Welch", *(["Fisher (pooled)"] if mode == "stochastic" else []), *columns]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, c in cells.items():
        row = [name, _fmt(c["te-ppo"]), _fmt(c["ate-ppo"]), stats.verdict(c["welch_p"])]
        if mode == "stochastic":
            pooled = " vs ".join(f"{c['pooled'][a]['successes']}/{c['pooled'][a]['episodes']}" for a in ALGOS)
            row.append(f"{pooled}, {stats.verdict(c['fisher_p'])}")
        lines.append("| " + " | ".join([*row, *more(c)]) + " |")
    return lines


def _fmt(cell: dict) -> str:
    return f"{cell['mean']:.2f} [{cell['ci_low']:.2f}, {cell['ci_high']:.2f}]"


def plot(logs: dict[str, list[dict[str, np.ndarray]]], tasks: list[str], sweep: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def band(ax, algo, key):
        runs = [m for m in logs[algo] if key in m]
        if not runs:
            return
        n = min(len(m[key]) for m in runs)
        x = runs[0]["env_steps"][:n]
        y = np.stack([m[key][:n] for m in runs])
        mean, std = np.nanmean(y, axis=0), np.nanstd(y, axis=0)
        (line,) = ax.plot(x, mean, lw=1.6, label=f"{algo} ({len(runs)} seeds)")
        ax.fill_between(x, mean - std, mean + std, alpha=0.25, color=line.get_color())

    fig, axes = plt.subplots(1, len(tasks) + 1, figsize=(3.6 * (len(tasks) + 1), 3.4), squeeze=False)
    for ax, task in zip(axes[0], tasks + ["mean"]):
        for algo in ALGOS:
            band(ax, algo, f"train_success/{task}")
        ax.set(title=task, xlabel="env steps", ylim=(-0.02, 1.02))
    axes[0][0].set_ylabel("training-batch success")
    axes[0][0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(sweep / "task_curves.png", dpi=100)
    plt.close(fig)

    shown = [(key, label) for key, label in DIAGNOSTICS if any(key in m for runs in logs.values() for m in runs)]
    fig, axes = plt.subplots(2, (len(shown) + 1) // 2, figsize=(2 * len(shown), 6.5), squeeze=False)
    for ax in axes.flat[len(shown) :]:
        ax.set_visible(False)
    for ax, (key, label) in zip(axes.flat, shown):
        for algo in ALGOS:
            band(ax, algo, key)
        ax.set(title=label, xlabel="env steps")
    axes[0][0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(sweep / "diagnostics.png", dpi=100)
    plt.close(fig)


def undiscovered(env_steps: list[float], found: list[bool], grid: np.ndarray) -> np.ndarray:
    """The share of (seed, task) pairs with no training success yet at each env-step count of `grid`."""
    first = np.where(found, env_steps, np.inf)
    return (first[None, :] > grid[:, None]).mean(axis=1)


def plot_discovery(found: dict, sweep: Path) -> None:
    """discovery.png: per algorithm, the share of (seed, task) pairs not yet solved against env steps (the
    first-discovery survival curve; pairs never solved stay in it)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    end = max(max(found[a]["env_steps"]) for a in ALGOS)
    grid = np.linspace(0.0, end, 200)
    fig, ax = plt.subplots(figsize=(4.5, 3.4))
    for algo in ALGOS:
        ax.step(grid, undiscovered(found[algo]["env_steps"], found[algo]["found"], grid), where="post", label=algo)
    ax.set(xlabel="env steps", ylabel="(seed, task) pairs not yet solved", ylim=(-0.02, 1.02))
    ax.set_title(f"first success (log-rank {stats.verdict(found['logrank_p'])})", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(sweep / "discovery.png", dpi=100)
    plt.close(fig)


def deterministic_returns(runs_of: dict[str, list[Path]]) -> dict:
    """Each algorithm's per-seed deterministic evaluation return from the training's summary.json, and Welch's test."""
    values = {
        algo: [json.loads((r / "summary.json").read_text())["eval"]["deterministic"]["return_mean"] for r in runs]
        for algo, runs in runs_of.items()
        if all((r / "summary.json").exists() for r in runs)
    }
    if len(values) < 2:
        return {}
    out = {algo: stats.as_dict(stats.summarize(v)) | {"per_seed": v} for algo, v in values.items()}
    return out | {"welch_p": stats.welch_p(values["te-ppo"], values["ate-ppo"])}


def first_success(logs: dict[str, list[dict[str, np.ndarray]]], tasks: list[str]) -> dict:
    """Per algorithm, each (seed, task)'s first env-step count with a training-batch success (censored at
    the last logged count where none), and the log-rank test of the two algorithms' times."""
    out = {}
    for algo, runs in logs.items():
        times, events = [], []
        for m in runs:
            for task in tasks:
                hit = np.flatnonzero(m[f"train_success/{task}"] > 0)
                times.append(float(m["env_steps"][hit[0]] if hit.size else m["env_steps"][-1]))
                events.append(bool(hit.size))
        out[algo] = {"env_steps": times, "found": events, "fraction_found": float(np.mean(events))}
    a, b = out["te-ppo"], out["ate-ppo"]
    out["logrank_p"] = stats.logrank_p(a["env_steps"], a["found"], b["env_steps"], b["found"])
    return out


def diagnostics_summary(logs: dict[str, list[dict[str, np.ndarray]]]) -> dict:
    """First and last logged value of each diagnostic, mean over seeds."""
    out = {}
    for algo, runs in logs.items():
        out[algo] = {
            key: {
                "first": float(np.mean([m[key][0] for m in runs])),
                "last": float(np.mean([m[key][-1] for m in runs])),
                "last_per_seed": [float(m[key][-1]) for m in runs],
            }
            for key, _ in DIAGNOSTICS
            if all(key in m for m in runs)
        }
    return out


RATIO_MAXIMA = (
    ("protagonist/surrogate/ratio_mean", "largest protagonist ratio mean logged"),
    ("adversary/surrogate/ratio_mean", "largest adversary ratio mean logged"),
)
LATENT_STEP_SCORINGS = (("mean", "under the encoder mean"), ("reparameterized", "under the sampled latent"))


def largest_logged(logs: list[dict[str, np.ndarray]], key: str) -> list[float]:
    """Each run's largest logged value of `key`: how far it strayed at any point of training."""
    return [float(np.nanmax(m[key])) for m in logs]


def ratio_diagnostics(logs: dict[str, list[dict[str, np.ndarray]]], runs_of: dict[str, list[Path]]) -> dict:
    """How far PPO's likelihood ratio strays, per seed: the largest ratio mean each player logged (Welch over
    log10, for algorithms whose player ran), and where every member has `experiments.analyze --saturation`'s
    saturation.json, at the last checkpoint's reset states (mean over tasks) the share of ratios that a small
    latent step puts beyond the clip under either scoring and the action mass beyond the env's clip, and each
    player's Adam gradient scale (`experiments.analyze.adam_gradient_scale`)."""
    rows = {}
    for key, label in RATIO_MAXIMA:
        per_seed = {
            algo: largest_logged(runs, key)
            for algo, runs in logs.items()
            if all(key in m for m in runs) and min(largest_logged(runs, key)) > 0  # 0: the player never ran
        }
        if per_seed:
            rows[label] = {"per_seed": per_seed, "log10": True}
    saturation = {algo: [run / "saturation.json" for run in runs] for algo, runs in runs_of.items()}
    if all(f.exists() for files in saturation.values() for f in files):
        read = {algo: [json.loads(f.read_text()) for f in files] for algo, files in saturation.items()}
        if all("latent_step" in r for results in read.values() for r in results):
            shift = read["te-ppo"][0]["latent_step"]["shift_in_encoder_stds"]
            for scoring, how in LATENT_STEP_SCORINGS:
                rows[f"ratios beyond the clip after a {shift:g}-std latent step, scored {how}"] = {
                    "per_seed": {
                        algo: [float(np.mean(r["latent_step"][scoring]["outside_clip"])) for r in results]
                        for algo, results in read.items()
                    }
                }
        rows["action mass beyond the env's clip at the reset states"] = {
            "per_seed": {algo: [float(np.mean(r["mass_outside"])) for r in results] for algo, results in read.items()}
        }
        for player in ("protagonist", "adversary"):
            scales = {
                algo: [r["adam_gradient_scale"][player] for r in results]
                for algo, results in read.items()
                if all(r.get("adam_gradient_scale", {}).get(player, 0) > 0 for r in results)  # 0: never ran
            }
            if scales:
                rows[f"the {player}'s Adam gradient scale at the end (largest RMS gradient)"] = {
                    "per_seed": scales,
                    "log10": True,
                }
    return {label: with_welch(row) for label, row in rows.items()}


def ratio_welch_p(row: dict, a: list[float], b: list[float]) -> float:
    """Welch's p of two sets of a ratio row's values, over log10 where the row says so."""
    scale = np.log10 if row.get("log10") else np.asarray
    return stats.welch_p(list(scale(a)), list(scale(b)))


def ratio_test_text(row: dict) -> str:
    """A ratio row's Welch verdict as the tables print it."""
    return ("log10: " if row.get("log10") else "") + stats.verdict(row["welch_p"])


def with_welch(row: dict) -> dict:
    """A ratio row with Welch's test of its two algorithms' values (over log10 where the row says so), if both."""
    if len(row["per_seed"]) < 2:
        return row
    return row | {"welch_p": ratio_welch_p(row, *(row["per_seed"][x] for x in ALGOS))}


def ratio_markdown(rows: dict, pooled: bool = False) -> list[str]:
    """The ratio rows as a table: each seed's value, or pooled over sweeps the median [min, max] of the runs."""
    if not rows:
        return []
    how = "median [min, max] over runs" if pooled else "per seed"
    ranked = pooled and any("spearman_with_success" in row for row in rows.values())
    lines = [
        "",
        f"## The PPO ratio ({how}; the reset-state rows from `experiments.analyze --saturation`)",
        "",
        "| quantity | TE-PPO | ATE-PPO | Welch |"
        + (" Spearman with native success, ATE-PPO's runs |" if ranked else ""),
        "|---|---|---|---|" + ("---|" if ranked else ""),
    ]

    def cell(values: list[float]) -> str:
        if pooled:
            return f"{np.median(values):.3g} [{min(values):.3g}, {max(values):.3g}]"
        return ", ".join(f"{v:.3g}" for v in values)

    for label, row in rows.items():
        cells = [cell(row["per_seed"][a]) if a in row["per_seed"] else "-" for a in ALGOS]
        test = ratio_test_text(row) if "welch_p" in row else ""
        line = f"| {label} | {cells[0]} | {cells[1]} | {test} |"
        if ranked:
            r = row.get("spearman_with_success", {}).get("ate-ppo", {})
            line += f" rho = {r['rho']:.2f}, {stats.verdict(r['p'])} |" if r and np.isfinite(r["rho"]) else " - |"
        lines.append(line)
    return lines


def read_compared(folders: list[Path], flag: str) -> dict[str, tuple[dict, dict]]:
    """Each compared sweep's (comparison.json, evaluations.json) by folder name, with native evaluations and the
    same tasks; `flag` names the option in the one-line errors."""
    read = {}
    for folder in folders:
        files = [folder / "comparison.json", folder / "evaluations.json"]
        if not all(f.is_file() for f in files):
            raise UsageError(f"{flag}: {folder} lacks comparison.json or evaluations.json (run --sweep on it first)")
        comp, evals = (json.loads(f.read_text()) for f in files)
        if "native" not in comp["comparison"]:
            raise UsageError(f"{flag}: {folder} has no native evaluation")
        read[folder.name] = (comp, evals)
    if len(read) < len(folders):
        raise UsageError(f"{flag}: two sweeps of the same folder name")
    tasks = next(iter(read.values()))[0]["tasks"]
    if any(comp["tasks"] != tasks for comp, _ in read.values()):
        raise UsageError(f"{flag}: the sweeps' tasks differ")
    return read


def pool(folders: list[Path]) -> dict:
    """Compared sweeps taken together (see the module doc): per native mode and task each algorithm's runs over all
    `folders` with their summary, Welch's p and, stochastic, Fisher's over the summed episode counts; each sweep's
    mean; the diagnostics' last values over all runs; the seeds found in more than one sweep."""
    if len(folders) < 2:
        raise UsageError(f"--pool {','.join(map(str, folders))}: give at least two sweeps")
    read = read_compared(folders, "--pool")
    tasks = next(iter(read.values()))[0]["tasks"]
    seeds = {algo: {} for algo in ALGOS}  # seed folder -> the sweeps that ran it
    for name, (_, evals) in read.items():
        for algo in ALGOS:
            for seed in evals[algo]:
                seeds[algo].setdefault(seed, []).append(name)
    native: dict = {}
    for mode in MODES:
        if not all(mode in comp["comparison"]["native"] for comp, _ in read.values()):
            continue
        native[mode] = {}
        for task in [*tasks, "mean"]:
            cells = [comp["comparison"]["native"][mode][task] for comp, _ in read.values()]
            runs = {algo: [v for c in cells for v in c[algo]["per_seed"]] for algo in ALGOS}
            cell = {algo: stats.as_dict(stats.summarize(v)) | {"per_run": v} for algo, v in runs.items()}
            cell["welch_p"] = stats.welch_p(runs["te-ppo"], runs["ate-ppo"])
            cell["per_sweep"] = {name: {algo: c[algo]["mean"] for algo in ALGOS} for name, c in zip(read, cells)}
            if mode == "stochastic":
                counts = {
                    algo: [sum(c["pooled"][algo][k] for c in cells) for k in ("successes", "episodes")]
                    for algo in ALGOS
                }
                cell["pooled"] = {algo: {"successes": s, "episodes": n} for algo, (s, n) in counts.items()}
                cell["fisher_p"] = stats.fisher_p(*counts["te-ppo"], *counts["ate-ppo"])
            native[mode][task] = cell
    diagnostics = {}
    for key, _ in DIAGNOSTICS:
        if all(key in comp["diagnostics"][algo] for comp, _ in read.values() for algo in ALGOS):
            last = {
                algo: [v for comp, _ in read.values() for v in comp["diagnostics"][algo][key]["last_per_seed"]]
                for algo in ALGOS
            }
            diagnostics[key] = {algo: {"mean": float(np.mean(v)), "per_run": v} for algo, v in last.items()}
            diagnostics[key]["welch_p"] = stats.welch_p(last["te-ppo"], last["ate-ppo"])
    ratio_rows = [comp.get("ratio", {}) for comp, _ in read.values()]
    success_mode = "stochastic" if "stochastic" in native else next(iter(native), None)
    ratio = {
        label: with_welch(
            {
                "per_seed": {
                    algo: [v for rows in ratio_rows for v in rows[label]["per_seed"][algo]] for algo in row["per_seed"]
                },
                **({"log10": True} if row.get("log10") else {}),
            }
        )
        for label, row in ratio_rows[0].items()
        if all(label in rows for rows in ratio_rows)
    }
    if success_mode:  # within each algorithm: does a run's ratio row rank with its native success?
        success = {algo: native[success_mode]["mean"][algo]["per_run"] for algo in ALGOS}
        for row in ratio.values():
            row["spearman_with_success"] = {
                algo: dict(zip(("rho", "p"), stats.spearman(values, success[algo])))
                for algo, values in row["per_seed"].items()
            }
    return {
        "sweeps": list(read),
        "runs": {algo: sum(len(evals[algo]) for _, evals in read.values()) for algo in ALGOS},
        "repeated_seeds": {
            algo: {s: names for s, names in seen.items() if len(names) > 1} for algo, seen in seeds.items()
        },
        "tasks": tasks,
        "native": native,
        "diagnostics": diagnostics,
        "ratio": ratio,
        "ratio_ranked_against": f"native {success_mode} success" if success_mode else None,
    }


def pool_markdown(result: dict) -> str:
    sweeps, runs = result["sweeps"], result["runs"]
    lines = [f"# TE-PPO against ATE-PPO over {len(sweeps)} sweeps: {', '.join(sweeps)}", ""]
    lines.append(
        f"Native metaworld success of every run of the {len(sweeps)} sweeps together ({runs['te-ppo']} TE-PPO and "
        f"{runs['ate-ppo']} ATE-PPO runs): mean over runs with a 95 % bootstrap interval [low, high], Welch's t-test over "
        "the runs, Fisher's exact test over the pooled episodes of the stochastic evaluations; each sweep's mean beside. "
        "'not significant' at p >= 0.05 (`python -m experiments.compare --pool`)."
    )
    repeated = sorted({s for seen in result["repeated_seeds"].values() for s in seen})
    if repeated:
        most = max(len(n) for seen in result["repeated_seeds"].values() for n in seen.values())
        lines += [
            "",
            f"Seeds {', '.join(repeated)} recur in up to {most} sweeps: the same seed under another float rounding is "
            "not an independent run, so these p-values are optimistic.",
        ]
    for mode, cells in result["native"].items():
        lines += ["", f"## Success: native metaworld, {mode}", ""]
        lines += success_table(
            cells,
            mode,
            [f"{name} (TE / ATE)" for name in sweeps],
            lambda c: [f"{m['te-ppo']:.2f} / {m['ate-ppo']:.2f}" for m in c["per_sweep"].values()],
        )
    if result["diagnostics"]:
        lines += ["", "## Diagnostics at the last logged iteration (mean over runs; Welch over the runs)", ""]
        lines += ["| quantity | TE-PPO | ATE-PPO | Welch |", "|---|---|---|---|"]
        labels = dict(DIAGNOSTICS)
        for key, d in result["diagnostics"].items():
            lines.append(
                f"| {labels[key]} | {d['te-ppo']['mean']:.3g} | {d['ate-ppo']['mean']:.3g} | {stats.verdict(d['welch_p'])} |"
            )
    lines += ratio_markdown(result.get("ratio", {}), pooled=True)
    return "\n".join(lines + [""])


def versus(first: Path, second: Path) -> dict:
    """Each algorithm of one compared sweep against the same algorithm of another (two protocols, say): per
    native mode and task the two sweeps' per-seed success with Welch's p and, stochastic, Fisher's over the
    pooled episodes; the ratio rows both have, per algorithm, with Welch's p (over log10 where the row says)."""
    read = read_compared([first, second], "--versus")
    (a, (comp_a, _)), (b, (comp_b, _)) = read.items()
    native: dict = {}
    for mode in MODES:
        if not all(mode in c["comparison"]["native"] for c in (comp_a, comp_b)):
            continue
        native[mode] = {}
        for task, cell_a in comp_a["comparison"]["native"][mode].items():
            cell_b = comp_b["comparison"]["native"][mode][task]
            native[mode][task] = {}
            for algo in ALGOS:
                x, y = cell_a[algo]["per_seed"], cell_b[algo]["per_seed"]
                row = {a: cell_a[algo], b: cell_b[algo], "welch_p": stats.welch_p(x, y)}
                if mode == "stochastic":
                    counts = [[c["pooled"][algo][k] for k in ("successes", "episodes")] for c in (cell_a, cell_b)]
                    row["pooled"] = {n: dict(zip(("successes", "episodes"), c)) for n, c in zip((a, b), counts)}
                    row["fisher_p"] = stats.fisher_p(*counts[0], *counts[1])
                native[mode][task][algo] = row
    ratio = {}
    for label, row_a in comp_a.get("ratio", {}).items():
        row_b = comp_b.get("ratio", {}).get(label)
        if row_b is None:
            continue
        ratio[label] = {}
        for algo in [x for x in ALGOS if x in row_a["per_seed"] and x in row_b["per_seed"]]:
            x, y = row_a["per_seed"][algo], row_b["per_seed"][algo]
            ratio[label][algo] = {
                a: x,
                b: y,
                "welch_p": ratio_welch_p(row_a, x, y),
                **({"log10": True} if row_a.get("log10") else {}),
            }
    return {"sweeps": [a, b], "tasks": comp_a["tasks"], "native": native, "ratio": ratio}


def versus_markdown(result: dict) -> str:
    a, b = result["sweeps"]
    lines = [f"# {a} against {b}: each algorithm under the two sweeps", ""]
    lines.append(
        f"Native metaworld success of each algorithm's seeds in {a} and in {b}: mean over seeds with a 95 % bootstrap "
        "interval [low, high], Welch's t-test over the seeds, Fisher's exact test over the pooled episodes of the "
        "stochastic evaluations. 'not significant' at p >= 0.05 (`python -m experiments.compare --versus`)."
    )
    names = {"te-ppo": "TE-PPO", "ate-ppo": "ATE-PPO"}
    for mode, cells in result["native"].items():
        lines += ["", f"## Success: native metaworld, {mode}", ""]
        head = ["task"]
        for algo in ALGOS:
            head += [f"{names[algo]} {a}", f"{names[algo]} {b}", "Welch"]
            head += ["Fisher (pooled)"] if mode == "stochastic" else []
        lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for task, per_algo in cells.items():
            row = [task]
            for algo in ALGOS:
                c = per_algo[algo]
                row += [_fmt(c[a]), _fmt(c[b]), stats.verdict(c["welch_p"])]
                if mode == "stochastic":
                    pooled = " vs ".join(f"{c['pooled'][n]['successes']}/{c['pooled'][n]['episodes']}" for n in (a, b))
                    row.append(f"{pooled}, {stats.verdict(c['fisher_p'])}")
            lines.append("| " + " | ".join(row) + " |")
    if result["ratio"]:
        lines += ["", "## The PPO ratio (per seed)", ""]
        lines += [f"| quantity | algorithm | {a} | {b} | Welch |", "|---|---|---|---|---|"]
        for label, per_algo in result["ratio"].items():
            for algo in ALGOS:
                if algo in per_algo:
                    r = per_algo[algo]
                    cells = [", ".join(f"{v:.3g}" for v in r[n]) for n in (a, b)]
                    lines.append(f"| {label} | {names[algo]} | {cells[0]} | {cells[1]} | {ratio_test_text(r)} |")
    return "\n".join(lines + [""])


def success_samples(source: Path) -> tuple[str, dict]:
    """A compared sweep's (its folder's comparison.json) or a --pool table's (FILE.json) per-seed mean success:
    (name, {backend: {mode: {algo: values}}})."""
    file = source / "comparison.json" if source.is_dir() else source
    if not file.is_file() or file.suffix != ".json":
        raise UsageError(f"--effects: {source} is neither a compared sweep (no comparison.json) nor a --pool .json")
    try:
        read = json.loads(file.read_text())
    except json.JSONDecodeError as e:
        raise UsageError(f"--effects: {file} is no JSON ({e.msg}, line {e.lineno})") from None
    fields = set(read) if isinstance(read, dict) else set()
    if "comparison" in fields:
        backends, key = read["comparison"], "per_seed"
    elif {"sweeps", "native"} <= fields:
        backends, key = {"native": read["native"]}, "per_run"
    else:
        raise UsageError(f"--effects: {file} is neither comparison.json nor a --pool table")
    samples = {
        backend: {mode: {algo: cells["mean"][algo][key] for algo in ALGOS} for mode, cells in modes.items()}
        for backend, modes in backends.items()
        if backend != "mjx_minus_native"
    }
    return (source.name if source.is_dir() else source.stem), samples


def effects(sources: list[Path], paper: dict[str, float]) -> dict:
    """Per source and evaluation the mean success of each algorithm, ATE-PPO minus TE-PPO with Welch's 95 %
    interval and p, and (native rows, given the paper's figures) where the paper's difference falls."""
    claimed = paper["ate-ppo"] - paper["te-ppo"] if paper else None
    rows = []
    for source in sources:
        name, samples = success_samples(source)
        for backend, modes in samples.items():
            for mode, values in modes.items():
                te, ate = (np.asarray(values[algo], np.float64) for algo in ALGOS)
                low, high = stats.welch_difference_ci(ate, te)
                row = {
                    "source": name,
                    "backend": backend,
                    "mode": mode,
                    "seeds": {"te-ppo": int(te.size), "ate-ppo": int(ate.size)},
                    "te-ppo": float(te.mean()),
                    "ate-ppo": float(ate.mean()),
                    "difference": float(ate.mean() - te.mean()),
                    "ci_low": low,
                    "ci_high": high,
                    "welch_p": stats.welch_p(ate, te),
                }
                if claimed is not None and backend == "native":
                    row["paper_difference"] = claimed
                    row["paper_inside"] = bool(low <= claimed <= high)
                rows.append(row)
    return {"sources": [str(source) for source in sources], "paper_success": paper, "rows": rows}


def effects_markdown(result: dict) -> str:
    paper = result["paper_success"]
    lines = ["# The adversary's effect on success: ATE-PPO minus TE-PPO", ""]
    lines.append(
        "Mean success over tasks per seed, each algorithm's mean over seeds, and their difference ATE-PPO - TE-PPO "
        "with Welch's 95 % interval (t with Welch-Satterthwaite degrees of freedom): the effects these seeds leave "
        "open. 'not significant' at p >= 0.05 says only that 0 is inside the interval "
        "(`python -m experiments.compare --effects`)."
    )
    if paper:
        lines += [
            "",
            f"The paper's MT5 success, TE-PPO {paper['te-ppo']:.2f} and ATE-PPO {paper['ate-ppo']:.2f}, is a difference "
            f"of {paper['ate-ppo'] - paper['te-ppo']:+.2f}; the last column says where it falls for native rows.",
        ]
    head = ["results", "evaluation", "seeds (TE / ATE)", "TE-PPO", "ATE-PPO", "ATE - TE [95 % CI]", "Welch"]
    head += ["the paper's difference"] if paper else []
    lines += ["", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    where = {"native": "native metaworld", "mjx": "the trainer's (JAX env)"}
    for r in result["rows"]:
        cells = [
            r["source"],
            f"{where[r['backend']]}, {r['mode']}",
            f"{r['seeds']['te-ppo']} / {r['seeds']['ate-ppo']}",
            f"{r['te-ppo']:.2f}",
            f"{r['ate-ppo']:.2f}",
            f"{r['difference']:+.2f} [{r['ci_low']:+.2f}, {r['ci_high']:+.2f}]",
            stats.verdict(r["welch_p"]),
        ]
        if paper:
            side = "inside" if r.get("paper_inside") else ("beyond the interval" if "paper_inside" in r else "")
            cells.append(side)
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines + [""])


def relative(text: str) -> str:
    """Paths under the current folder as they read from it, so the tables name no machine's folders."""
    return text.replace(str(Path.cwd()) + "/", "")


ABLATION_DIAGNOSTICS = (
    "mutual_information",
    "policy_entropy",
    "action_clipped",
    "encoder_std",
    "adversary/surrogate/clip_fraction",
)


def variant_runs(folder: Path) -> list[Path]:
    return sorted(
        (p for p in folder.glob("*/s*") if (p / "summary.json").exists()),
        key=lambda p: (p.parent.name, int(p.name[1:])),
    )


def variant_row(runs: list[Path]) -> dict:
    """Per-seed deterministic evaluation return and success, training-batch success, and the diagnostics' last values."""
    summaries = [json.loads((r / "summary.json").read_text()) for r in runs]
    logs = [read_metrics(r) for r in runs]
    row = {
        "algo": summaries[0]["algo"],
        "seeds": len(runs),
        "eval_return": [s["eval"]["deterministic"]["return_mean"] for s in summaries],
        "eval_success": [s["eval"]["deterministic"]["success_mean"] for s in summaries],
        "stochastic_success": [s["eval"]["stochastic"]["success_mean"] for s in summaries],
        "train_success": [s["train_success_mean"] for s in summaries],
    }
    for key in ABLATION_DIAGNOSTICS:
        if all(key in m for m in logs):
            row[key] = [float(m[key][-1]) for m in logs]
    for key, _ in RATIO_MAXIMA:
        if all(key in m for m in logs):
            row[f"{key}/largest"] = largest_logged(logs, key)
    return row


def ablation(folder: Path, against: list[str]) -> tuple[dict, str]:
    variants = {p.name: variant_runs(p) for p in sorted(folder.iterdir()) if p.is_dir() and variant_runs(p)}
    if not variants:
        raise UsageError(
            f"--ablation {folder}: no variant folders with finished runs (<variant>/<algo>/s<seed>/summary.json)"
        )
    missing = [a for a in against if a not in variants]
    if missing:
        raise UsageError(f"--against {','.join(missing)}: not among the variants {', '.join(variants)}")
    rows = {name: variant_row(runs) for name, runs in variants.items()}
    for name, row in rows.items():
        sweep_file = folder / name / "sweep.json"
        argv = json.loads(sweep_file.read_text())["argv"] if sweep_file.exists() else []
        row["command"] = " ".join(["python -m experiments.sweep", *(relative(a) for a in argv)])
    for name, row in rows.items():
        row["welch_p_return"] = {
            a: stats.welch_p(row["eval_return"], rows[a]["eval_return"]) for a in against if a != name
        }
    head = (
        "| variant | algo | seeds | eval return (det.), mean [95 % CI] | success (det.) | success (stoch.) | "
        + " | ".join(f"Welch vs {a}" for a in against)
    )
    head += " | MI | policy entropy | actions clipped | encoder std | adversary clip fraction"
    head += " | largest protagonist ratio mean | largest adversary ratio mean |"
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for name, row in rows.items():
        cells = [
            name,
            row["algo"],
            str(row["seeds"]),
            stats.summarize(row["eval_return"]).text(),
            f"{np.mean(row['eval_success']):.2f}",
            f"{np.mean(row['stochastic_success']):.2f}",
        ]
        cells += [stats.verdict(row["welch_p_return"][a]) if a in row["welch_p_return"] else "-" for a in against]
        cells += [f"{np.mean(row[k]):.3g}" if k in row else "-" for k in ABLATION_DIAGNOSTICS]
        cells += [
            f"{np.median(row[k]):.3g} [{min(row[k]):.3g}, {max(row[k]):.3g}]" if k in row else "-"
            for k in (f"{key}/largest" for key, _ in RATIO_MAXIMA)
        ]
        lines.append("| " + " | ".join(cells) + " |")
    intro = [
        f"# Ablation: {folder.name}",
        "",
        "One sweep per variant; deterministic evaluation return with a 95 % bootstrap interval over seeds, Welch's test "
        "over seeds against each reference variant, success rates, the last iteration's diagnostics (mean over seeds), and "
        "the largest PPO ratio mean each player logged in training (median [min, max] over seeds).",
        "",
    ]
    commands = ["", "Commands:", ""] + [f"- {name}: `{row['command']}`" for name, row in rows.items()]
    return rows, "\n".join(intro + lines + commands)


TRANSFER_TASKS = ("push-wall", "coffee-button", "push-back", "faucet-open")


def transfer_member(run: Path) -> dict:
    """One fine-tuned seed: its last training batch (MJX), native evaluations and the MJX evaluation if written."""
    log = read_metrics(run)
    row = {
        "seed": int(run.name[1:]),
        "train_return": float(log["train_return/mean"][-1]),
        "train_success": float(log["train_success/mean"][-1]),
    }
    for mode in MODES:
        f = run / eval_file_name("native", mode == "stochastic")
        if f.exists():
            e = json.loads(f.read_text())
            row[f"native_{mode}"] = {
                "return": e["return_mean"],
                "success": e["success_mean"],
                "episodes": e["episodes"],
            }
    if (run / "summary.json").exists():
        e = json.loads((run / "summary.json").read_text())["eval"]["deterministic"]
        row["mjx_deterministic"] = {"return": e["return_mean"], "success": e["success_mean"]}
    return row


def transfer_cell(runs: list[Path]) -> dict:
    members = [transfer_member(r) for r in runs]
    cell = {"seeds": [m["seed"] for m in members], "members": members}
    keys = [("train_return", None), ("train_success", None)] + [
        (f"{kind}_{mode}", metric)
        for kind, mode in (("native", "deterministic"), ("native", "stochastic"), ("mjx", "deterministic"))
        for metric in ("return", "success")
    ]
    for key, metric in keys:
        values = [m[key] if metric is None else m.get(key, {}).get(metric) for m in members]
        if all(v is not None for v in values):
            cell[key if metric is None else f"{key}_{metric}"] = stats.as_dict(stats.summarize(values)) | {
                "per_seed": values
            }
    return cell


def transfer(folder: Path) -> tuple[dict, str]:
    from ate_jax.sweep import PAPER_TRANSFER

    cells = {}
    for task in TRANSFER_TASKS:
        for algo in ALGOS:
            runs = sorted((folder / f"{task}-from-{algo}").glob("te-ppo/s*"), key=lambda p: int(p.name[1:]))
            if runs:
                cells[(task, algo)] = transfer_cell(runs)
    if not cells:
        raise UsageError(
            f"--transfer {folder}: no <task>-from-<algo>/te-ppo/s<seed>/ folders of {', '.join(TRANSFER_TASKS)}"
        )
    f = lambda c, k: (
        stats.Summary(**{n: c[k][n] for n in ("n", "mean", "std", "ci_low", "ci_high")}).text() if k in c else "-"
    )
    lines = [
        "| task | source | seeds | native return (det.) | native success (det.) | native return (stoch.) | "
        "native success (stoch.) | last train-batch return (MJX) | MJX eval return (det.) | paper return |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for (task, algo), c in cells.items():
        paper = PAPER_TRANSFER.get(task, {}).get(algo)
        c["paper_return"] = paper
        lines.append(
            f"| {task} | {algo} | {len(c['seeds'])} | {f(c, 'native_deterministic_return')} | "
            f"{f(c, 'native_deterministic_success')} | {f(c, 'native_stochastic_return')} | "
            f"{f(c, 'native_stochastic_success')} | {f(c, 'train_return')} | {f(c, 'mjx_deterministic_return')} | "
            + (f"{paper[0]} +- {paper[1]} |" if paper else "- |")
        )
    tests = [
        "",
        "| task | native return (det.): TE-PPO source against ATE-PPO source, Welch over fine-tuning seeds |",
        "|---|---|",
    ]
    result = {"cells": {f"{t}-from-{a}": c for (t, a), c in cells.items()}, "tests": {}}
    for task in TRANSFER_TASKS:
        pair = [cells.get((task, a), {}).get("native_deterministic_return") for a in ALGOS]
        if all(pair):
            p = stats.welch_p(pair[0]["per_seed"], pair[1]["per_seed"])
            result["tests"][task] = {"welch_p_native_return": p}
            tests.append(f"| {task} | {stats.verdict(p)} |")
    intro = [
        f"# Transfer to unseen tasks: {folder.name}",
        "",
        "Each row: the seeds fine-tuned with TE-PPO from one source run (`experiments.transfer`), mean over seeds with "
        "a 95 % bootstrap interval. Native: `experiments.evaluate --backend native` in each run folder (per task id, "
        "as many episodes as its JSON records), deterministic and `--stochastic`. Last train batch: the final "
        "iteration's stochastic training batch in MJX. MJX eval: the run's own evaluation after training, where it "
        "finished. The paper's figures are average returns on a scale its text does not define.",
        "",
    ]
    return result, "\n".join(intro + lines + (tests if result["tests"] else []))


def main(argv=None) -> int:
    args = parse_args(argv)
    if args.transfer:
        folder = Path(args.transfer)
        try:
            if not folder.is_dir():
                raise UsageError(f"--transfer {folder}: no such folder")
            result, text = transfer(folder)
        except UsageError as e:
            return report(e, args.debug)
        out = Path(args.out) if args.out else folder / "table.md"
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text + "\n")
        out.with_suffix(".json").write_text(relative(json.dumps(result, indent=1)))
        print(text)
        return 0
    if args.pool or args.versus or args.effects:
        flag, given = next(
            (f"--{name}", getattr(args, name)) for name in ("pool", "versus", "effects") if getattr(args, name)
        )
        folders = [Path(f) for f in given.split(",") if f]
        try:
            if not args.out:
                raise UsageError(f"{flag}: give --out FILE.md")
            if args.versus and len(folders) != 2:
                raise UsageError(f"--versus {given}: give two sweeps")
            if args.effects:
                paper = paper_success(args.paper_success)
                if paper and set(paper) != set(ALGOS):
                    raise UsageError(f"--paper-success {args.paper_success}: give te-ppo=X,ate-ppo=Y")
                result, write = effects(folders, paper), effects_markdown
            else:
                result, write = (pool(folders), pool_markdown) if args.pool else (versus(*folders), versus_markdown)
        except UsageError as e:
            return report(e, args.debug)
        out = Path(args.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        text = write(result)
        out.write_text(text)
        out.with_suffix(".json").write_text(json.dumps(result, indent=1))
        print(text, end="")
        return 0
    if args.ablation:
        folder = Path(args.ablation)
        try:
            if not folder.is_dir():
                raise UsageError(f"--ablation {folder}: no such folder")
            rows, text = ablation(folder, [a for a in args.against.split(",") if a])
        except UsageError as e:
            return report(e, args.debug)
        out = Path(args.out) if args.out else folder / "ablation.md"
        out.write_text(text + "\n")
        out.with_suffix(".json").write_text(json.dumps(rows, indent=1))
        print(text)
        return 0
    sweep = Path(args.sweep)
    try:
        if not sweep.is_dir():
            raise UsageError(f"--sweep {sweep}: no such folder")
        runs_of = members(sweep)
        paper = paper_success(args.paper_success)
    except UsageError as e:
        return report(e, args.debug)
    evals = {algo: [read_evaluations(run) for run in runs] for algo, runs in runs_of.items()}
    logs = {algo: [read_metrics(run) for run in runs] for algo, runs in runs_of.items()}
    first = next(e for e in evals["te-ppo"][0].values())
    tasks = list(next(iter(first.values()))["per_task"])
    comp = comparison(evals, tasks)
    episodes = {
        (b, m): sorted({e[b][m]["episodes"] for algo in ALGOS for e in evals[algo]})
        for b in comp
        if b != "mjx_minus_native"
        for m in comp[b]
    }
    seeds = {algo: len(runs) for algo, runs in runs_of.items()}
    diag = diagnostics_summary(logs)
    found = first_success(logs, tasks)
    returns = deterministic_returns(runs_of)
    ratios = ratio_diagnostics(logs, runs_of)
    (sweep / "comparison.json").write_text(
        json.dumps(
            {
                "seeds": seeds,
                "tasks": tasks,
                "paper_success": paper,
                "comparison": comp,
                "first_success": found,
                "diagnostics": diag,
                "ratio": ratios,
            },
            indent=1,
        )
    )
    everything = {algo: {run.name: e for run, e in zip(runs_of[algo], evals[algo])} for algo in ALGOS}
    (sweep / "evaluations.json").write_text(relative(json.dumps(everything, indent=1)))
    plot(logs, tasks, sweep)
    plot_discovery(found, sweep)
    text = markdown(comp, tasks, seeds, episodes, paper, sweep, found, diag, returns, ratios)
    (sweep / "comparison.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
