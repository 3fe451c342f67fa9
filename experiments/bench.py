"""Throughput benchmarks, side by side on the machine it runs on.

    python -m experiments.bench --suite envs [--envs push,drawer-open,mt5@physics_batches=scene] [--batch-sizes 256,2048,8192]
        [--steps 100] [--native-steps 2000] [--jobs 1] [--out BENCHMARKS-envs.md]
    python -m experiments.bench --suite train [--train-envs pointmass,navigation,mt5] [--train-algos te-ppo,ate-ppo]
        [--seeds 5] [--train-iterations 10] [--train-repeats 1] [--train-presets mt5/te-ppo/gpu,...] [--set FIELD=VALUE ...]
        [--no-peer] [--out BENCHMARKS-train.md]
    python -m experiments.bench --suite all [envs and train flags] [--out BENCHMARKS-all.md]

Suite `envs` measures, in one run: env-steps/s of each registered env under
jit + vmap with random actions (after compilation; compile time reported
apart), and, for Meta-World tasks, native metaworld on one core and on all
cores (one process per core).

Suite `train` measures end-to-end training throughput: for each env of
`--train-envs`, each algorithm's paper preset with `--seeds` seeds vmapped as
one sweep group (`ate_jax.sweep.plan` / the pieces of `sweep.run_group`; no run
folders are written), and each preset named in `--train-presets` (any name
`ate_jax.config.preset` accepts) with as many seeds. One chunk of
`--train-iterations` iterations is compiled (compile time reported apart), called
once to warm up and then timed (`--train-repeats` calls, median; default one; 0: compile only;
split programs: each repeat is two calls, each program waited for, then run as training runs it, whose
median is reported):
env-steps/s = members x batch_size x iterations / seconds, every update
included (batch_size x rollouts_per_iteration for presets that collect several
batches per rollout). `--set` overrides config fields
of every trained preset (one value each). Where pointmass is covered, a peer
row runs Brax's PPO trainer on our PointMass with a matched batch
(`experiments.brax_peer`; "brax not installed" without the `bench` extra;
`--no-peer` skips it).

Writes Markdown (a section per suite, each with the machine and the command)
and the same figures as JSON beside it.

MJX compiles take about a minute per scene and dominate a sweep over many
tasks: `--jobs N` compiles N env benchmarks at once in separate processes, while a
file lock lets only one of them run on the device at a time, so the timed
figures are those of a device used alone (compile times are then contended).
"""

from __future__ import annotations

from envs.xla_flags import set_mjx_cpu_flags

set_mjx_cpu_flags()

import argparse  # noqa: E402
import contextlib  # noqa: E402
import dataclasses  # noqa: E402
import fcntl  # noqa: E402
import json  # noqa: E402
import multiprocessing as mp  # noqa: E402
import os  # noqa: E402
import platform  # noqa: E402
import re  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from concurrent.futures import ThreadPoolExecutor  # noqa: E402
from pathlib import Path  # noqa: E402

import jax  # noqa: E402
import numpy as np  # noqa: E402

from ate_jax import config as cfg  # noqa: E402
from ate_jax.cli import OneLineParser, enable_program_caches, programs_setting  # noqa: E402
from ate_jax.programs import cache_note  # noqa: E402
from envs import registry  # noqa: E402
from envs.metaworld import catalog  # noqa: E402
from envs.metaworld import profile as stage_profile  # noqa: E402
from envs.wrappers import compose  # noqa: E402
from experiments import device_trace  # noqa: E402

TRACE_LINE_EVENTS = 8  # a traced compile's XLA events named in the Markdown (all TOP_HOST_EVENTS in the JSON)


@contextlib.contextmanager
def device_lock(path: str | None):
    """Exclusive use of the device among bench processes sharing `path` (no-op without one)."""
    if path is None:
        yield
        return
    with open(path, "a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def env_item(item: str, sizes: list[int]) -> tuple[str, list[int]]:
    """An --envs item `SPEC[#LABEL][:N]` -> (`SPEC[#LABEL]`, the numbers of envs it runs at: N where given,
    else `sizes`); ValueError naming a bad N."""
    head, colon, n = item.rpartition(":")
    if not colon:
        return item, sizes
    if not n.isdigit() or int(n) < 1:
        raise ValueError(f"--envs {item}: expected a positive number of envs after ':'")
    return head, [int(n)]


def env_spec(spec: str) -> tuple[str, dict]:
    """`NAME[@KEY=VALUE[;KEY=VALUE]]` (e.g. `mt5@physics_batches=scene`) -> (name, typed options);
    ValueError naming what is wrong."""
    name, _, text = spec.partition("@")
    registry.check_env_name(name)
    return name, registry.parse_options(name, text.replace(";", ",")) if text else {}


def env_throughput(
    name: str,
    n_envs: int,
    steps: int,
    seed: int = 0,
    lock: str | None = None,
    profile: bool = False,
    trace: str | None = None,
) -> dict:
    """Random-action env-steps/s of `name` (an `env_spec`) with n_envs instances (per task), after compile.

    Compilation runs outside `lock`; the warm-up and the timed run inside it. With `profile`, a
    Meta-World scene's row also holds `envs.metaworld.profile.stage_times` at the same batch; with
    `trace` (a folder), one more call runs under the profiler and the row holds its
    `experiments.device_trace` summary."""
    base, options = env_spec(name)
    env = registry.make(base, **options)
    batch = compose(env, max(1, n_envs // env.tasks.n_tasks))

    def run(key):
        state = batch.reset(key)

        def body(carry, k):
            s = batch.step(carry, jax.random.uniform(k, (batch.n_envs, env.action_size), minval=-1.0, maxval=1.0))
            return s, s.reward.mean()

        state, rewards = jax.lax.scan(body, state, jax.random.split(key, steps))
        return rewards

    t0 = time.perf_counter()
    fn = jax.jit(run).lower(jax.random.PRNGKey(seed)).compile()
    compile_s = time.perf_counter() - t0
    with device_lock(lock):
        jax.block_until_ready(fn(jax.random.PRNGKey(seed)))
        t0 = time.perf_counter()
        jax.block_until_ready(fn(jax.random.PRNGKey(seed + 1)))
        run_s = time.perf_counter() - t0
        traced = (
            device_trace.traced(lambda: fn(jax.random.PRNGKey(seed + 2)), trace_folder(trace, name, n_envs), steps)
            if trace
            else None
        )
    row = {
        "env": name,
        "n_envs": batch.n_envs,
        "steps": steps,
        "compile_s": compile_s,
        "steps_per_s": batch.n_envs * steps / run_s,
    }
    if traced:
        row["trace"] = traced
    if profile and name in catalog.TASKS:
        row["profile"] = stage_profile.stage_times(env, batch.n_envs, lock=device_lock(lock))
    return row


def trace_folder(root: str, name: str, n_envs: int) -> Path:
    """root/<env spec with its options made a file name>-<n_envs>."""
    return Path(root) / (re.sub(r"[^A-Za-z0-9_.-]+", "_", name) + f"-{n_envs}")


def parse_variants(items: list[str]) -> dict[str, str]:
    """`LABEL=FLAGS` items (`--xla-variant`) -> {label: XLA flags}; ValueError naming a bad one."""
    variants = {}
    for item in items:
        label, sep, flags = item.partition("=")
        if not sep or not label.strip() or not flags.strip().startswith("--"):
            raise ValueError(f"--xla-variant {item!r}: expected LABEL=--xla_flag=value[ --xla_flag=value ...]")
        if label.strip() in variants:
            raise ValueError(f"--xla-variant: label {label.strip()!r} given twice")
        variants[label.strip()] = flags.strip()
    return variants


def env_throughputs_parallel(
    jobs_list: list[tuple[str, int, bool]],
    steps: int,
    jobs: int,
    trace: str | None = None,
    variants: dict[str, str] | None = None,
) -> list[dict]:
    """env_throughput of each (name, n_envs, profile) in its own process, `jobs` compiling at once. A name
    `SPEC#LABEL` runs with its process's XLA_FLAGS extended by `variants[LABEL]`, its row labelled `variant`."""
    lock = os.path.join(tempfile.mkdtemp(prefix="bench-"), "device.lock")
    child_env = {**os.environ, "XLA_PYTHON_CLIENT_PREALLOCATE": "false"}

    def one(job):
        spec, n, profile = job
        name, _, label = spec.partition("#")
        flags = (variants or {}).get(label, "")
        env = {**child_env, "XLA_FLAGS": f"{child_env.get('XLA_FLAGS', '')} {flags}".strip()}
        cmd = (
            [
                sys.executable,
                "-m",
                "experiments.bench",
                "--worker",
                f"{name}:{n}",
                "--steps",
                str(steps),
                "--lock",
                lock,
            ]
            + ["--profile"] * profile
            + (["--trace", str(Path(trace) / label) if label else trace] if trace else [])
        )
        done = subprocess.run(cmd, capture_output=True, text=True, env=env)
        if done.returncode != 0:
            last = _error_line(done.stderr)
            why = (
                [f"killed by signal {-done.returncode}"]
                if done.returncode < 0
                else [last]
                if last
                else [f"exit {done.returncode}"]
            )
            row = {"env": name, "n_envs": n, "steps": steps, "error": why}
        else:
            row = json.loads(done.stdout.strip().splitlines()[-1])
        if label:
            row.update(variant=label, xla_flags=flags)
        print(json.dumps(row), flush=True)
        return row

    with ThreadPoolExecutor(max_workers=jobs) as pool:
        return list(pool.map(one, jobs_list))


def _native_worker(args) -> float:
    name, steps, seed = args
    from envs.metaworld.native import make_native_env

    env = make_native_env(f"{name}-v3")
    rng = np.random.default_rng(seed)
    env.reset()
    t0 = time.perf_counter()
    for i in range(steps):
        _, _, _, truncated, _ = env.step(rng.uniform(-1, 1, 4).astype(np.float32))
        if truncated:
            env.reset()
    return steps / (time.perf_counter() - t0)


def native_throughputs(names: list[str], steps: int, processes: int) -> dict[str, dict]:
    """Native metaworld env-steps/s per task: one process, and `processes` processes summed.

    One spawn pool serves every task, so its start-up is paid once."""
    out = {}
    with mp.get_context("spawn").Pool(processes) as pool:
        for name in names:
            one = _native_worker((name, steps, 0))
            allc = float(sum(pool.map(_native_worker, [(name, steps, i) for i in range(processes)])))
            out[name] = {"one_core": one, "all_cores": allc}
            print(json.dumps({"native": name, **out[name]}), flush=True)
    return out


# ------------------------------------------------------------------ train suite

TRAIN_ENVS = ("pointmass", "navigation", "mt5")
PEER_ENV = "pointmass"  # the env the Brax peer trains on


@dataclasses.dataclass(frozen=True)
class TrainTarget:
    """One row of the train suite: a sweep group (its members vmapped) and its checked trainer."""

    preset: str
    group: object  # ate_jax.sweep.Group
    trainer: object  # ate_jax.train.Trainer


def parse_overrides(items: list[str]) -> dict:
    """`--set FIELD=VALUE` items -> {field: value}, typed by the field (one value each)."""
    from experiments.sweep import parse_sets

    sets = parse_sets(items)
    many = [n for n, v in sets.items() if len(v) != 1]
    if many:
        raise cfg.ConfigError(f"--set {many[0]}: the bench takes one value per field")
    return {n: v[0] for n, v in sets.items()}


def plan_train(envs: list[str], algos: list[str], presets: list[str], seeds: int, overrides: dict) -> list[TrainTarget]:
    """Every row of the train suite, validated (ConfigError / ValueError) and nothing traced.

    Per env: `sweep.plan(env, algos, seeds, overrides, "paper")`, one group per algorithm; per extra
    preset name: one group of that preset's config with the same seeds and overrides."""
    from ate_jax import sweep
    from envs.registry import build_env

    for name in envs:
        registry.check_env_name(name)
        if not cfg.has_preset(name):
            raise cfg.ConfigError(
                f"--train-envs {name}: has no paper preset (expected one of {', '.join(TRAIN_ENVS)} or a Meta-World task)"
            )
    plans: list[tuple[list[str], list]] = []
    for name in envs:
        groups = sweep.plan(name, algos, range(seeds), {k: (v,) for k, v in overrides.items()}, "paper")
        plans.append(([f"{name}/{g.algo}" for g in groups], groups))
    members = tuple(sweep.Member(s) for s in range(seeds))
    for name in presets:
        config = cfg.preset(name).replace(**overrides)
        plans.append(([name], [sweep.Group(config.algo, config, (), members)]))
    targets = []
    for labels, groups in plans:
        env = build_env(groups[0].config)
        for label, group, trainer in zip(labels, groups, sweep.check(groups, env)):
            targets.append(TrainTarget(label, group, trainer))
    return targets


def train_throughput(
    target: TrainTarget,
    iterations: int,
    shard: bool = True,
    repeats: int = 1,
    programs: str = "auto",
    exports=None,
    trace_processes: int | None = None,
    trace: str | None = None,
) -> dict:
    """End-to-end env-steps/s of one group: its members' K-iteration chunk compiled, called once to
    warm up, then timed `repeats` times, each call continuing from the last (members x batch_size x K /
    the median call's seconds; every call's in `wall_s_all`). Split programs: each repeat is two calls, one with
    each program waited for (where an iteration's time goes) and one run as training runs it, whose seconds are
    reported. With `trace` (a folder), the compile runs under jax's profiler and the row keeps the host's
    events by name (`device_trace.host_summary`): where a start's seconds go, cold or from the cache.
    Mirrors `sweep.run_group`'s setup."""
    from ate_jax.programs import ChunkRunner
    from ate_jax.sweep import init_members, place_members

    group, trainer = target.group, target.trainer
    members = group.members
    t0 = time.perf_counter()
    state = jax.block_until_ready(init_members(group, trainer))
    init_s = time.perf_counter() - t0
    if shard:
        state = place_members(state, len(members))
    runner = ChunkRunner(trainer, programs, members=True, exports=exports, trace_workers=trace_processes)
    compile_trace = None
    if trace:  # the compile's seconds without the trace's writing
        folder = Path(trace) / target.preset.replace("/", "-")
        compile_trace = device_trace.host_traced(lambda: runner.compile(state, iterations), folder)
        compile_s = compile_trace["wall_s"]
    else:
        t0 = time.perf_counter()
        runner.compile(state, iterations)
        compile_s = time.perf_counter() - t0
    per_program = runner.compile_seconds  # split: each program's trace and compile seconds
    print(
        json.dumps(
            {"preset": target.preset, "programs": runner.program, "compiled_s": compile_s, "per_program": per_program}
        ),
        flush=True,
    )  # kept if a limit cuts the row
    # split programs: a call of the chunk with each program waited for (ChunkRunner timed: where an iteration's
    # time goes), then one run as training runs it, whose seconds are the row's
    split = runner.program == "split"
    calls = ("timed", "run") if split else ("run",)
    row = {
        "preset": target.preset,
        "env": trainer.config.env,
        "algo": trainer.config.algo,
        "members": len(members),
        "seeds": [m.seed for m in members],
        "batch_size": trainer.config.env_steps_per_iteration,
        "rollouts_per_iteration": trainer.config.rollouts_per_iteration,
        "iterations": iterations,
        "init_s": init_s,
        "compile_s": compile_s,
        "compile_s_per_program": per_program,
        # programs lowered from an exported module of an earlier run (--compile-cache), not traced
        "programs_loaded": runner.loaded,
        # split with --compile-cache: the parts traced in worker processes, each one's seconds there, and their wall seconds
        "programs_traced_apart": runner.traced_apart,
        "trace_apart_s": runner.apart_s,
        "programs": runner.program,
        "repeats": repeats,
        **({"compile_trace": compile_trace} if compile_trace else {}),
    }
    if repeats == 0:  # compile only (the compile cache's effect, where an MT5 iteration takes minutes)
        return row

    def chunk(s, call: str):
        return runner(s, iterations, timed=call == "timed")

    t0 = time.perf_counter()
    state, _ = jax.block_until_ready(chunk(state, "run"))
    warmup_s = time.perf_counter() - t0
    print(json.dumps({"preset": target.preset, "call": "warm-up", "wall_s": warmup_s}), flush=True)
    before = np.asarray(state.env_steps)
    call_s: dict[str, list[float]] = {call: [] for call in calls}
    program_s: dict[str, float] = {}
    for _ in range(repeats):
        for call in calls:
            t0 = time.perf_counter()
            state, metrics = jax.block_until_ready(chunk(state, call))
            call_s[call].append(time.perf_counter() - t0)
            print(json.dumps({"preset": target.preset, "call": call, "wall_s": call_s[call][-1]}), flush=True)
            if call == "timed":  # split programs only
                for name, sec in runner.seconds.items():
                    program_s[name] = program_s.get(name, 0.0) + sec / (iterations * repeats)
    times = call_s["run"]
    wall_s = float(np.median(times))
    # env steps per iteration per member (rollouts_per_iteration batches for the GPU presets),
    # checked against the trainer's own count
    batch = trainer.config.env_steps_per_iteration
    counted = np.asarray(state.env_steps) - before
    expected = batch * iterations * repeats * len(calls)
    if not np.all(counted == expected):
        raise RuntimeError(
            f"{target.preset}: the timed chunks simulated {counted.tolist()} env steps per member, expected {expected}"
        )
    steps = len(members) * batch * iterations
    return {
        **row,
        "warmup_s": warmup_s,
        "wall_s": wall_s,
        "wall_s_all": times,
        "wall_s_per_iteration": wall_s / iterations,
        "steps_per_s": steps / wall_s,
        "steps_per_s_per_member": steps / wall_s / len(members),
        "all_finite": bool(np.all(np.asarray(metrics.all_finite))),
        "devices": len(jax.tree.leaves(state)[0].sharding.device_set),  # where place_members put the members
        "program_s_per_iteration": program_s,  # split: seconds of each part's rollout and of the update
        "timed_wall_s": call_s.get("timed", []),  # split: the calls with each program waited for
    }


def _error_line(stderr: str) -> str | None:
    """A failed worker's exception, `Type: message`, from its stderr: the last line that reads like one (JAX
    appends a note on its filtered frames after it), else the last line that is not blank."""
    lines = [line.strip() for line in stderr.splitlines() if line.strip("* -")]
    raised = [line for line in lines if re.match(r"^[\w.]+(Error|Exception|Exit|Interrupt)\b:?", line)]
    return (raised or lines or [None])[-1]


def _one_line(e: BaseException) -> str:
    text = str(e).strip().splitlines()
    return f"failed: {type(e).__name__}" + (f": {text[0][:200]}" if text else "")


def peer_row(config: cfg.Config, iterations: int) -> dict:
    """The Brax PPO peer on PointMass (config: our pointmass preset with the bench's overrides);
    an `error` row when brax is missing or the peer fails."""
    base = {"preset": "brax-ppo/pointmass", "algo": "brax ppo", "members": 1, "iterations": iterations}
    from experiments import brax_peer

    if not brax_peer.available():
        return {**base, "error": "brax not installed (pip install .[bench])"}
    try:
        return brax_peer.ppo_throughput(config, iterations)
    except Exception as e:  # a failing peer is a row, not a failed bench
        return {**base, "error": _one_line(e)}


def run_train_suite(
    targets: list[TrainTarget],
    iterations: int,
    peer_config: cfg.Config | None,
    shard: bool = True,
    repeats: int = 1,
    programs: str = "auto",
    exports=None,
    trace_processes: int | None = None,
    trace: str | None = None,
) -> list[dict]:
    rows = []
    for t in targets:
        try:
            rows.append(train_throughput(t, iterations, shard, repeats, programs, exports, trace_processes, trace))
        except Exception as e:  # e.g. out of device memory: that row fails, the others run
            c = t.trainer.config
            rows.append(
                {
                    "preset": t.preset,
                    "env": c.env,
                    "algo": c.algo,
                    "members": len(t.group.members),
                    "batch_size": c.env_steps_per_iteration,
                    "iterations": iterations,
                    "error": _one_line(e),
                }
            )
        print(json.dumps(rows[-1]), flush=True)
    if peer_config is not None:
        rows.append(peer_row(peer_config, iterations))
        print(json.dumps({k: v for k, v in rows[-1].items() if k != "settings"}), flush=True)
    return rows


# ------------------------------------------------------------------ output


def host_cpu() -> str:
    """The host CPU's model name (XLA compiles on it), or the platform's processor string where /proc has none."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


def machine() -> dict:
    dev = jax.devices()[0]
    return {
        "backend": jax.default_backend(),
        "device": dev.device_kind,
        "devices": len(jax.devices()),
        # part of every program's persistent-cache key, with the platform: a cache carried to a machine whose
        # version string differs misses
        "platform_version": dev.client.platform_version,
        "cpu": host_cpu(),
        "cpu_cores": os.cpu_count(),
        "jax": jax.__version__,
        "host": platform.node(),
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
    }


def machine_line(info: dict) -> str:
    # XLA_FLAGS change both compile time and the compiled code's speed: a table without them can't be compared.
    flags = f", XLA_FLAGS='{info['xla_flags']}'" if info.get("xla_flags") else ""
    return f"Machine: {info['device']} ({info['backend']}), {info['cpu_cores']} CPU cores, jax {info['jax']}{flags}."


def row_name(row: dict) -> str:
    """The env, with its `--xla-variant` label where it ran under one: `mt5 [streams]`."""
    return f"{row['env']} [{row['variant']}]" if row.get("variant") else row["env"]


def envs_section(info: dict, command: str, rows: list[dict], native: dict) -> list[str]:
    lines = [
        "## Env throughput (suite envs)",
        "",
        machine_line(info),
        f"Command: `{command}`",
        "",
        "| env | envs | env-steps/s | compile s | native 1 core | native all cores | x 1 core | x all cores |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        nat, ok = native.get(r["env"]), "error" not in r
        native_cells = f"{nat['one_core']:,.0f} | {nat['all_cores']:,.0f}" if nat else "- | -"
        ratios = (
            f"{r['steps_per_s'] / nat['one_core']:,.1f} | {r['steps_per_s'] / nat['all_cores']:,.1f}"
            if nat and ok
            else "- | -"
        )
        ours = f"{r['steps_per_s']:,.0f} | {r['compile_s']:.0f}" if ok else f"failed: {r['error'][0]} | -"
        lines.append(f"| {row_name(r)} | {r['n_envs']} | {ours} | {native_cells} | {ratios} |")
    return lines + profile_table([r for r in rows if "profile" in r]) + trace_table([r for r in rows if "trace" in r])


def profile_table(rows: list[dict]) -> list[str]:
    """Where one mjx.step's time goes per scene (`envs.metaworld.profile`); nothing without profiled rows."""
    if not rows:
        return []
    lines = [
        "",
        "Where a physics step's time goes (`--profile`: each stage of `mjx.step` jitted and vmapped alone, median ms per call;",
        "an env step is 5 mjx.steps and one kinematics pass; stages add up to more than the fused step):",
        "",
        "| env | envs | contact slots | contacts found | MJX constraint rows | "
        + " | ".join(f"{s} ms" for s in stage_profile.STAGES)
        + " | mjx.step ms | largest |",
        "|---|---|---|---|---|" + "---|" * len(stage_profile.STAGES) + "---|---|",
    ]
    for r in rows:
        f = r["profile"]
        top = max(stage_profile.STAGES, key=lambda s: f["shares"][s])
        stages = " | ".join(f"{f[f'{s}_ms']:.2f}" for s in stage_profile.STAGES)
        lines.append(
            f"| {r['env']} | {f['n_envs']} | {f['contact_slots']} | {f['active_contacts']:.1f} | {f['constraint_rows']} | {stages} | "
            f"{f['step_ms']:.2f} | {top} {f['shares'][top]:.0%} |"
        )
    return lines


def trace_table(rows: list[dict]) -> list[str]:
    """Where an env step's device time goes (`--trace`); nothing without traced rows."""
    if not rows:
        return []
    lines = [
        "",
        "Where an env step's device time goes (`--trace`: one call of the timed program under jax's profiler; per env",
        "step: kernels launched, the device's busy time against the trace's span, the idle gaps between kernels):",
        "",
        "| env | envs | wall ms | kernels | median kernel us | busy ms | span ms | busy | median gap us | gaps ms | largest kernel |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        t = r["trace"]
        if not t.get("device_events"):
            lines.append(
                f"| {row_name(r)} | {r['n_envs']} | {t['wall_ms_per_step']:.2f} | no device events | | | | | | | |"
            )
            continue
        top, top_ms = next(iter(t["top_kernels_ms_per_step"].items()))
        lines.append(
            f"| {row_name(r)} | {r['n_envs']} | {t['wall_ms_per_step']:.2f} | {t['kernels_per_step']:,.0f} | {t['kernel_us_median']:.1f} | "
            f"{t['busy_ms_per_step']:.2f} | {t['span_ms_per_step']:.2f} | {t['busy_fraction']:.0%} | {t['gap_us_median']:.1f} | "
            f"{t['gap_ms_per_step']:.2f} | {top[:40]} {top_ms:.2f} ms |"
        )
    return lines


def train_section(info: dict, command: str, rows: list[dict]) -> list[str]:
    lines = [
        "## Training throughput (suite train)",
        "",
        machine_line(info),
        f"Command: `{command}`",
        "",
        "| preset | algo | members | batch per member | iterations timed | compile s | wall s per iteration | env-steps/s (all members) | env-steps/s per member |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        algo = r["algo"] + (f" {r['brax']}" if r.get("brax") else "")
        loaded = f", {len(r['programs_loaded'])} loaded" if r.get("programs_loaded") else ""
        apart = f", {len(r['programs_traced_apart'])} traced apart" if r.get("programs_traced_apart") else ""
        split = f" (split{loaded}{apart})" if r.get("programs") == "split" else ""
        if "error" in r:
            lines.append(
                f"| {r['preset']} | {algo} | {r.get('members', '-')} | {r.get('batch_size', '-')} | {r['iterations']} | {r['error']} | - | - | - |"
            )
            continue
        if r.get("repeats") == 0:
            lines.append(
                f"| {r['preset']} | {algo} | {r['members']} | {r['batch_size']:,} | - (compile only) | {r['compile_s']:.1f}{split} | - | - | - |"
            )
            continue
        lines.append(
            f"| {r['preset']} | {algo} | {r['members']} | {r['batch_size']:,} | {r['iterations']} | {r['compile_s']:.1f}{split} "
            f"| {r['wall_s_per_iteration']:.3g} | {r['steps_per_s']:,.0f} | {r['steps_per_s'] / r['members']:,.0f} |"
        )
    lines += [
        "",
        "One compiled chunk of the iterations (rollout, reward augmentation, GAE, every update, baseline refit), members "
        "(seeds) vmapped, called once to warm up, then timed (the median of --train-repeats calls); env-steps/s = members x batch x iterations / seconds. "
        "compile s: XLA compilation of that chunk (state init apart, in the JSON); (split): its programs, one per physics batch "
        "and the update, compiled in parallel threads (ate_jax.programs); N loaded: N of them lowered from the exported traces "
        "of an earlier run with the same --compile-cache instead of traced (ate_jax.exported); N traced apart: N of them traced at once in "
        "worker processes, then lowered from their exported traces (--trace-processes). batch per member: env steps per iteration "
        "(batch_size, times rollouts_per_iteration where a preset collects several batches per rollout).",
    ]
    for r in rows:  # split rows: each program's trace and compile seconds, and the timed calls' seconds by program
        if r.get("compile_s_per_program"):
            parts = ", ".join(
                f"{name} {t['trace_s']:.3g} + {t['compile_s']:.3g}{cache_note(t)}"
                for name, t in r["compile_s_per_program"].items()
            )
            lines.append(
                f"{r['preset']}, trace (one program after another) + compile (in parallel threads) seconds by program: {parts}."
            )
        if r.get("programs_traced_apart"):
            parts = ", ".join(f"{name} {sec:.3g}" for name, sec in r["programs_traced_apart"].items())
            lines.append(
                f"{r['preset']}, traced in worker processes at once, {r['trace_apart_s']:.3g} s in all, seconds in each worker: {parts}."
            )
        if r.get("program_s_per_iteration"):
            parts = ", ".join(f"{name} {sec:.3g}" for name, sec in r["program_s_per_iteration"].items())
            lines.append(
                f"{r['preset']}, seconds per iteration by program (the timed calls, each program waited for): {parts}."
            )
        if r.get("compile_trace"):
            top = r["compile_trace"]["xla_events"][:TRACE_LINE_EVENTS]
            parts = ", ".join(f"{e['name']} {e['ms'] / 1e3:.3g} s (x{e['count']})" for e in top)
            lines.append(
                f"{r['preset']}, the compile's host events by name (XLA's, summed over threads; a nested one counts in "
                f"its caller too; the rest in the JSON and the trace in {r['compile_trace']['dir']}): {parts}."
            )
    if any(r["preset"].startswith("brax-ppo") for r in rows):
        lines.append(
            "brax ppo: Brax's PPO trainer (`brax.training.agents.ppo.train`) on our PointMass (task one-hot in the observation, "
            "auto-reset), one seed, num_envs = our episodes per iteration, unroll = episode length, one minibatch, "
            "opt_epochs passes per batch, policy (32, 16), value net (32, 32); the last of three training epochs timed "
            "(compile s: the two warm-up epochs less two timed ones). Not the same algorithm: no encoder, inference network or adversary."
        )
    return lines


def _check_positive(p: OneLineParser, pairs) -> None:
    for label, value in pairs:
        if value < 1:
            p.error(f"{label} must be >= 1, got {value}")


def _names(text: str) -> list[str]:
    return [n.strip() for n in text.split(",") if n.strip()]


def main(argv=None) -> int:
    p = OneLineParser(
        prog="python -m experiments.bench", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument(
        "--suite",
        default="envs",
        choices=("envs", "train", "all"),
        help="what to measure: env steps, end-to-end training, or both",
    )
    p.add_argument(
        "--envs",
        default="push",
        help="envs suite: comma-separated env names, each optionally NAME@KEY=VALUE[;KEY=VALUE] with the env's options (e.g. mt5@physics_batches=scene), and :N to run it at N envs instead of --batch-sizes (e.g. mt5:15000,push:3000)",
    )
    p.add_argument("--batch-sizes", default="256,2048,8192", help="envs suite: comma-separated numbers of envs")
    p.add_argument("--steps", type=int, default=100, help="envs suite: steps per timed run")
    p.add_argument(
        "--native-steps", type=int, default=2000, help="envs suite: native steps per process (0: skip native)"
    )
    p.add_argument(
        "--jobs",
        type=int,
        default=1,
        help="envs suite: benchmarks compiled at once, each in its own process (timed runs never overlap)",
    )
    p.add_argument(
        "--train-envs",
        default=",".join(TRAIN_ENVS),
        help="train suite: envs whose paper presets are trained (default %(default)s)",
    )
    p.add_argument(
        "--train-algos", default="te-ppo,ate-ppo", help="train suite: algorithms per env (default %(default)s)"
    )
    p.add_argument(
        "--train-presets",
        default="",
        help="train suite: further comma-separated preset names (any name ate_jax.config.preset accepts)",
    )
    p.add_argument("--seeds", type=int, default=5, help="train suite: seeds vmapped per preset (default 5)")
    p.add_argument(
        "--train-iterations", type=int, default=10, help="train suite: iterations per timed chunk (default 10)"
    )
    p.add_argument(
        "--train-repeats",
        type=int,
        default=1,
        help="train suite: timed calls of the chunk after the warm-up; the median is reported (default 1; 0: compile only, no warm-up or timing)",
    )
    p.add_argument(
        "--set",
        dest="sets",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="train suite: override a config field of every preset (repeatable)",
    )
    p.add_argument(
        "--profile",
        action="store_true",
        help="envs suite: also time each stage of a Meta-World scene's physics step at the largest batch size",
    )
    p.add_argument(
        "--trace",
        default=None,
        metavar="DIR",
        help="envs suite: also run each benchmark once under jax's profiler, its trace in DIR/<env>-<envs>/ and its summary in the row; train suite: its compile (or load from --compile-cache) under the profiler, its trace in DIR/<preset>/ and the host's events by name in the row (experiments.device_trace)",
    )
    p.add_argument(
        "--xla-variant",
        dest="xla_variants",
        action="append",
        default=[],
        metavar="LABEL=FLAGS",
        help="envs suite: a named set of XLA flags (repeatable); an --envs item SPEC#LABEL runs with them added, in a process of its own, its row named `SPEC [LABEL]` (e.g. --xla-variant cb=--xla_gpu_enable_command_buffer=WHILE --envs push,push#cb)",
    )
    p.add_argument("--no-peer", action="store_true", help="train suite: skip the Brax PPO peer row")
    p.add_argument("--no-shard", action="store_true", help="train suite: keep all members on the first device")
    p.add_argument(
        "--programs",
        default="auto",
        type=programs_setting,
        help="train suite: how the chunk compiles (ate_jax.programs: fused, split, split:TASK+TASK,... with those tasks' parts in one program, auto = split for MT5)",
    )
    p.add_argument(
        "--trace-processes",
        type=int,
        default=None,
        metavar="N",
        help="train suite, with --compile-cache: trace the split programs in N worker processes at once (0: all in this process; default: one per program on hosts of 8+ cores, else 0; ate_jax.programs.trace_processes)",
    )
    p.add_argument(
        "--compile-cache",
        default=None,
        metavar="DIR",
        help="train suite: keep compiled programs, and the split programs' traces (ate_jax.exported), in DIR/.jax-cache (off by default, so compile s is a cold compile; a second run with the same DIR shows the cache's effect)",
    )
    p.add_argument("--out", default=None, help="Markdown output; JSON beside it (default BENCHMARKS-<suite>.md)")
    p.add_argument(
        "--check",
        action="store_true",
        help="check the arguments and print what would be measured, then exit (nothing compiles: plan device time with it)",
    )
    p.add_argument("--worker", help=argparse.SUPPRESS)  # NAME:N_ENVS, one benchmark in this process
    p.add_argument("--lock", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.worker:
        name, n = args.worker.rsplit(":", 1)
        row = env_throughput(name, int(n), args.steps, lock=args.lock, profile=args.profile, trace=args.trace)
        print(json.dumps(row), flush=True)
        return 0
    do_envs, do_train = args.suite in ("envs", "all"), args.suite in ("train", "all")

    # every check before anything compiles
    names, sizes, items, variants = [], [], [], {}
    if do_envs:
        names = _names(args.envs)
        try:
            variants = parse_variants(args.xla_variants)
            sizes = [int(b) for b in args.batch_sizes.split(",")]
            items = [env_item(n, sizes) for n in names]
            for n, _ in items:
                spec, _, label = n.partition("#")
                env_spec(spec)
                if label and label not in variants:
                    raise ValueError(f"--envs {n}: no --xla-variant named {label!r}")
        except ValueError as e:
            p.error(str(e) if names else "--envs: give at least one env")
        _check_positive(p, (("--steps", args.steps), ("--jobs", args.jobs), *(("--batch-sizes", b) for b in sizes)))
        if args.native_steps < 0:
            p.error(f"--native-steps must be >= 0, got {args.native_steps}")
    targets, peer_config = [], None
    if do_train:
        _check_positive(p, (("--seeds", args.seeds), ("--train-iterations", args.train_iterations)))
        if args.train_repeats < 0:
            p.error(f"--train-repeats must be >= 0, got {args.train_repeats}")
        if args.trace_processes is not None and args.trace_processes < 0:
            p.error(f"--trace-processes must be >= 0, got {args.trace_processes}")
        train_envs, algos, presets = _names(args.train_envs), _names(args.train_algos), _names(args.train_presets)
        if not train_envs and not presets:
            p.error("--train-envs / --train-presets: give at least one env or preset")
        if train_envs and not algos:
            p.error(f"--train-algos: give at least one of {', '.join(cfg.ALGOS)}")
        try:
            overrides = parse_overrides(args.sets)
            targets = plan_train(train_envs, algos, presets, args.seeds, overrides)
            from ate_jax.programs import check_grouping

            check_grouping([t.trainer for t in targets], args.programs)  # fails before tracing
            if PEER_ENV in train_envs and not args.no_peer:
                peer_config = cfg.preset(f"{PEER_ENV}/ate-ppo").replace(**overrides)
                from experiments import brax_peer

                brax_peer.peer_settings(peer_config)
        except ValueError as e:  # ConfigError included
            p.error(str(e))
    out = Path(args.out or f"BENCHMARKS-{args.suite}.md")
    if out.is_dir():
        p.error(f"--out {out}: is a folder")
    if args.check:
        plan = {
            "envs": [f"{n}:{b}" for n, item_sizes in items for b in item_sizes],
            "train": [t.preset for t in targets],
            "peer": peer_config is not None,
            "out": str(out),
        }
        print(json.dumps(plan))
        return 0

    exports = enable_program_caches(Path(args.compile_cache)) if args.compile_cache else None
    if args.jobs > 1 and do_envs:  # several processes share the device: none may grab most of its memory
        os.environ["XLA_PYTHON_CLIENT_PREALLOCATE"] = "false"
    info = machine()
    command = "python -m experiments.bench " + " ".join(sys.argv[1:] if argv is None else argv)
    result: dict = {"machine": info, "command": command}
    sections: list[list[str]] = []
    out.parent.mkdir(parents=True, exist_ok=True)

    def write() -> None:  # after each suite, so a run cut by its time limit keeps the suites it finished
        out.write_text("\n\n".join("\n".join(s) for s in sections) + "\n")
        out.with_suffix(".json").write_text(json.dumps(result, indent=1))

    if do_envs:
        grid = [(name, n, args.profile and n == max(item_sizes)) for name, item_sizes in items for n in item_sizes]
        if args.jobs > 1 or any("#" in n for n, _ in items):  # a variant's flags need a process of its own
            rows = env_throughputs_parallel(grid, args.steps, args.jobs, args.trace, variants)
        else:
            rows = []
            for name, n, profile in grid:
                rows.append(env_throughput(name, n, args.steps, profile=profile, trace=args.trace))
                print(json.dumps(rows[-1]), flush=True)
        result.update(envs=rows, native={})
        sections.append(envs_section(info, command, rows, {}))
        write()  # the MJX rows are kept if the native runs are cut short
        native_names = sorted({n for n, _ in items if n in catalog.TASKS})
        native = (
            native_throughputs(native_names, args.native_steps, os.cpu_count() or 1)
            if args.native_steps and native_names
            else {}
        )
        result.update(native=native)
        sections[-1] = envs_section(info, command, rows, native)
        write()
    if do_train:
        rows = run_train_suite(
            targets,
            args.train_iterations,
            peer_config,
            shard=not args.no_shard,
            repeats=args.train_repeats,
            programs=args.programs,
            exports=exports,
            trace_processes=args.trace_processes,
            trace=args.trace,
        )
        result["train"] = rows
        sections.append(train_section(info, command, rows))
        write()
    print(out.read_text(), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
