"""Several devices and several hosts: the 1-d meshes, data placement, host gathers, the writer process.

A single run spreads its rollout's episode axis (the envs) over a 1-d Mesh ("envs") of all devices
(`env_sharding`, applied inside the jitted rollout by `constrain`); params and optimizer states stay
replicated and XLA's SPMD partitioner all-reduces the gradients. A sweep spreads its members instead
(`ate_jax.sweep.place_members`); its trainers keep env sharding off, so the two never meet in one vmap.

Over hosts: `add_distributed_args` / `check_distributed_args` / `initialize_from_args` start
`jax.distributed` before anything is traced; the meshes then span `jax.devices()` (all processes'
devices), every process runs the same host loop on the same (seed-derived) initial state, arrays
come back to each host with `to_host` (a collective where an array is not fully addressable), and
only process 0 writes files (`is_writer`).
"""

from __future__ import annotations

import argparse
import os
from typing import Any

ENV_AXIS = "envs"
COORDINATOR_ENV = "JAX_COORDINATOR_ADDRESS"  # what jax.distributed.initialize() itself reads
# read here (jax 0.10 reads neither): the process count and id that go with JAX_COORDINATOR_ADDRESS
NUM_PROCESSES_ENV, PROCESS_ID_ENV = "JAX_NUM_PROCESSES", "JAX_PROCESS_ID"


def add_distributed_args(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group(
        "several hosts (jax.distributed; all three flags, or JAX_COORDINATOR_ADDRESS with JAX_NUM_PROCESSES and JAX_PROCESS_ID)"
    )
    g.add_argument(
        "--coordinator", default=None, metavar="HOST:PORT", help="address of process 0's coordinator service"
    )
    g.add_argument("--num-processes", type=int, default=None, metavar="N", help="processes in the job (one per host)")
    g.add_argument(
        "--process-id", type=int, default=None, metavar="I", help="this process's index, 0..N-1 (0 writes the files)"
    )


def _check_address(text: str, source: str) -> str | None:
    host, sep, port = text.rpartition(":")
    if not sep or not host:
        return f"{source} {text!r}: expected HOST:PORT"
    if not port.isdigit() or not 0 < int(port) < 65536:
        return f"{source} {text!r}: port must be an integer in 1..65535"
    return None


def distributed_settings(args: argparse.Namespace, environ=None) -> tuple[dict | None, str | None]:
    """(keyword arguments for jax.distributed.initialize, or None for a single process; an error line or None)."""
    environ = os.environ if environ is None else environ
    given = {"--coordinator": args.coordinator, "--num-processes": args.num_processes, "--process-id": args.process_id}
    if any(v is not None for v in given.values()):
        missing = [k for k, v in given.items() if v is None]
        if missing:
            return (
                None,
                f"{', '.join(k for k, v in given.items() if v is not None)} also needs {', '.join(missing)} (give all three or none)",
            )
        address, n, i, source = (
            args.coordinator,
            args.num_processes,
            args.process_id,
            ("--coordinator", "--num-processes", "--process-id"),
        )
    elif environ.get(COORDINATOR_ENV):
        source = (COORDINATOR_ENV, NUM_PROCESSES_ENV, PROCESS_ID_ENV)
        address = environ[COORDINATOR_ENV]
        try:
            n = int(environ[NUM_PROCESSES_ENV]) if environ.get(NUM_PROCESSES_ENV) else None
            i = int(environ[PROCESS_ID_ENV]) if environ.get(PROCESS_ID_ENV) else None
        except ValueError:
            return None, f"{NUM_PROCESSES_ENV} / {PROCESS_ID_ENV}: expected integers"
        if n is None or i is None:  # left to jax's cluster detection (SLURM, Open MPI, Kubernetes, Cloud TPU)
            error = _check_address(address, COORDINATOR_ENV)
            return (None, error) if error else ({}, None)
    else:
        return None, None
    error = _check_address(address, source[0])
    if error:
        return None, error
    if n < 1:
        return None, f"{source[1]} {n}: must be >= 1"
    if not 0 <= i < n:
        return None, f"{source[2]} {i}: must be in 0..{n - 1} ({source[1]} {n})"
    return {"coordinator_address": address, "num_processes": n, "process_id": i}, None


def check_distributed_args(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """One-line usage error (the parser's own) on a partial flag set, a bad port or a process id out of range."""
    _, error = distributed_settings(args)
    if error:
        parser.error(error)


def initialize_from_args(args: argparse.Namespace) -> bool:
    """Starts jax.distributed when the flags or the environment ask for it (before any jax computation);
    on the CPU backend, with gloo collectives. Returns whether several processes run."""
    settings, error = distributed_settings(args)
    if error:
        raise ValueError(error)
    if settings is None:
        return False
    import jax

    if jax.distributed.is_initialized():  # an earlier entry point of this process started it (one job, one start)
        return jax.process_count() > 1
    if os.environ.get("JAX_PLATFORMS", "") == "cpu":  # CPU processes talk through gloo (jax 0.10's default too)
        try:
            jax.config.update("jax_cpu_collectives_implementation", "gloo")
        except AttributeError:  # a jax without the option
            pass
    jax.distributed.initialize(**settings)
    return jax.process_count() > 1


def is_writer() -> bool:
    """Whether this process writes run folders, checkpoints, metric files and tables (process 0)."""
    import jax

    return jax.process_index() == 0


def mesh(axis: str):
    """A 1-d Mesh of all devices (every process's, after jax.distributed.initialize)."""
    import jax
    import numpy as np

    return jax.sharding.Mesh(np.asarray(jax.devices()), (axis,))


def env_sharding(n_envs: int):
    """NamedSharding of the rollout's episode axis over all devices; None on one device or when
    `n_envs` does not divide evenly (then the run stays on one device, as before)."""
    import jax

    n = jax.device_count()
    if n < 2 or n_envs % n:
        return None
    return jax.sharding.NamedSharding(mesh(ENV_AXIS), jax.sharding.PartitionSpec(ENV_AXIS))


def replicated(sharding):
    """The fully replicated sharding on `sharding`'s mesh (params, optimizer states)."""
    import jax

    return jax.sharding.NamedSharding(sharding.mesh, jax.sharding.PartitionSpec())


def constrain(tree: Any, sharding) -> Any:
    """Inside jitted code: every array leaf whose leading axis divides over `sharding`'s devices is
    constrained to it (episode-major env states and batches; a multi-scene state's per-scene parts
    too); others are left to XLA. `sharding` None: the tree unchanged (no op at all)."""
    if sharding is None:
        return tree
    import jax

    n = sharding.mesh.size

    def one(x):
        if getattr(x, "ndim", 0) >= 1 and x.shape[0] % n == 0:
            return jax.lax.with_sharding_constraint(x, sharding)
        return x

    return jax.tree.map(one, tree)


def place(tree: Any, sharding) -> Any:
    """`tree` (identical on every process: computed from the same seeds) on `sharding`. One process:
    jax.device_put; several: each process builds its addressable shards from its host copy."""
    import jax
    import numpy as np

    if jax.process_count() == 1:
        return jax.device_put(tree, sharding)
    host = to_host(tree)
    return jax.tree.map(
        lambda x: jax.make_array_from_callback(np.shape(x), sharding, lambda index: np.asarray(x)[index]), host
    )


def to_host(tree: Any) -> Any:
    """Host numpy copies of `tree`'s arrays (jax.device_get on one process). With several processes
    an array that is not fully addressable is gathered (a collective: every process must call this
    at the same point)."""
    import jax

    if jax.process_count() == 1:
        return jax.device_get(tree)
    import numpy as np
    from jax.experimental import multihost_utils

    def one(x):
        if isinstance(x, jax.Array) and not x.is_fully_addressable:
            return np.asarray(multihost_utils.process_allgather(x, tiled=True))
        return jax.device_get(x)

    return jax.tree.map(one, tree)


def agree(reason: str | None) -> str | None:
    """Process 0's stop reason on every process (time limits and signals differ between hosts; all
    must leave the loop at the same chunk). The identity on one process."""
    import jax

    if jax.process_count() == 1:
        return reason
    import numpy as np
    from jax.experimental import multihost_utils

    words = (None, "time limit", "SIGINT", "SIGTERM")
    code = words.index(reason) if reason in words else len(words)
    code = int(multihost_utils.broadcast_one_to_all(np.int32(code)))
    return words[code] if code < len(words) else "stopped on process 0"
