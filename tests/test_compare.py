"""ate_jax.stats and experiments.compare on small made-up sweeps."""

import csv
import json

import numpy as np
import pytest

from ate_jax import stats
from experiments import compare

TASKS = ("a", "b")


def test_bootstrap_interval_holds_the_mean_and_narrows_with_more_seeds():
    rng = np.random.default_rng(0)
    few, many = rng.normal(1.0, 1.0, 5), rng.normal(1.0, 1.0, 200)
    for x in (few, many):
        lo, hi = stats.bootstrap_ci(x)
        assert lo < x.mean() < hi
    assert np.ptp(stats.bootstrap_ci(many)) < np.ptp(stats.bootstrap_ci(few))


def test_tests_separate_what_differs_and_not_what_does_not():
    assert stats.welch_p([1.0, 1.1, 0.9, 1.05], [5.0, 5.1, 4.9, 5.05]) < 1e-4
    assert stats.welch_p([1.0, 1.1, 0.9], [1.0, 1.1, 0.9]) == pytest.approx(1.0)
    assert stats.welch_p([0.0, 0.0], [0.0, 0.0]) == 1.0
    assert stats.fisher_p(45, 50, 5, 50) < 1e-10 and stats.fisher_p(10, 50, 10, 50) == pytest.approx(1.0)
    # every unit of a finds the goal at step 1, none of b ever does
    assert stats.logrank_p([1] * 10, [True] * 10, [9] * 10, [False] * 10) < 1e-3
    assert stats.logrank_p([1, 2, 3], [True] * 3, [1, 2, 3], [True] * 3) == pytest.approx(1.0)
    assert "not significant" in stats.verdict(0.3) and "not significant" not in stats.verdict(0.01)


def test_welch_interval_of_a_difference_is_the_welch_satterthwaite_t_interval():
    from scipy import stats as sps

    a, b = np.array([0.2, 0.4, 0.3, 0.5]), np.array([0.1, 0.1, 0.3])
    va, vb = a.var(ddof=1) / a.size, b.var(ddof=1) / b.size
    df = (va + vb) ** 2 / (va**2 / (a.size - 1) + vb**2 / (b.size - 1))
    half = sps.t.ppf(0.975, df) * np.sqrt(va + vb)
    d = a.mean() - b.mean()
    assert stats.welch_difference_ci(a, b) == pytest.approx((d - half, d + half))
    assert stats.welch_difference_ci(a, b, level=0.5)[1] < d + half  # a lower level, a narrower interval
    assert stats.welch_difference_ci([0.2, 0.2], [0.0, 0.0]) == (pytest.approx(0.2), pytest.approx(0.2))
    assert all(np.isnan(stats.welch_difference_ci([0.2], [0.0, 0.1])))


def test_rank_correlation_sees_a_monotone_relation_and_none_in_a_constant():
    rho, p = stats.spearman([1, 10, 1000, 100], [0.1, 0.2, 0.4, 0.3])
    assert rho == pytest.approx(1.0) and p < 0.01
    assert stats.spearman([1, 10, 100, 1000], [0.4, 0.3, 0.2, 0.1])[0] == pytest.approx(-1.0)
    assert all(np.isnan(stats.spearman([1, 1, 1], [0.1, 0.2, 0.3])))
    assert all(np.isnan(stats.spearman([1, 2], [0.1, 0.2])))  # too few pairs


def _member(folder, algo, seed, success, first_hit):
    run = folder / algo / f"s{seed}"
    run.mkdir(parents=True)
    steps = np.arange(1, 6) * 1000
    with open(run / "metrics.csv", "w", newline="") as f:
        keys = ["env_steps"] + [f"train_success/{t}" for t in TASKS] + [k for k, _ in compare.DIAGNOSTICS]
        w = csv.DictWriter(f, keys)
        w.writeheader()
        for i, s in enumerate(steps):
            w.writerow(
                {
                    "env_steps": s,
                    **{f"train_success/{t}": float(i >= first_hit) for t in TASKS},
                    **{k: 0.5 for k, _ in compare.DIAGNOSTICS},
                }
            )
    per_task = {t: {"success": success, "return_mean": 1.0} for t in TASKS}
    for mode in ("deterministic", "stochastic"):
        body = {"episodes": 10, "success_mean": success, "return_mean": 1.0, "per_task": per_task}
        (run / f"eval-native{'-stochastic' if mode == 'stochastic' else ''}.json").write_text(json.dumps(body))
    summary = {
        "algo": algo,
        "train_success_mean": success,
        "eval": {
            m: {"success_mean": success, "return_mean": 10 * success, "per_task": per_task}
            for m in ("deterministic", "stochastic")
        },
    }
    (run / "summary.json").write_text(json.dumps(summary))
    (run / "config.json").write_text(json.dumps({"config": {"eval_episodes": 10}}))


def test_sweep_comparison_tables_tests_and_first_discovery(tmp_path):
    for seed in range(3):
        _member(tmp_path, "te-ppo", seed, 0.9, first_hit=1)
        _member(tmp_path, "ate-ppo", seed, 0.1, first_hit=99)  # never succeeds in training
    assert compare.main(["--sweep", str(tmp_path), "--paper-success", "te-ppo=0.2,ate-ppo=0.41"]) == 0
    out = json.loads((tmp_path / "comparison.json").read_text())
    stoch = out["comparison"]["native"]["stochastic"]["mean"]
    assert stoch["te-ppo"]["mean"] == pytest.approx(0.9) and stoch["ate-ppo"]["mean"] == pytest.approx(0.1)
    assert stoch["pooled"]["te-ppo"] == {"successes": 54, "episodes": 60} and stoch["fisher_p"] < 1e-6
    assert (
        out["first_success"]["te-ppo"]["fraction_found"] == 1.0
        and out["first_success"]["ate-ppo"]["fraction_found"] == 0.0
    )
    assert out["first_success"]["logrank_p"] < 1e-3
    for name in ("comparison.md", "task_curves.png", "diagnostics.png", "discovery.png", "evaluations.json"):
        assert (tmp_path / name).stat().st_size > 0


def _add_ratios(run, protagonist, adversary, outside, mass):
    """The ratio means of metrics.csv (the largest at the last row) and an analyze --saturation file."""
    with open(run / "metrics.csv") as f:
        rows = list(csv.DictReader(f))
    for i, row in enumerate(rows):
        row["protagonist/surrogate/ratio_mean"] = 1.0 if i < len(rows) - 1 else protagonist
        row["adversary/surrogate/ratio_mean"] = 0.0 if adversary == 0 else (1.0 if i else adversary)
    with open(run / "metrics.csv", "w", newline="") as f:
        w = csv.DictWriter(f, list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    step = {"shift_in_encoder_stds": 0.1, **{s: {"outside_clip": [outside[s]] * len(TASKS)} for s in outside}}
    scale = {"protagonist": protagonist, "adversary": adversary}  # stand-ins: they grow with the ratio
    result = {"mass_outside": [mass] * len(TASKS), "latent_step": step, "adam_gradient_scale": scale}
    (run / "saturation.json").write_text(json.dumps(result))


def test_ratio_section_gives_each_seeds_largest_ratio_and_the_latent_step(tmp_path):
    for seed in range(3):
        for algo, prot, adv, mean_out in (("te-ppo", 1.0, 0.0, 0.0), ("ate-ppo", 10.0 ** (seed + 2), 1e5, 0.5)):
            _member(tmp_path, algo, seed, 0.5, first_hit=1)
            outside = {"mean": mean_out + 0.01 * seed, "reparameterized": mean_out / 2 + 0.01 * seed}
            _add_ratios(tmp_path / algo / f"s{seed}", prot, adv, outside, mass=0.3 + 0.1 * (algo == "ate-ppo"))
    assert compare.main(["--sweep", str(tmp_path)]) == 0
    ratio = json.loads((tmp_path / "comparison.json").read_text())["ratio"]
    protagonist = ratio["largest protagonist ratio mean logged"]
    assert protagonist["per_seed"] == {"te-ppo": [1.0] * 3, "ate-ppo": [100.0, 1000.0, 10000.0]}
    assert protagonist["welch_p"] < 0.05  # over log10: 0 against 2, 3, 4
    adversary = ratio["largest adversary ratio mean logged"]
    assert adversary["per_seed"] == {"ate-ppo": [1e5] * 3} and "welch_p" not in adversary  # TE-PPO's never ran
    under_mean = ratio["ratios beyond the clip after a 0.1-std latent step, scored under the encoder mean"]
    assert under_mean["per_seed"]["ate-ppo"] == pytest.approx([0.5, 0.51, 0.52]) and under_mean["welch_p"] < 1e-3
    sampled = ratio["ratios beyond the clip after a 0.1-std latent step, scored under the sampled latent"]
    assert sampled["per_seed"]["ate-ppo"] == pytest.approx([0.25, 0.26, 0.27])
    assert ratio["action mass beyond the env's clip at the reset states"]["per_seed"]["te-ppo"] == [0.3] * 3
    scale = ratio["the protagonist's Adam gradient scale at the end (largest RMS gradient)"]
    assert scale["per_seed"]["ate-ppo"] == [100.0, 1000.0, 10000.0] and scale["welch_p"] < 0.05
    assert list(ratio["the adversary's Adam gradient scale at the end (largest RMS gradient)"]["per_seed"]) == [
        "ate-ppo"
    ]
    text = (tmp_path / "comparison.md").read_text()
    assert "| largest adversary ratio mean logged | - | 1e+05, 1e+05, 1e+05 |  |" in text
    (tmp_path / "te-ppo/s0/saturation.json").unlink()  # one member without it: no reset-state rows
    assert compare.main(["--sweep", str(tmp_path)]) == 0
    assert list(json.loads((tmp_path / "comparison.json").read_text())["ratio"]) == [k for _, k in compare.RATIO_MAXIMA]


def test_ablation_table_against_a_baseline(tmp_path, capsys):
    for variant, success in (("base", 0.1), ("fixed", 0.9)):
        for seed in range(3):
            _member(tmp_path / variant, "ate-ppo", seed, success + 0.01 * seed, first_hit=1)
            if variant == "base":  # its ratios strayed: the largest logged per seed lands in the row
                _add_ratios(tmp_path / variant / "ate-ppo" / f"s{seed}", 10.0**seed, 5.0, {}, mass=0.5)
    assert compare.main(["--ablation", str(tmp_path), "--against", "base"]) == 0
    rows = json.loads((tmp_path / "ablation.json").read_text())
    assert rows["fixed"]["welch_p_return"]["base"] < 1e-3 and "base" not in rows["base"]["welch_p_return"]
    assert rows["base"]["protagonist/surrogate/ratio_mean/largest"] == [1.0, 10.0, 100.0]
    assert "protagonist/surrogate/ratio_mean/largest" not in rows["fixed"]  # its log has no ratio columns
    assert "| 10 [1, 100] | 5 [5, 5] |" in (tmp_path / "ablation.md").read_text()
    assert compare.main(["--ablation", str(tmp_path), "--against", "nope"]) == 2
    assert capsys.readouterr().err.strip().startswith("error: --against nope")


def _transfer_member(folder, task, source, seed, ret, with_summary):
    run = folder / f"{task}-from-{source}" / "te-ppo" / f"s{seed}"
    run.mkdir(parents=True)
    with open(run / "metrics.csv", "w", newline="") as f:
        w = csv.DictWriter(f, ["iteration", "train_return/mean", "train_success/mean"])
        w.writeheader()
        w.writerow({"iteration": 1, "train_return/mean": 0.0, "train_success/mean": 0.0})
        w.writerow({"iteration": 2, "train_return/mean": ret / 2, "train_success/mean": 0.5})
    body = {"episodes": 1, "return_mean": ret, "success_mean": 0.25, "per_task": {}}
    (run / "eval-native.json").write_text(json.dumps(body))
    if with_summary:
        ev = {"return_mean": ret + 1, "success_mean": 0.5, "per_task": {}}
        (run / "summary.json").write_text(json.dumps({"eval": {"deterministic": ev, "stochastic": ev}}))


def test_transfer_table_reads_every_source_and_tests_the_two(tmp_path):
    for seed in range(3):
        _transfer_member(tmp_path, "push-wall", "te-ppo", seed, 10.0 + seed, with_summary=True)
        _transfer_member(tmp_path, "push-wall", "ate-ppo", seed, 30.0 + seed, with_summary=False)
        _transfer_member(tmp_path, "faucet-open", "te-ppo", seed, 5.0, with_summary=False)
    result, text = compare.transfer(tmp_path)
    te, ate = result["cells"]["push-wall-from-te-ppo"], result["cells"]["push-wall-from-ate-ppo"]
    assert te["native_deterministic_return"]["per_seed"] == [10.0, 11.0, 12.0]
    assert te["train_return"]["mean"] == pytest.approx(5.5)  # the last row: halves of 10, 11, 12
    assert te["mjx_deterministic_return"]["mean"] == pytest.approx(12.0)
    assert "mjx_deterministic_return" not in ate and "native_stochastic_return" not in ate
    assert tuple(ate["paper_return"]) == (2.69, 0.18)
    assert set(result["tests"]) == {"push-wall"}  # faucet-open has one source only
    assert result["tests"]["push-wall"]["welch_p_native_return"] < 1e-3
    assert "| push-wall | ate-ppo | 3 | 31.00 [" in text and "| faucet-open | te-ppo | 3 |" in text

    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(compare.UsageError, match="^--transfer .*: no <task>-from-<algo>/te-ppo/s<seed>/ folders"):
        compare.transfer(empty)


def test_undiscovered_share_falls_at_each_first_success_and_never_solved_pairs_stay():
    from experiments.compare import undiscovered

    grid = np.array([0.0, 10.0, 20.0, 30.0])
    got = undiscovered([10.0, 20.0, 30.0], [True, True, False], grid)
    np.testing.assert_allclose(got, [1.0, 2 / 3, 1 / 3, 1 / 3])


POOLED = ["results/mt5-k50", "results/mt5-k50-grouped", "results/mt5-k50-s3"]  # seeds 0-2 twice, then 3-5
INDEPENDENT = ["results/mt5-k50-grouped", "results/mt5-k50-s3"]  # seeds 0-2 and 3-5 of one code: independent runs


def test_pooled_sweeps_are_every_run_together_and_the_committed_table_is_what_they_give(tmp_path, capsys):
    """--pool: each algorithm's runs are the sweeps' per-seed values in turn, Welch over them, Fisher over the summed
    episodes, the seeds repeated across sweeps named, the ratio rows' runs in turn."""
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    folders = [root / f for f in POOLED]
    result = compare.pool(folders)
    sweeps = [json.loads((f / "comparison.json").read_text())["comparison"]["native"] for f in folders]
    for mode in ("deterministic", "stochastic"):
        cell = result["native"][mode]["mean"]
        runs = {a: [v for s in sweeps for v in s[mode]["mean"][a]["per_seed"]] for a in compare.ALGOS}
        assert cell["te-ppo"]["per_run"] == runs["te-ppo"] and len(runs["ate-ppo"]) == 9
        assert cell["welch_p"] == pytest.approx(stats.welch_p(runs["te-ppo"], runs["ate-ppo"]))
        assert cell["te-ppo"]["mean"] == pytest.approx(np.mean(runs["te-ppo"]))
    pooled = result["native"]["stochastic"]["drawer-close"]["pooled"]["ate-ppo"]
    assert pooled == {
        k: sum(s["stochastic"]["drawer-close"]["pooled"]["ate-ppo"][k] for s in sweeps)
        for k in ("successes", "episodes")
    }
    assert result["repeated_seeds"]["te-ppo"] == {s: [f.name for f in folders[:2]] for s in ("s0", "s1", "s2")}
    label = "largest protagonist ratio mean logged"
    ratios = [json.loads((f / "comparison.json").read_text())["ratio"][label]["per_seed"] for f in folders]
    assert result["ratio"][label]["per_seed"]["ate-ppo"] == [v for r in ratios for v in r["ate-ppo"]]
    assert result["ratio"][label]["log10"] and "welch_p" in result["ratio"][label]
    success = result["native"]["stochastic"]["mean"]["ate-ppo"]["per_run"]
    rho, _ = stats.spearman(result["ratio"][label]["per_seed"]["ate-ppo"], success)
    assert result["ratio"][label]["spearman_with_success"]["ate-ppo"]["rho"] == pytest.approx(rho) and abs(rho) <= 1
    assert set(result["ratio"]["largest adversary ratio mean logged"]["spearman_with_success"]) == {"ate-ppo"}
    assert (
        result["diagnostics"]["policy_entropy"]["ate-ppo"]["per_run"][:3]
        == json.loads((folders[0] / "comparison.json").read_text())["diagnostics"]["ate-ppo"]["policy_entropy"][
            "last_per_seed"
        ]
    )


@pytest.mark.parametrize(
    "flag, sources, table",
    [
        ("--pool", INDEPENDENT, "mt5-seeds-0-5"),
        ("--pool", ["results/mt5-tuned-s0", "results/mt5-tuned"], "mt5-tuned-seeds-0-5"),
        ("--versus", ["results/mt5-k50-s3", "results/mt5-tuned"], "mt5-paper-vs-tuned"),
        ("--versus", ["results/mt5-k50-grouped", "results/mt5-tuned-s0"], "mt5-paper-vs-tuned-s0"),
    ],
)
def test_the_committed_pooled_and_versus_tables_are_what_their_sweeps_give(flag, sources, table, tmp_path, capsys):
    """results/<table>.md and .json are what --pool or --versus of the committed comparisons give."""
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    out = tmp_path / f"{table}.md"
    assert compare.main([flag, ",".join(str(root / f) for f in sources), "--out", str(out)]) == 0
    capsys.readouterr()
    assert json.loads(out.with_suffix(".json").read_text()) == json.loads((root / f"results/{table}.json").read_text())
    assert out.read_text() == (root / f"results/{table}.md").read_text()


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--pool", "results/mt5-k50,results/mt5-k50-grouped"], "--pool: give --out FILE.md"),
        (["--pool", "results/mt5-k50", "--out", "x.md"], "give at least two sweeps"),
        (["--pool", "results/mt5-k50,results", "--out", "x.md"], "results lacks comparison.json"),
        (["--versus", "results/mt5-k50-grouped,results/mt5-k50-s3"], "--versus: give --out FILE.md"),
        (["--versus", "results/mt5-k50-grouped", "--out", "x.md"], "give two sweeps"),
        (["--versus", "results/mt5-k50-s3,results", "--out", "x.md"], "--versus: results lacks comparison.json"),
        (["--effects", "results/mt5-tuned"], "--effects: give --out FILE.md"),
        (["--effects", "results", "--out", "x.md"], "--effects: results is neither a compared sweep"),
        (["--effects", "results/mt5.md", "--out", "x.md"], "--effects: results/mt5.md is neither"),
        (
            ["--effects", "results/mt5-tuned", "--out", "x.md", "--paper-success", "ate-ppo=0.41"],
            "give te-ppo=X,ate-ppo=Y",
        ),
        (["--effects", "results/mt5-tuned", "--out", "x.md", "--paper-success", "te-ppo=high"], "give ALGO=X,..."),
    ],
)
def test_pool_versus_and_effects_refuse_bad_input_in_one_line(argv, message, capsys, tmp_path, monkeypatch):
    from pathlib import Path

    monkeypatch.chdir(Path(__file__).resolve().parents[1])
    argv = [a if a != "x.md" else str(tmp_path / "x.md") for a in argv]
    assert compare.main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err and not (tmp_path / "x.md").exists(), err


def test_versus_tests_each_algorithm_of_one_sweep_against_the_same_algorithm_of_another(tmp_path, capsys):
    """--versus A,B: per algorithm, task and mode A's per-seed success against B's (Welch over the seeds, Fisher over
    the pooled episodes), and the ratio rows per algorithm (Welch over log10 where the row is logarithmic)."""
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    a, b = root / "results/mt5-k50-s3", root / "results/mt5-tuned"
    result = compare.versus(a, b)
    comps = [json.loads((f / "comparison.json").read_text()) for f in (a, b)]
    native = [c["comparison"]["native"] for c in comps]
    for algo in compare.ALGOS:
        cell = result["native"]["stochastic"]["mean"][algo]
        x, y = (n["stochastic"]["mean"][algo]["per_seed"] for n in native)
        assert cell[a.name]["per_seed"] == x and cell[b.name]["per_seed"] == y
        assert cell["welch_p"] == pytest.approx(stats.welch_p(x, y))
        counts = [[n["stochastic"]["mean"]["pooled"][algo][k] for k in ("successes", "episodes")] for n in native]
        assert cell["fisher_p"] == pytest.approx(stats.fisher_p(*counts[0], *counts[1]))
    label = "largest adversary ratio mean logged"
    row = result["ratio"][label]
    assert list(row) == ["ate-ppo"] and row["ate-ppo"]["log10"]  # TE-PPO has no adversary
    x, y = (np.log10(c["ratio"][label]["per_seed"]["ate-ppo"]) for c in comps)
    assert row["ate-ppo"]["welch_p"] == pytest.approx(stats.welch_p(list(x), list(y)))
    out = tmp_path / "mt5-paper-vs-tuned.md"
    assert compare.main(["--versus", f"{a},{b}", "--out", str(out)]) == 0
    capsys.readouterr()
    assert json.loads(out.with_suffix(".json").read_text()) == json.loads(json.dumps(result))
    assert f"| ATE-PPO {a.name} | ATE-PPO {b.name} | Welch |" in out.read_text()


def test_effects_give_each_difference_with_its_welch_interval_and_the_committed_table(tmp_path, capsys, monkeypatch):
    """--effects: per compared sweep (or --pool table) and evaluation, ATE-PPO's mean success over seeds minus
    TE-PPO's with Welch's interval and p, and for native rows whether the paper's difference lies inside;
    results/effects is what the committed comparisons give."""
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    sources = [root / "results/mt5-tuned", root / "results/mt5-seeds-0-5.json"]
    result = compare.effects(sources, {"te-ppo": 0.20, "ate-ppo": 0.41})
    tuned = json.loads((sources[0] / "comparison.json").read_text())["comparison"]
    row = next(
        r
        for r in result["rows"]
        if r["source"] == "mt5-tuned" and (r["backend"], r["mode"]) == ("native", "stochastic")
    )
    te, ate = (tuned["native"]["stochastic"]["mean"][algo]["per_seed"] for algo in compare.ALGOS)
    assert row["difference"] == pytest.approx(np.mean(ate) - np.mean(te))
    assert (row["ci_low"], row["ci_high"]) == pytest.approx(stats.welch_difference_ci(ate, te))
    assert row["welch_p"] == pytest.approx(stats.welch_p(ate, te)) and row["paper_difference"] == pytest.approx(0.21)
    assert row["paper_inside"] == (row["ci_low"] <= 0.21 <= row["ci_high"])
    pooled = [r for r in result["rows"] if r["source"] == "mt5-seeds-0-5"]
    assert {(r["backend"], r["mode"]) for r in pooled} == {("native", "deterministic"), ("native", "stochastic")}
    assert all(r["seeds"] == {"te-ppo": 6, "ate-ppo": 6} for r in pooled)
    assert not any("paper_inside" in r for r in result["rows"] if r["backend"] == "mjx")
    committed = root / "results/effects.md"
    made = json.loads(committed.with_suffix(".json").read_text())
    paper = ",".join(f"{algo}={x}" for algo, x in made["paper_success"].items())
    out = tmp_path / "effects.md"
    monkeypatch.chdir(root)
    assert compare.main(["--effects", ",".join(made["sources"]), "--paper-success", paper, "--out", str(out)]) == 0
    capsys.readouterr()
    assert out.read_text() == committed.read_text()
    assert json.loads(out.with_suffix(".json").read_text()) == made
