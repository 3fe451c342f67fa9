"""Exported programs (ate_jax.exported): the traced programs' numbers, loaded by a later runner
without tracing, keyed by what decides the trace, and traced again over an unreadable entry."""

import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ate_jax import exported
from ate_jax import train as train_mod
from ate_jax.config import to_dict
from ate_jax.programs import ChunkRunner
from ate_jax.sweep import _stack
from tests.test_programs import _trainer


def _equal(got, want):
    for g, w in zip(jax.tree.leaves(got), jax.tree.leaves(want), strict=True):
        np.testing.assert_array_equal(np.asarray(g), np.asarray(w))


def _collect_names(runner) -> list[str]:
    return [f"collect-{i}-{label}" for i, label in enumerate(runner.part_labels)]


def test_serialization_is_available():
    assert exported.available()  # flatbuffers, a dependency of ours: without it no entry is written


def test_a_second_runner_loads_the_programs_without_tracing_and_gives_the_same_numbers(tmp_path):
    trainer = _trainer()
    state = jax.jit(trainer.init)(jax.random.PRNGKey(0))
    want = ChunkRunner(trainer, "split")(state, 2)
    first = exported.ProgramExports(tmp_path)
    _equal(ChunkRunner(trainer, "split", exports=first)(state, 2), want)
    assert first.hits == [] and len(list(tmp_path.glob("*.exported"))) == 3  # two parts and the update

    traces = train_mod.TRACE_COUNT["iteration"]
    second = exported.ProgramExports(tmp_path)
    runner = ChunkRunner(trainer, "split", exports=second)
    note = runner.compile_ahead(state)
    assert note.startswith("compiled 3 programs in ") and ", 3 loaded from exported traces; compiling " in note, note
    assert runner.compile_ahead(state) is None  # compiled once
    _equal(runner(state, 2), want)
    assert second.hits == [*_collect_names(runner), "update"]
    assert train_mod.TRACE_COUNT["iteration"] == traces  # the update was not traced again
    assert int(runner(want[0], 1)[0].iteration) == 3  # and the loaded programs go on from their own output


@pytest.mark.processes
def test_parts_traced_in_worker_processes_are_lowered_here_with_the_same_numbers(tmp_path):
    trainer = _trainer()
    state = jax.jit(trainer.init)(jax.random.PRNGKey(0))
    want = ChunkRunner(trainer, "split")(state, 2)
    exports = exported.ProgramExports(tmp_path)
    runner = ChunkRunner(trainer, "split", exports=exports, trace_workers=2)
    note = runner.compile_ahead(state)
    names = _collect_names(runner)
    assert sorted(runner.traced_apart) == sorted(names) and exports.traced_apart == set(names)
    assert runner.loaded == [] and ", 0 loaded from exported traces, 2 traced in worker processes in " in note, note
    assert len(list(tmp_path.glob("*.exported"))) == 3  # the update is traced here, from the parts' output shapes
    _equal(runner(state, 2), want)
    again = ChunkRunner(trainer, "split", exports=exported.ProgramExports(tmp_path), trace_workers=2)
    again.compile(state, 2)
    assert again.traced_apart == {} and again.loaded == [*names, "update"]  # every entry there: no worker started
    beside = ChunkRunner(trainer, "split", exports=exports, trace_workers=2)  # the same exports: a later load is a hit
    beside.compile(state, 2)
    assert beside.traced_apart == {} and beside.loaded == [*names, "update"]


def _no_program():
    raise RuntimeError("no program here")


@pytest.mark.processes
def test_a_program_its_worker_cannot_trace_is_left_to_lower(tmp_path):
    exports = exported.ProgramExports(tmp_path)
    job = exported.ApartJob("broken", _no_program, (jnp.zeros(3),), {})
    with pytest.warns(UserWarning, match="broken not traced apart .RuntimeError: no program here.; traced here"):
        assert exports.export_apart([job], 1) == {}
    assert exports.traced_apart == set() and list(tmp_path.glob("*")) == []


def _slow_program():
    import time

    time.sleep(60)


@pytest.mark.processes
def test_a_worker_without_a_result_in_time_is_given_up_and_killed(tmp_path):
    exports = exported.ProgramExports(tmp_path)
    job = exported.ApartJob("slow", _slow_program, (jnp.zeros(3),), {})
    with pytest.warns(UserWarning, match=r"slow not traced apart \(no result in 2 s\); traced here"):
        assert exports.export_apart([job], 1, timeout_s=2.0) == {}
    assert exports.traced_apart == set()


def test_trace_processes_auto_only_on_an_accelerator_host_of_8_cores(monkeypatch):
    from ate_jax import programs

    assert programs.trace_processes(4, 2) == 2 and programs.trace_processes(4, 0) == 0
    with pytest.raises(ValueError, match="trace processes -1: must be >= 0"):
        programs.trace_processes(4, -1)
    monkeypatch.setattr(programs.os, "cpu_count", lambda: 16)
    assert programs.trace_processes(4) == 0  # the tests' CPU backend
    monkeypatch.setattr(programs.jax, "default_backend", lambda: "gpu")
    assert programs.trace_processes(4) == 4
    monkeypatch.setattr(programs.os, "cpu_count", lambda: 2)
    assert programs.trace_processes(4) == 0


def test_sweep_members_with_adversary_flags_load_their_own_programs(tmp_path):
    trainer = _trainer(n_epochs=2)
    state = _stack([jax.jit(trainer.init)(jax.random.PRNGKey(s)) for s in (0, 1)])
    results = []
    for flags in ([True, False], [False, True]):
        run = lambda: ChunkRunner(
            trainer, "split", members=True, adversary_on=jnp.asarray(flags), exports=exported.ProgramExports(tmp_path)
        )(state, 1)
        results.append(run())  # written
        _equal(run(), results[-1])  # loaded
    assert len(list(tmp_path.glob("update-members-*.exported"))) == 2  # the flags are closed over: a program each
    dropped = [np.abs(np.asarray(metrics.adversary.loss)).max(axis=-1) == 0 for _, metrics in results]
    assert dropped[0].tolist() == [False, True] and dropped[1].tolist() == [True, False]  # each its own flags


def test_the_key_follows_config_constants_and_input_shapes(tmp_path, monkeypatch):
    exports = exported.ProgramExports(tmp_path)
    config = to_dict(_trainer().config)
    args = (jnp.zeros((3, 2)), {"a": jnp.zeros(4, jnp.int32)})
    key = exports.key("update", config, {}, args)
    assert key == exported.ProgramExports(tmp_path).key("update", dict(config), {}, args)
    others = [
        exports.key("collect-0", config, {}, args),
        exports.key("update", {**config, "latent_length": config["latent_length"] + 1}, {}, args),
        exports.key("update", {**config, "env_options": "n_variations=50"}, {}, args),
        exports.key("update", config, {"adversary_on": np.asarray([True, False])}, args),
        exports.key("update", config, {}, (jnp.zeros((3, 3)), {"a": jnp.zeros(4, jnp.int32)})),
        exports.key("update", config, {}, (jnp.zeros((3, 2)), {"a": jnp.zeros(4, jnp.float32)})),
        exports.key("update", config, {}, (jnp.zeros((3, 2)), {"b": jnp.zeros(4, jnp.int32)})),
    ]
    assert len({key, *others}) == 1 + len(others)
    exports.source = "edited"
    assert exports.key("update", config, {}, args) != key
    monkeypatch.setenv("XLA_FLAGS", os.environ.get("XLA_FLAGS", "") + " --xla_gpu_enable_command_buffer=+WHILE")
    assert exported.ProgramExports(tmp_path).key("update", config, {}, args) != key  # cholesky=auto traces by XLA_FLAGS


def test_an_unreadable_entry_is_traced_again_and_replaced(tmp_path):
    trainer = _trainer()
    state = jax.jit(trainer.init)(jax.random.PRNGKey(0))
    want = ChunkRunner(trainer, "split", exports=exported.ProgramExports(tmp_path))(state, 1)
    update = next(tmp_path.glob("update-*.exported"))
    update.write_bytes(b"truncated")
    again = exported.ProgramExports(tmp_path)
    _equal(ChunkRunner(trainer, "split", exports=again)(state, 1), want)
    runner = ChunkRunner(trainer, "split", exports=exported.ProgramExports(tmp_path))
    assert again.hits == _collect_names(runner)
    runner.compile(state, 1)
    assert runner._exports.hits == [*_collect_names(runner), "update"]


def test_a_program_jax_cannot_export_is_lowered_as_it_is(tmp_path, monkeypatch):
    trainer = _trainer()
    state = jax.jit(trainer.init)(jax.random.PRNGKey(0))
    want = ChunkRunner(trainer, "split")(state, 1)

    def refuse(*args, **kwargs):
        raise ValueError(
            "Cannot serialize code with custom calls whose targets have no compatibility guarantees: some_kernel"
        )

    monkeypatch.setattr(jax.export, "export", refuse)
    exports = exported.ProgramExports(tmp_path)
    with pytest.warns(UserWarning, match="not exported"):
        got = ChunkRunner(trainer, "split", exports=exports)(state, 1)
    _equal(got, want)
    assert sorted(exports.failures) == sorted([*_collect_names(ChunkRunner(trainer, "split")), "update"])
    assert list(tmp_path.glob("*.exported")) == []


def test_an_entry_that_would_run_code_is_refused_and_traced_again(tmp_path):
    import os
    import pickle

    trainer = _trainer()
    state = jax.jit(trainer.init)(jax.random.PRNGKey(0))
    ChunkRunner(trainer, "split", exports=exported.ProgramExports(tmp_path)).compile(state, 1)
    update = next(tmp_path.glob("update-*.exported"))

    class Payload:
        def __reduce__(self):
            return os.system, ("touch " + str(tmp_path / "ran"),)

    update.write_bytes(pickle.dumps({"module": b"", "out_tree": Payload()}))
    again = exported.ProgramExports(tmp_path)
    ChunkRunner(trainer, "split", exports=again).compile(state, 1)
    assert not (tmp_path / "ran").exists()
    assert "update" not in again.hits  # refused, traced again and rewritten
    last = exported.ProgramExports(tmp_path)
    ChunkRunner(trainer, "split", exports=last).compile(state, 1)
    assert "update" in last.hits


def test_a_second_training_run_beside_the_first_loads_its_traces(tmp_path, capsys, cli_cache_folder):
    """The train CLI keeps the traces in <out's parent>/.jax-cache/exported and says what it loaded, and that the
    compilation cache served each compile."""
    from experiments import train as cli
    from tests.test_cli import TINY

    argv = ["--env", "pointmass", "--programs", "split", *TINY]
    assert cli.main([*argv, "--out", str(tmp_path / "a")]) == 0
    first = capsys.readouterr().out
    assert cli.main([*argv, "--out", str(tmp_path / "b")]) == 0
    second = capsys.readouterr().out
    assert "compiled 2 programs in " in first and ", 0 loaded from exported traces; compiling " in first, first
    assert ", 2 loaded from exported traces; compiling " in second, second
    assert second.count(" (cache hit: ") == 2, second  # and both programs' compiles hit the compilation cache
    assert len(list((tmp_path / ".jax-cache" / "exported").glob("*.exported"))) == 2  # the one part and the update
    summaries = [json.loads((tmp_path / run / "summary.json").read_text()) for run in ("a", "b")]
    assert summaries[0]["eval_return_mean"] == summaries[1]["eval_return_mean"]


def test_a_second_fused_run_loads_its_program_and_ends_with_the_same_parameters(tmp_path, cli_cache_folder):
    """A fused program (PointMass's) is kept too: a second run beside the first traces no training iteration,
    lowers the exported one and ends bitwise where the first did."""
    from experiments import train as cli
    from experiments.analyze import load_run
    from tests.test_cli import TINY

    argv = ["--env", "pointmass", "--programs", "fused", *TINY]
    assert cli.main([*argv, "--out", str(tmp_path / "a")]) == 0
    traces, loaded = train_mod.TRACE_COUNT["iteration"], exported.LOADED.copy()
    assert cli.main([*argv, "--out", str(tmp_path / "b")]) == 0
    assert train_mod.TRACE_COUNT["iteration"] == traces
    new = exported.LOADED - loaded
    assert new and all(name.startswith("fused-") for name in new), new
    _equal(load_run(tmp_path / "b")[1], load_run(tmp_path / "a")[1])
