"""Matplotlib figures written into run folders."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def learning_curve(rows: list[dict[str, float]], task_names, path: Path, title: str) -> None:
    """Training-batch return per task (thin) and their mean (thick) against env steps."""
    steps = [r["env_steps"] for r in rows]
    fig, (ax_ret, ax_succ) = plt.subplots(1, 2, figsize=(11, 4))
    for task in task_names:
        ax_ret.plot(steps, [r[f"train_return/{task}"] for r in rows], lw=0.8, alpha=0.7, label=task)
        ax_succ.plot(steps, [r[f"train_success/{task}"] for r in rows], lw=0.8, alpha=0.7, label=task)
    ax_ret.plot(steps, [r["train_return/mean"] for r in rows], lw=2.0, color="k", label="mean")
    ax_succ.plot(steps, [r["train_success/mean"] for r in rows], lw=2.0, color="k", label="mean")
    ax_ret.set(xlabel="env steps", ylabel="training-batch return", title=title)
    ax_succ.set(xlabel="env steps", ylabel="training-batch success", ylim=(-0.02, 1.02))
    ax_ret.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
