"""Pure-JAX multi-task environments (no dependency on ate_jax)."""

from envs.base import Env, EnvState, TaskSet
from envs.registry import ENV_NAMES, make

__all__ = ["Env", "EnvState", "TaskSet", "ENV_NAMES", "make"]
