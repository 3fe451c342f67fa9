"""A chunk of iterations as one fused program or as one program per env part: the same numbers.

The stand-in for MT5's physics batches is PointMass's four goals split into two parts of two tasks
(SceneBatch without MJX), so these tests compile in seconds; tests/test_metaworld_multitask.py runs
the split on real scenes."""

import dataclasses
import re
from dataclasses import dataclass
from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ate_jax.config import check_programs, preset
from ate_jax.programs import ChunkRunner, cache_note, part_groups, resolve_programs
from ate_jax.rollout import concatenate, rollout
from ate_jax.train import make_trainer
from envs.base import EnvState
from envs.metaworld.multitask import SceneBatch
from envs.point_mass import PointMass
from envs.wrappers import AutoReset, EpisodeLimit, Wrapper, compose


@dataclass(frozen=True)
class ShiftTask(Wrapper):
    """Task id + shift: part 1's scene ids 0, 1 are PointMass's goals 2, 3."""

    shift: int = 0

    def reset(self, key: jax.Array, task_id: jax.Array) -> EnvState:
        return self.env.reset(key, task_id + self.shift)


@dataclass(frozen=True)
class TwoPartPointMass:
    """PointMass as a task set of two physics batches (goals 0-1 and 2-3), each a part of the batch."""

    env: PointMass = PointMass(max_episode_steps=20)

    tasks = PointMass.tasks
    obs_size = PointMass.obs_size
    action_size = PointMass.action_size
    action_bound = PointMass.action_limit

    @property
    def max_episode_steps(self) -> int:
        return self.env.max_episode_steps

    def compose(self, episodes_per_task: int, auto_reset: bool = True) -> SceneBatch:
        scene = lambda shift: AutoReset(EpisodeLimit(ShiftTask(self.env, shift), self.max_episode_steps))
        return SceneBatch(
            (scene(0), scene(2)), ((0, 1), (2, 3)), (1, 1, 1, 1), self.tasks, episodes_per_task, self.max_episode_steps
        )


def _trainer(algo="ate-ppo", **changes):
    # the MLP critic: the ridge baseline's coefficients are ill-conditioned (t^3 features), so the two
    # programs' rounding moves them by 1e-2 while its predictions agree
    config = preset(f"pointmass/{algo}").replace(
        batch_size=20 * 4 * 2, opt_epochs=2, log_every=2, baseline="mlp", **changes
    )
    return make_trainer(config, TwoPartPointMass())


def _close(got, want, atol=1e-4, rtol=1e-3):
    """Two programs sum in different orders; Adam then scales the rounding of near-zero gradient
    components up to parameter steps, so after two iterations weights agree to ~1e-5, not bitwise. A
    wrong key, slice or order differs by 1e-2 and more."""
    for g, w in zip(jax.tree.leaves(got), jax.tree.leaves(want)):
        np.testing.assert_allclose(np.asarray(g, np.float64), np.asarray(w, np.float64), rtol=rtol, atol=atol)


def _close_metrics(got, want):
    """Every metric as `_close` but the baseline's explained variance, 1 - var(G - V) / var(G): with the
    sparse reward var(G) is tiny, and the relative difference of the two programs is larger."""
    ev = lambda m: m.baseline_explained_variance
    _close(got.replace(baseline_explained_variance=0.0), want.replace(baseline_explained_variance=0.0))
    np.testing.assert_allclose(np.asarray(ev(got)), np.asarray(ev(want)), rtol=1e-3)


def test_rollouts_of_the_parts_concatenated_are_the_rollout_of_the_batch():
    trainer = _trainer()
    batch = trainer.env
    assert [p.span for p in batch.parts] == [(0, 8), (4, 8)] and [p.n_envs for p in batch.parts] == [4, 4]
    np.testing.assert_array_equal(np.concatenate([p.task_ids for p in batch.parts]), batch.task_ids)
    params = trainer.init(jax.random.PRNGKey(0)).params
    key = jax.random.PRNGKey(1)
    whole = jax.jit(lambda k: rollout(trainer.networks, params, batch, k))(key)
    parts = [jax.jit(lambda k, p=p: rollout(trainer.networks, params, p, k))(key) for p in batch.parts]
    _close(concatenate(parts), whole, atol=1e-6, rtol=1e-6)
    goals = np.asarray(whole.obs[:, 0, :])  # the reset obs: distance 3 to each goal, from the origin
    np.testing.assert_allclose(goals[:, 2], 3.0, atol=1e-6)
    assert len(np.unique(np.round(np.asarray(whole.latent), 5), axis=0)) == 8  # 8 episodes, 8 latent draws


def test_split_chunks_give_the_fused_chunks_numbers():
    trainer = _trainer()
    state = jax.jit(trainer.init)(jax.random.PRNGKey(0))
    fused, split = ChunkRunner(trainer, "fused"), ChunkRunner(trainer, "split")
    assert (fused.program, split.program) == ("fused", "split")
    want_state, want_metrics = fused(state, 2)
    got_state, got_metrics = split(state, 2)
    assert got_metrics.train_return.shape == want_metrics.train_return.shape == (2, 4)
    _close_metrics(got_metrics, want_metrics)
    _close(got_state, want_state)
    again_state, _ = split(got_state, 1)  # compiled once: the next chunk reuses the programs
    assert int(again_state.iteration) == 3


@pytest.mark.parametrize("groups", ["split:down+left,up+right", "split:left+up+down+right"])
def test_parts_grouped_into_programs_give_the_split_numbers(groups):
    """One program per part (the groups given in another order), or both parts in one program stepped
    together: each part's envs, noise and resets are the same, and the update gets them in order."""
    trainer = _trainer()
    state = jax.jit(trainer.init)(jax.random.PRNGKey(0))
    grouped = ChunkRunner(trainer, groups)
    assert grouped.program == "split"
    assert grouped.part_labels == (["up+right", "down+left"] if "," in groups else ["up+right+down+left"])
    want_state, want_metrics = ChunkRunner(trainer, "split")(state, 2)
    got_state, got_metrics = grouped(state, 2, timed=True)
    _close(got_state, want_state, atol=1e-6, rtol=1e-6)
    _close_metrics(got_metrics, want_metrics)
    assert set(grouped.seconds) == {*grouped.part_labels, "update"}


MT5_PARTS = [SimpleNamespace(label=t) for t in ("push", "window-open+window-close", "drawer-open", "drawer-close")]


@pytest.mark.parametrize(
    "groups, message",
    [
        ("split:push+window-open+window-close", "no group holds drawer-open"),
        ("split:push+window-open,window-close,drawer-open+drawer-close", "window-open+window-close step as one"),
        ("split:push+drawer-open,window-open+window-close+drawer-close", "a group's parts must be consecutive"),
        ("split:push,north", "no task 'north' (the parts in order: push, window-open+window-close, drawer-open"),
        ("split:push+push,window-open+window-close+drawer-open+drawer-close", "a task named twice"),
        ("split:push,", "an empty task name or group"),
        ("splits", "expected one of auto, fused, split, or split:TASK+TASK"),
    ],
)
def test_a_bad_grouping_is_refused_with_the_reason(groups, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        check_programs(groups)
        part_groups(MT5_PARTS, groups)


def test_groups_of_consecutive_parts_come_in_the_parts_order():
    text = "split:drawer-open+drawer-close,push+window-open+window-close"
    assert part_groups(MT5_PARTS, text) == [(0, 1), (2, 3)]
    assert part_groups(MT5_PARTS, "split") == [(0,), (1,), (2,), (3,)]


def test_split_sweep_members_with_their_own_adversary_flags():
    """A fused TE-PPO + ATE-PPO sweep batch (members vmapped, adversary on / off per member), split per part
    and with both parts in one group."""
    from ate_jax.sweep import _stack

    trainer = _trainer(n_epochs=2)
    state = _stack([jax.jit(trainer.init)(jax.random.PRNGKey(s)) for s in (0, 1)])
    flags = jnp.asarray([True, False])
    want = ChunkRunner(trainer, "fused", members=True, adversary_on=flags)(state, 2)
    for programs in ("split", "split:up+right+down+left"):
        got = ChunkRunner(trainer, programs, members=True, adversary_on=flags)(state, 2)
        assert got[1].train_return.shape == (2, 2, 4)  # [members, iterations, tasks]
        _close(got[0], want[0])
        _close_metrics(got[1], want[1])
        assert float(jnp.abs(got[1].adversary.loss[1]).max()) == 0.0  # the TE-PPO member's adversary is dropped


def test_auto_splits_only_a_batch_of_several_parts_on_an_unsharded_env_axis():
    assert resolve_programs(_trainer()) == "split"
    plain = make_trainer(preset("pointmass/te-ppo").replace(batch_size=400), PointMass())
    assert len(compose(PointMass(), 1).parts) == 1 and resolve_programs(plain) == "fused"
    sharded = dataclasses.replace(_trainer(), env_sharding=object())
    assert resolve_programs(sharded) == "fused"
    with pytest.raises(ValueError, match="sharded"):
        resolve_programs(sharded, "split")
    with pytest.raises(ValueError, match="programs='both'"):
        resolve_programs(plain, "both")


@pytest.mark.parametrize("members", [False, True])
@pytest.mark.parametrize("env_parts", [2, 1])
def test_evaluation_per_part_equals_the_one_program(members, env_parts):
    """Split over parts or not, members stepped as one flat env batch equal jax.vmap over members."""
    from ate_jax.evaluate import evaluate_program, make_evaluate
    from ate_jax.sweep import _stack

    trainer = (
        _trainer() if env_parts == 2 else make_trainer(preset("pointmass/ate-ppo").replace(batch_size=400), PointMass())
    )
    env, nets = trainer.base_env, trainer.networks
    assert len(compose(env, 3).parts) == env_parts
    params = trainer.init(jax.random.PRNGKey(0)).params
    key = jax.random.PRNGKey(5)
    one = jax.jit(make_evaluate(nets, env, 3))
    if members:
        params, key = _stack([params, trainer.init(jax.random.PRNGKey(1)).params]), jax.random.split(key, 2)
        one = jax.jit(jax.vmap(make_evaluate(nets, env, 3), in_axes=(0, 0, None)))
    for deterministic in (True, False):
        got = evaluate_program(nets, env, 3, members=members)(params, key, jnp.asarray(deterministic))
        _close(got, one(params, key, jnp.asarray(deterministic)), atol=1e-6, rtol=1e-6)
        assert got[1].obs.shape[int(members)] == 4 * 3  # episodes: 4 tasks x 3


def test_timed_split_chunk_reports_each_program_and_changes_nothing():
    trainer = _trainer()
    state = jax.jit(trainer.init)(jax.random.PRNGKey(0))
    runner = ChunkRunner(trainer, "split")
    runner.compile(state, 2)
    assert sorted(runner.compile_seconds) == ["down+left", "up+right", "update"]
    assert all(t["trace_s"] > 0 and t["compile_s"] > 0 for t in runner.compile_seconds.values())
    plain = runner(state, 2)
    timed = runner(state, 2, timed=True)
    assert list(runner.seconds) == ["up+right", "down+left", "update"] and all(v > 0 for v in runner.seconds.values())
    _close(timed, plain, atol=0, rtol=0)  # the same compiled programs, only waited for


def test_a_chunk_called_while_its_programs_compile_gives_the_compiled_ahead_numbers():
    """The training loop starts the compiles and calls the chunk at once: its first iteration launches
    each part once compiled, and the compile line comes when the last program has compiled."""
    trainer = _trainer()
    state = jax.jit(trainer.init)(jax.random.PRNGKey(0))
    ahead = ChunkRunner(trainer, "split")
    ahead.compile(state, 2)
    lines = []
    started = ChunkRunner(trainer, "split")
    started.start_compile(state, report=lines.append)
    started.start_compile(state, report=lines.append)  # once under way, not started again
    assert lines == []
    got = started(state, 2)
    assert len(lines) == 1 and lines[0].startswith("compiled 3 programs in "), lines
    ended = max(t["end_s"] for t in started.compile_seconds.values())
    assert ended >= max(t["compile_s"] for t in started.compile_seconds.values())
    _close(got, ahead(state, 2), atol=0, rtol=0)
    started(got[0], 1)
    assert len(lines) == 1  # compiled once


def test_launch_as_compiled_launches_each_program_once_it_has_compiled():
    import concurrent.futures
    import threading
    import time

    from ate_jax.programs import launch_as_compiled

    futures = [concurrent.futures.Future() for _ in range(3)]
    launched = []

    def finish_in_order(order):  # each compile ends once the programs done before it have launched
        deadline = time.monotonic() + 30  # a launch that never comes ends the wait, and the test fails
        for k, i in enumerate(order):
            while len(launched) <= k and time.monotonic() < deadline:
                time.sleep(0.001)
            futures[i].set_result(i + 1)

    futures[2].set_result(3)
    thread = threading.Thread(target=finish_in_order, args=([0, 1],))
    thread.start()
    out = launch_as_compiled(futures, lambda i, program: launched.append(i) or 10 * program)
    thread.join()
    assert launched == [2, 0, 1] and out == [10, 20, 30]  # launched as compiled, returned in list order
    launched.clear()
    assert launch_as_compiled(futures, lambda i, program: launched.append(i) or program) == [1, 2, 3]
    assert launched == [0, 1, 2]  # all compiled: in list order


def test_reset_state_depends_on_the_key_so_a_members_vmap_batches_every_leaf():
    """rollout._depending_on: the same numbers, and under vmap even a constant leaf comes out batched
    (so the step scan's carry is batched at entry and its body is batched once, not twice)."""
    from ate_jax.rollout import _depending_on

    tree = {
        "time": jnp.zeros(()),
        "count": jnp.ones(3, jnp.int32),
        "flag": jnp.asarray([True, False]),
        "key": jax.random.key(1),
    }
    same = _depending_on(tree, jax.random.PRNGKey(7))
    for name in ("time", "count", "flag"):
        np.testing.assert_array_equal(same[name], tree[name])
        assert same[name].dtype == tree[name].dtype
    keys = jax.random.split(jax.random.PRNGKey(0), 4)
    for name in ("time", "count", "flag"):
        np.testing.assert_array_equal(
            jax.vmap(lambda k: tree[name], out_axes=None)(keys), tree[name]
        )  # a constant: unbatched
        with pytest.raises(ValueError, match="out_axes"):  # now batched: vmap refuses to leave it unmapped
            jax.vmap(lambda k: _depending_on(tree, k)[name], out_axes=None)(keys)


def test_compiling_in_order_lowers_one_at_a_time_in_list_order():
    import threading

    from ate_jax.programs import compiling_in_order

    seen = []

    def lowering(name, f):
        def lower(done):
            seen.append((name, len(done), threading.get_ident()))  # the programs lowered before this one
            return jax.jit(f).lower(jnp.ones(3))

        return name, lower

    futures, seconds = compiling_in_order(
        [lowering("double", lambda x: 2 * x), lowering("square", lambda x: x * x), lowering("sum", jnp.sum)]
    )
    programs = [f.result() for f in futures]
    assert [(n, k) for n, k, _ in seen] == [("double", 0), ("square", 1), ("sum", 2)]
    assert {t for _, _, t in seen} == {threading.get_ident()}  # lowered in the calling thread, never two at once
    np.testing.assert_allclose(programs[1](jnp.full(3, 3.0)), 9.0)
    assert float(programs[2](jnp.ones(3))) == 3.0
    assert sorted(seconds) == ["double", "square", "sum"] and all(t["compile_s"] > 0 for t in seconds.values())


def test_a_restored_state_loads_the_program_its_fresh_state_compiled(tmp_path):
    """A restored checkpoint's arrays are committed to their device and a fresh state's are not, which jax
    turns into other compile options and so another persistent-cache key: a resumed run would compile every
    program again. The runner places both alike, so the resumed runner loads what the fresh one compiled."""
    from jax._src import monitoring

    from ate_jax import checkpoint

    trainer = _trainer()
    fresh = jax.jit(trainer.init)(jax.random.PRNGKey(0))
    checkpoint.save(tmp_path, 1, fresh, {"env": "pointmass"}, [{"iteration": 1.0}])
    restored, _ = checkpoint.restore(tmp_path, fresh, {"env": "pointmass"})
    ChunkRunner(trainer, "fused").compile(fresh, 1)
    events = []
    listener = lambda event, **_: events.append(event)  # noqa: E731
    monitoring.register_event_listener(listener)
    try:
        ChunkRunner(trainer, "fused").compile(restored, 1)
    finally:
        monitoring.unregister_event_listener(listener)
    assert (events.count("/jax/compilation_cache/cache_hits"), events.count("/jax/compilation_cache/cache_misses")) == (
        1,
        0,
    )


def test_the_compile_line_says_what_the_persistent_cache_did():
    """Each program's compile in the progress line: a hit with its seconds to the lookup and to load, or a miss."""
    hit = {"cache": "hit", "cache_key_s": 1.23, "cache_read_s": 24.04, "compile_s": 25.5}
    assert cache_note(hit) == " (cache hit: 1.2 s to the lookup, 24.0 s to load)"
    assert cache_note({"cache": "miss", "cache_key_s": 0.1, "compile_s": 169.0}) == " (cache miss)"
    assert cache_note({"compile_s": 3.0}) == ""  # no persistent cache
