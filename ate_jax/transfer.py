"""The transfer experiment's weight copy: a source run's parameters into a target run's freshly initialised ones.

Source and target differ only where the task count enters: the encoder's first
layer takes a one-hot of the task id, so its kernel is [n_tasks, hidden].
Every other leaf (policy, inference network, the rest of the encoder) has the
same path and shape and is copied; the rest keep the target's initial values.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import jax


@dataclass(frozen=True)
class TransferReport:
    copied: tuple[str, ...]  # target paths whose value now comes from the source
    kept: tuple[tuple[str, str], ...]  # (target path, why it was not copied): left at the target's values
    unused: tuple[str, ...]  # source paths with no leaf in the target

    def summary(self) -> str:
        kept = "; ".join(f"{p} ({why})" for p, why in self.kept) or "none"
        return f"copied {len(self.copied)} leaves; kept the target's {len(self.kept)}: {kept}; {len(self.unused)} source leaves unused"


def _leaves_by_path(tree: Any) -> dict[str, Any]:
    return {jax.tree_util.keystr(path): leaf for path, leaf in jax.tree_util.tree_flatten_with_path(tree)[0]}


def _mismatch(source_leaf, target_leaf) -> str | None:
    """Why a source leaf cannot replace a target leaf, or None if it can."""
    if source_leaf.shape != target_leaf.shape:
        return f"shape {tuple(source_leaf.shape)} in the source, {tuple(target_leaf.shape)} in the target"
    if source_leaf.dtype != target_leaf.dtype:
        return f"dtype {source_leaf.dtype} in the source, {target_leaf.dtype} in the target"
    return None


def transfer_params(source_params: Any, target_params: Any) -> tuple[Any, TransferReport]:
    """(target_params with every leaf whose path, shape and dtype match taken from source_params, report).

    Pure: neither input is changed; the result has the target's tree structure.
    """
    source = _leaves_by_path(source_params)
    paths_leaves, treedef = jax.tree_util.tree_flatten_with_path(target_params)
    out, copied, kept = [], [], []
    for path, leaf in paths_leaves:
        name = jax.tree_util.keystr(path)
        why = "not in the source" if name not in source else _mismatch(source[name], leaf)
        if why is None:
            out.append(source[name])
            copied.append(name)
        else:
            out.append(leaf)
            kept.append((name, why))
    target_names = {jax.tree_util.keystr(p) for p, _ in paths_leaves}
    unused = tuple(n for n in source if n not in target_names)
    return jax.tree_util.tree_unflatten(treedef, out), TransferReport(tuple(copied), tuple(kept), unused)
