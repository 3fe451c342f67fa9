"""How a chunk of training iterations is compiled and run: one fused program, or one per env part.

`fused`: `Trainer.run`, the rollout, every update and the scan over the chunk's iterations in one XLA
program. Where the rollout's batch has several `parts` (MT5: four physics batches, one per MJX model),
XLA compiles their physics one after the other inside that one program (about 50 s a scene on an H100).

`split`: each part's rollout (`Trainer.collect`) is a program of its own and the update on the
concatenated rollout (`Trainer.iteration(batch=...)`) another. They are lowered one after another and
compiled in parallel threads (XLA compiles without the GIL; `compiling_in_order`) and run in turn, the host looping over
the chunk's iterations. Every part draws its noise as a slice of the whole batch's and resets from the whole batch's
key, so the numbers are the fused program's (tests/test_programs.py). The price is one host round trip
per part per iteration, which is nothing against an MT5 iteration.

`split:TASK+TASK,...` (e.g. `split:push+window-open+window-close,drawer-open+drawer-close`): split, but each
comma-separated group of consecutive parts is one program whose rollout steps them together, one scan over the
episode (`SceneBatch.group`). Why: with command buffers scheduled concurrently, XLA ran the fused MT5 env step's
four physics batches in 0.68x the time of their steps one after another, while programs of their own run in turn,
and so did two scans in one program; a group steps its parts at once and still compiles beside the other groups.

`auto` (the default): split where the batch has several parts and the env axis is not sharded over
devices (`Trainer.env_sharding`), else fused.

With `exports` (`ate_jax.exported.ProgramExports`), the programs are lowered from modules exported by
an earlier process with the same key, so a resume or a rerun skips tracing them: the split ones, and the
fused one where the state is on one device and the env axis is not sharded.
"""

from __future__ import annotations

import concurrent.futures
import functools
import os
import threading
import time
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from ate_jax.config import GROUPED, check_programs, to_dict
from ate_jax.exported import ApartJob, ProgramExports
from ate_jax.rollout import concatenate
from ate_jax.train import Metrics, Trainer, TrainState


def resolve_programs(trainer: Trainer, programs: str = "auto") -> str:
    """`fused` or `split` for this trainer (see the module doc)."""
    check_programs(programs)
    split_possible = trainer.env_sharding is None
    if programs.startswith("split") and not split_possible:
        raise ValueError(
            f"programs={programs}: the env axis is sharded over devices (train on several devices without --no-shard); use programs=fused"
        )
    if programs == "auto":
        return "split" if split_possible and len(trainer.env.parts) > 1 else "fused"
    return "split" if programs.startswith("split") else programs


def part_label(part) -> str:
    """A part's tasks' names, `+`-joined (MT5's parts: `push`, `window-open+window-close`, ...)."""
    return getattr(part, "label", None) or "+".join(part.tasks.names)


def part_groups(parts, programs: str = "split") -> list[tuple[int, ...]]:
    """The split programs' parts (indices into `parts`, in order): one each, or as `split:TASK+TASK,...`
    groups them: a group's consecutive parts step together in one program's scan (the env's `group`), where
    XLA may run their steps at once (command buffers scheduled concurrently). ValueError where a group splits
    a part, skips one between its own, or the groups miss or invent a task."""
    if not programs.startswith(GROUPED):
        return [(i,) for i in range(len(parts))]
    tasks = [part_label(p).split("+") for p in parts]
    of_task = {name: i for i, names in enumerate(tasks) for name in names}
    order = ", ".join(part_label(p) for p in parts)
    groups = []
    for text in programs[len(GROUPED) :].split(","):
        names = text.split("+")
        unknown = [n for n in names if n not in of_task]
        if unknown:
            raise ValueError(f"programs={programs}: no task {unknown[0]!r} (the parts in order: {order})")
        group = tuple(sorted({of_task[n] for n in names}))
        split_part = next((tasks[i] for i in group if not set(tasks[i]) <= set(names)), None)
        if split_part is not None:
            raise ValueError(
                f"programs={programs}: {'+'.join(split_part)} step as one physics batch: keep them in one group"
            )
        if group != tuple(range(group[0], group[-1] + 1)):
            raise ValueError(f"programs={programs}: a group's parts must be consecutive (the parts in order: {order})")
        groups.append(group)
    missing = [names for i, names in enumerate(tasks) if all(i not in g for g in groups)]
    if missing:
        raise ValueError(f"programs={programs}: no group holds {'+'.join(missing[0])}")
    return sorted(groups)


def check_grouping(trainers, programs: str) -> None:
    """`part_groups` of each trainer's env parts, for its ValueError before anything is traced."""
    for trainer in trainers:
        part_groups(trainer.env.parts, programs)


def _per_member(f: Callable, members: bool, adversary_on: jax.Array | None) -> Callable:
    """f(state, *args, adversary_on) as g(state, *args), vmapped over the leading members axis of the
    state and the args where `members` (a sweep), each member with its own adversary flag."""
    if not members:
        return lambda state, *args: f(state, *args, adversary_on)
    if adversary_on is None:
        return jax.vmap(lambda state, *args: f(state, *args, None))
    return lambda state, *args: jax.vmap(lambda s, on, *a: f(s, *a, on))(state, adversary_on, *args)


def collect_program(trainer: Trainer, group: tuple[int, ...], members: bool) -> Callable:
    """The jitted rollout of the consecutive parts `group` of `trainer.env.parts`, stepped together: a split
    chunk's program for them."""
    env = trainer.env
    part = env.parts[group[0]] if len(group) == 1 else env.group(group[0], group[-1] + 1)
    return jax.jit(functools.partial(trainer.collect, part=part, members=members))


def trace_processes(n_programs: int, setting: int | None = None) -> int:
    """How many worker processes trace a split chunk's programs (`setting`: that many; None: auto).
    Auto: one per program where the programs run on an accelerator and the host has at least 8 cores
    (the H100 host: 16 cores, 49 s of MT5 tracing in turn before the last compile could start,
    2026-12-17), else none. Off on the CPU backend, where MJX is for tests: their small programs
    trace in less than a worker takes to start, and each worker holds its own copy of the env. For
    MT5 on 2 cores, 4 workers did pay: a cold start of 187.8 s against 220.9 s (docs/benchmarks.md)."""
    if setting is not None:
        if setting < 0:
            raise ValueError(f"trace processes {setting}: must be >= 0")
        return setting
    return n_programs if jax.default_backend() != "cpu" and (os.cpu_count() or 1) >= 8 else 0


# jax's events of a compile that goes through the persistent compilation cache, recorded in the thread that compiles
_CACHE_USED = "/jax/compilation_cache/compile_requests_use_cache"
_CACHE_HIT = "/jax/compilation_cache/cache_hits"
_CACHE_READ = "/jax/compilation_cache/cache_retrieval_time_sec"
_compile_record = threading.local()  # the record of the compile this thread runs (`cache_record`)


def _on_cache_event(event: str, **_) -> None:
    record = getattr(_compile_record, "record", None)
    if record is None:
        return
    if event == _CACHE_USED and "t0" in record:
        record["cache"], record["cache_key_s"] = "miss", time.perf_counter() - record.pop("t0")
    elif event == _CACHE_HIT:
        record["cache"] = "hit"


def _on_cache_duration(event: str, duration: float, **_) -> None:
    record = getattr(_compile_record, "record", None)
    if record is not None and event == _CACHE_READ:
        record["cache_read_s"] = duration


@functools.cache
def _listen_to_cache_events() -> None:
    jax.monitoring.register_event_listener(_on_cache_event)
    jax.monitoring.register_event_duration_secs_listener(_on_cache_duration)


def cache_record(compile_call: Callable[[], object]) -> tuple[object, dict]:
    """`compile_call()` (one program's compile) and what jax's persistent cache did in it: {} where the cache was
    not used, else `cache` "hit" or "miss", `cache_key_s` (from the call to the cache lookup, the cache key's hash of
    the module included) and on a hit `cache_read_s` (reading the entry and XLA's loading of the executable), so
    that a start from a carried cache shows whether it hit and where a hit's seconds go."""
    _listen_to_cache_events()
    _compile_record.record = record = {"t0": time.perf_counter()}
    try:
        out = compile_call()
    finally:
        _compile_record.record = None
    record.pop("t0", None)
    return out, record


def compiling_in_order(
    lowerings: list[tuple[str, Callable]],
) -> tuple[list[concurrent.futures.Future], dict[str, dict[str, float]]]:
    """Programs lowered one at a time, in list order, each compiled in a thread of its own as soon as it is
    lowered: `lowerings` = [(name, lower(lowered so far) -> jax.stages.Lowered)]. Returns once the last is
    lowered: the compiles' futures in order (`launch_as_compiled` runs them), and each one's trace and compile
    seconds by name, and when its compile ended (`end_s`, from this call; a compile's once it is done).

    Why in order: lowering holds the GIL, so threads gain little by lowering at once, and jax numbers a
    module's helper functions by what the process has lowered before (jax issue 38828): modules lowered
    concurrently come out different from run to run and miss the persistent compilation cache. Lowered
    in a fixed order, a rerun or resume builds the same modules. XLA compiles without the GIL, so the
    compiles overlap each other and the next lowering."""
    lowered, seconds, futures = [], {}, []
    start = time.perf_counter()

    def compile_one(name: str, program, trace_s: float):
        t0 = time.perf_counter()
        out, cache = cache_record(program.compile)
        end = time.perf_counter()
        seconds[name] = {"trace_s": trace_s, "compile_s": end - t0, "end_s": end - start, **cache}
        return out

    pool = concurrent.futures.ThreadPoolExecutor(max(1, len(lowerings)))
    try:
        for name, lower in lowerings:
            t0 = time.perf_counter()
            lowered.append(lower(lowered))
            futures.append(pool.submit(compile_one, name, lowered[-1], time.perf_counter() - t0))
    finally:
        pool.shutdown(wait=False)  # its threads end with their compiles
    return futures, seconds


def cache_note(seconds: dict) -> str:
    """What the persistent cache did in a program's compile, for the progress line (`cache_record`)."""
    if seconds.get("cache") == "hit":
        load = seconds.get("cache_read_s", float("nan"))
        return f" (cache hit: {seconds['cache_key_s']:.1f} s to the lookup, {load:.1f} s to load)"
    return " (cache miss)" if seconds.get("cache") == "miss" else ""


def launch_as_compiled(futures: list[concurrent.futures.Future], launch: Callable[[int, Callable], object]) -> list:
    """[launch(i, the program futures[i] compiles) for each i], each called as soon as its program has
    compiled: the device runs the programs compiled first while the host still compiles the others. Programs
    already compiled launch in list order, so a call whose compiles are all done launches as a plain loop."""
    out: list = [None] * len(futures)
    pending = list(range(len(futures)))
    while pending:
        ready = [i for i in pending if futures[i].done()]
        if not ready:
            concurrent.futures.wait([futures[i] for i in pending], return_when=concurrent.futures.FIRST_COMPLETED)
            continue
        for i in ready:
            out[i] = launch(i, futures[i].result())
        pending = [i for i in pending if i not in ready]
    return out


def _devices(tree) -> set:
    """The devices the tree's arrays are on (host leaves, e.g. numpy, have none)."""
    return {d for leaf in jax.tree.leaves(tree) if hasattr(leaf, "sharding") for d in leaf.sharding.device_set}


def _on_one_device(tree) -> bool:
    return len(_devices(tree)) == 1


def committed(state: TrainState) -> TrainState:
    """`state` with its arrays committed to their one device, as a restored checkpoint's are. jax compiles
    uncommitted inputs with other compile options (XLA may place them), and those options are part of every
    persistent-cache key: a resumed run would compile again what its fresh start compiled. A state spread
    over devices is left as it is; host (numpy) leaves go to the state's device."""
    devices = _devices(state)
    if len(devices) > 1:
        return state
    return jax.device_put(state, devices.pop() if devices else jax.devices()[0])


class ChunkRunner:
    """`runner(state, n) -> (state after n iterations, Metrics stacked over them: [n, ...], or
    [members, n, ...] for a sweep)`. `compile(state, n)` compiles ahead (timed apart by the bench);
    otherwise the first call compiles. The fused program is called through jit unless compiled ahead (or
    lowered from an exported trace, on one device), so a state spread over devices whose sharding moved between
    chunks is placed again rather than refused."""

    def __init__(
        self,
        trainer: Trainer,
        programs: str = "auto",
        members: bool = False,
        adversary_on: jax.Array | None = None,
        exports: ProgramExports | None = None,
        trace_workers: int | None = None,
    ):
        self.program = resolve_programs(trainer, programs)
        self._trainer, self._members = trainer, members
        # what the exported programs' keys hold besides their inputs (ate_jax.exported)
        self._exports = exports
        self._identity = (
            to_dict(trainer.config),
            {} if adversary_on is None else {"adversary_on": np.asarray(adversary_on)},
        )
        self.compile_seconds: dict[str, dict[str, float]] = {}  # split: filled by compile
        self.loaded: list[str] = []  # with exports: the programs the last compile lowered from exported traces
        # split with exports: the parts traced in worker processes (`trace_processes(parts, trace_workers)` of
        # them at once), each one's seconds there, and the wall seconds of that
        self._trace_workers = trace_workers
        self.traced_apart: dict[str, float] = {}
        self.apart_s = 0.0
        if self.program == "fused":
            self._run = jax.jit(
                lambda s, n: _per_member(lambda x, on: trainer.run(x, n, on), members, adversary_on)(s),
                static_argnums=1,
            )
            self._fused: dict[int, Callable] = {}
        else:
            parts = trainer.env.parts
            self.groups = part_groups(parts, programs)
            # members: the env steps every member's envs as one batch (Trainer.collect), not vmapped
            self._collect = [collect_program(trainer, g, members) for g in self.groups]
            self._update = jax.jit(
                _per_member(
                    lambda x, batches, on: trainer.iteration(x, on, batch=concatenate(batches)), members, adversary_on
                )
            )
            self._split: tuple[list[Callable], Callable] | None = None
            # start_compile's compiles under way (the parts', then the update's), when they began, whom to tell
            self._compiling: list[concurrent.futures.Future] | None = None
            self._compile_t0, self._lowering_t0, self._report = 0.0, 0.0, None
            labels = [part_label(p) for p in parts]
            self.part_labels = ["+".join(labels[i] for i in g) for g in self.groups]  # a label per program

    def compile(self, state: TrainState, n: int) -> None:
        """Compile ahead. Split: the programs compile as `compiling_in_order` compiles them, and `self.compile_seconds`
        keeps each one's (a part's label, or `update`) trace and compile seconds."""
        if self.program == "fused":
            if n not in self._fused:
                self._fused[n] = self._noting_loads(lambda: self._lower_fused(committed(state), n).compile())
            return
        self.start_compile(state)
        self._finish_compile()

    def start_compile(self, state: TrainState, report: Callable[[str], None] | None = None) -> None:
        """Split: traces and lowers the programs here, starts their compiles in threads and returns. The
        first call then launches each part's rollout as soon as its program has compiled
        (`launch_as_compiled`), so the device steps the parts compiled first while the host still compiles
        the others, and `report` gets the line `compile_ahead` returns once the last program has compiled.
        Fused: nothing (its first call compiles: a state placed anew between chunks must go through jit)."""
        if self.program == "fused" or self._split is not None or self._compiling is not None:
            return
        self._compile_t0, self._report = time.perf_counter(), report
        state = committed(state)
        if not _on_one_device(
            state
        ):  # members spread over devices: jit places the rollouts' outputs; compiles serially
            self._split = (self._collect, self._update)
            return
        names = [f"collect-{i}-{label}" for i, label in enumerate(self.part_labels)]
        if self._exports is not None:
            self._trace_apart(names, state)
        lower = self._lower if self._exports is not None else lambda name, program, *args: program.lower(*args)
        lowerings = [
            (label, lambda done, c=c, name=name: lower(name, c, state))
            for label, c, name in zip(self.part_labels, self._collect, names)
        ]
        # the update is lowered from the parts' output shapes (it would trace them again from the state)
        lowerings.append(
            ("update", lambda done: lower("update", self._update, state, [lowered.out_info for lowered in done]))
        )
        self._lowering_t0 = time.perf_counter()
        self._compiling, self.compile_seconds = self._noting_loads(lambda: compiling_in_order(lowerings))

    def _finish_compile(self) -> str | None:
        """Waits for the compiles `start_compile` began and returns (and reports) the line that says how
        long they took; None where none were under way."""
        if self._compiling is None:
            return None
        compiled = [f.result() for f in self._compiling]
        self._compiling, self._split = None, (compiled[:-1], compiled[-1])
        # until the last compile ended: a launch in the first iteration may wait on the device (a value read
        # back to the host), which is no compile time
        ended = max(t["end_s"] for t in self.compile_seconds.values())
        seconds = self._lowering_t0 - self._compile_t0 + ended
        trace_s = sum(t["trace_s"] for t in self.compile_seconds.values())
        loaded = f", {len(self.loaded)} loaded from exported traces" if self._exports is not None else ""
        apart = (
            f", {len(self.traced_apart)} traced in worker processes in {self.apart_s:.1f} s"
            if self.traced_apart
            else ""
        )
        each = ", ".join(f"{name} {t['compile_s']:.0f} s{cache_note(t)}" for name, t in self.compile_seconds.items())
        line = (
            f"compiled {len(self.compile_seconds)} programs in {seconds:.1f} s"
            f" (tracing {trace_s:.1f} s{loaded}{apart}; compiling {each})"
        )
        if self._report is not None:
            self._report(line)
        return line

    def compile_ahead(self, state: TrainState) -> str | None:
        """Split: compiles the programs now and returns the line that says how long that took (the
        first chunk of a long run would otherwise sit silent through it); None where the members are spread
        over devices (compiled on the first call). Fused: None (its first call compiles)."""
        if self.program != "split" or self._split is not None:
            return None
        self.start_compile(state)
        return self._finish_compile()

    def _noting_loads(self, build: Callable):
        """build(), with `self.loaded` set to the programs it lowered from exported traces."""
        hits = self._exports.hits if self._exports is not None else []
        before = len(hits)
        built = build()
        self.loaded = hits[before:]
        return built

    def _exports_serve_fused(self, state: TrainState) -> bool:
        """Whether the fused program goes through the exported traces: with exports, on one device and an
        unsharded env axis (elsewhere jit places the state, which a compiled program would refuse)."""
        return self._exports is not None and self._trainer.env_sharding is None and _on_one_device(state)

    def _lower_fused(self, state: TrainState, n: int):
        if not self._exports_serve_fused(state):
            return self._run.lower(state, n)
        return self._lower(f"fused-{n}", jax.jit(lambda s: self._run(s, n)), state)

    def _export_name(self, name: str) -> str:
        return f"{name}{'-members' if self._members else ''}"

    def _lower(self, name: str, program: Callable, *args):
        config, constants = self._identity
        return self._exports.lower(self._export_name(name), program, args, config, constants)

    def _trace_apart(self, names: list[str], state: TrainState) -> None:
        """The parts' exported traces that the folder lacks, made in worker processes at once
        (`trace_processes`), so that lowering here loads them; the update is cheap to trace and is
        traced here, from the parts' output shapes."""
        processes = trace_processes(len(names), self._trace_workers)
        if processes == 0:
            return
        config, constants = self._identity
        jobs = [
            ApartJob(
                self._export_name(name),
                functools.partial(collect_program, self._trainer, self.groups[i], self._members),
                (state,),
                config,
                constants,
            )
            for i, name in enumerate(names)
        ]
        t0 = time.perf_counter()
        self.traced_apart = self._exports.export_apart(jobs, processes)
        self.apart_s = time.perf_counter() - t0 if self.traced_apart else 0.0

    def __call__(self, state: TrainState, n: int, timed: bool = False) -> tuple[TrainState, Metrics]:
        """`timed` (split only): wait for each program in turn and keep its seconds in `self.seconds`
        (each part's label, e.g. `push`, and `update`, summed over the n iterations): where an
        iteration's time goes, at the price of the host's running ahead."""
        state = committed(state)
        if self.program == "fused":
            if n not in self._fused and self._exports_serve_fused(state):
                self.compile(state, n)
            compiled = self._fused.get(n)
            return compiled(state) if compiled is not None else self._run(state, n)
        self.start_compile(state)
        self.seconds = {**{label: 0.0 for label in self.part_labels}, "update": 0.0}
        clock = _Clock(self.seconds, timed)
        per_iteration = []
        for _ in range(n):
            # in turn: launched from a host thread each, MT5's parts did not overlap enough to shorten an
            # iteration (docs/benchmarks.md)
            if self._compiling is not None:  # the first iteration: each part as soon as it has compiled
                batches = launch_as_compiled(
                    self._compiling[:-1], lambda i, program, s=state: clock(self.part_labels[i], program, s)
                )
                self._finish_compile()
            else:
                batches = [clock(label, c, state) for label, c in zip(self.part_labels, self._split[0])]
            state, metrics = clock("update", self._split[1], state, batches)
            per_iteration.append(metrics)
        axis = 1 if self._members else 0
        return state, jax.tree.map(lambda *xs: jnp.stack(xs, axis=axis), *per_iteration)


class _Clock:
    """Calls a program; where `on`, waits for it and adds its seconds to `seconds[name]`."""

    def __init__(self, seconds: dict[str, float], on: bool):
        self.seconds, self.on = seconds, on

    def __call__(self, name: str, program: Callable, *args):
        if not self.on:
            return program(*args)
        t0 = time.perf_counter()
        out = jax.block_until_ready(program(*args))
        self.seconds[name] += time.perf_counter() - t0
        return out
