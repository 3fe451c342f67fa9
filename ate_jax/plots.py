"""Matplotlib figures written into run folders."""

from __future__ import annotations

from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402


def learning_curve(rows: list[dict[str, float]], task_names, path: Path, title: str) -> None:
    """Training-batch return per task (thin) and their mean (thick) against env steps."""
    steps = [r["env_steps"] for r in rows]
    fig, (ax_ret, ax_succ) = plt.subplots(1, 2, figsize=(11, 4))
    for task in task_names:
        ax_ret.plot(steps, [r[f"train_return/{task}"] for r in rows], lw=0.8, alpha=0.7, label=task)
        ax_succ.plot(steps, [r[f"train_success/{task}"] for r in rows], lw=0.8, alpha=0.7, label=task)
    ax_ret.plot(steps, [r["train_return/mean"] for r in rows], lw=2.0, color="k", label="mean")
    ax_succ.plot(steps, [r["train_success/mean"] for r in rows], lw=2.0, color="k", label="mean")
    _save_curves(fig, ax_ret, ax_succ, title, path)


def _save_curves(fig, ax_ret, ax_succ, title: str, path: Path) -> None:
    """Label the return / success pair of axes and write the figure."""
    ax_ret.set(xlabel="env steps", ylabel="training-batch return", title=title)
    ax_succ.set(xlabel="env steps", ylabel="training-batch success", ylim=(-0.02, 1.02))
    ax_ret.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _band(ax, x, runs: np.ndarray, label: str, color=None):
    mean, std = runs.mean(axis=0), runs.std(axis=0)
    (line,) = ax.plot(x, mean, lw=1.8, label=label, color=color)
    ax.fill_between(x, mean - std, mean + std, alpha=0.25, color=line.get_color())


def learning_curves_band(curves: dict[str, dict[str, np.ndarray]], path: Path, title: str) -> None:
    """curves: label -> {"env_steps": [N], "return": [S, N], "success": [S, N]}; mean +- std over seeds."""
    fig, (ax_ret, ax_succ) = plt.subplots(1, 2, figsize=(11, 4))
    for label, c in curves.items():
        _band(ax_ret, c["env_steps"], c["return"], f"{label} ({len(c['return'])} seeds)")
        _band(ax_succ, c["env_steps"], c["success"], label)
    _save_curves(fig, ax_ret, ax_succ, title, path)


def trajectories(
    panels: dict[str, dict], goals: np.ndarray, goal_radius: float, task_names, path: Path, title: str
) -> None:
    """The paper's trajectory plot: per panel (algo) the x-y paths of each task's rollouts, goals as circles.

    panels: label -> {"obs": [E, T, O], "valid": [E, T], "task_id": [E]}.
    """
    fig, axes = plt.subplots(1, len(panels), figsize=(5 * len(panels), 5), squeeze=False)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, (label, p) in zip(axes[0], panels.items()):
        for e in range(p["obs"].shape[0]):
            n = int(p["valid"][e].sum())
            k = int(p["task_id"][e])
            ax.plot(p["obs"][e, :n, 0], p["obs"][e, :n, 1], lw=0.8, alpha=0.7, color=colors[k % len(colors)])
        for k, (g, name) in enumerate(zip(goals, task_names)):
            # the success radius, drawn at least 3% of the goal spread so that it shows
            radius = max(goal_radius, 0.03 * float(np.ptp(goals)))
            ax.add_patch(plt.Circle(g, radius, fill=False, lw=2, color=colors[k % len(colors)], label=name))
        ax.set(title=label, xlabel="x", ylabel="y", aspect="equal")
        ax.legend(fontsize=8, loc="best")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def ace_curves(alphas: np.ndarray, ace: np.ndarray, task_names, path: Path, title: str) -> None:
    """ACE [D, A, K] against alpha: one panel per task, one line per latent."""
    d, _, k = ace.shape
    fig, axes = plt.subplots(1, k, figsize=(4 * k, 3.5), squeeze=False)
    for j, ax in enumerate(axes[0]):
        for i in range(d):
            ax.plot(alphas, ace[i, :, j], marker="o", ms=3, label=f"z{i + 1}")
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set(title=task_names[j], xlabel="alpha (encoder stds)", ylabel="ACE (return)")
    axes[0][0].legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def importance_bars(importance: dict[str, np.ndarray], path: Path, title: str) -> None:
    """importance: label -> [S, D] (seeds x latents); bars of the mean with std over seeds."""
    fig, ax = plt.subplots(figsize=(6, 3.5))
    width = 0.8 / max(len(importance), 1)
    for n, (label, values) in enumerate(importance.items()):
        values = np.atleast_2d(values)
        x = np.arange(values.shape[1]) + n * width
        ax.bar(
            x, values.mean(axis=0), width, yerr=values.std(axis=0), capsize=3, label=f"{label} ({len(values)} seeds)"
        )
    d = max(np.atleast_2d(v).shape[1] for v in importance.values())
    ax.set_xticks(np.arange(d) + width * (len(importance) - 1) / 2, [f"z{i + 1}" for i in range(d)])
    ax.set(ylabel="normalised importance", title=title)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def perturbation_grid(
    obs: np.ndarray, valid: np.ndarray, task_id: np.ndarray, alphas, task_names, path: Path, title: str
) -> None:
    """Input perturbation: rows = latents, columns = tasks; lines = alpha (obs dims 0, 1 as x, y)."""
    d, a = obs.shape[:2]
    k = len(task_names)
    # one scale for every panel (the arena's x, y), tick labels on the outer panels only
    fig, axes = plt.subplots(d, k, figsize=(3 * k, 3 * d), squeeze=False, sharex=True, sharey=True)
    colors = plt.get_cmap("coolwarm")(np.arange(a) / max(a - 1, 1))
    for i in range(d):
        for j in range(k):
            ax = axes[i][j]
            episodes = np.flatnonzero(task_id == j)
            for ai in range(a):
                paths = [obs[i, ai, e, : int(valid[i, ai, e].sum()), :2] for e in episodes]
                ax.add_collection(LineCollection(paths, lw=0.8, colors=[colors[ai]], label=f"{alphas[ai]:+g}"))
            ax.set(title=f"z{i + 1}, {task_names[j]}", aspect="equal")
            ax.tick_params(labelsize=6)
    axes[0][0].autoscale_view()
    axes[0][-1].legend(title="alpha", fontsize=6)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
