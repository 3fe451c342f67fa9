"""Statistics for comparing two algorithms over seeds: bootstrap intervals and the tests that decide.

Seeds are the unit of replication: a per-seed figure (a return, a success rate) is one sample.
Welch's t-test compares per-seed means; Fisher's exact test compares pooled success counts (episodes
as samples, which ignores the seed-to-seed spread: read it beside Welch's, never alone).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy import stats as sps

ALPHA = 0.05


@dataclass(frozen=True)
class Summary:
    n: int
    mean: float
    std: float
    ci_low: float
    ci_high: float

    def text(self, digits: int = 2) -> str:
        return f"{self.mean:.{digits}f} [{self.ci_low:.{digits}f}, {self.ci_high:.{digits}f}]"


def bootstrap_ci(values, level: float = 0.95, resamples: int = 10_000, seed: int = 0) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean."""
    x = np.asarray(values, np.float64)
    if x.size < 2:
        m = float(x.mean()) if x.size else float("nan")
        return m, m
    idx = np.random.default_rng(seed).integers(0, x.size, size=(resamples, x.size))
    means = x[idx].mean(axis=1)
    tail = (1.0 - level) / 2.0
    return float(np.quantile(means, tail)), float(np.quantile(means, 1.0 - tail))


def summarize(values) -> Summary:
    x = np.asarray(values, np.float64)
    lo, hi = bootstrap_ci(x)
    return Summary(int(x.size), float(x.mean()), float(x.std(ddof=1)) if x.size > 1 else 0.0, lo, hi)


def welch_p(a, b) -> float:
    """Two-sided Welch t-test p-value of mean(a) == mean(b); 1.0 where both are constant and equal."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    if a.size < 2 or b.size < 2:
        return float("nan")
    if np.ptp(a) == 0 and np.ptp(b) == 0:
        return 1.0 if a[0] == b[0] else 0.0
    if np.isclose(a.mean(), b.mean(), rtol=0, atol=1e-12 * max(1.0, abs(a.mean()))) and max(a.std(), b.std()) < 1e-9:
        return 1.0
    return float(sps.ttest_ind(a, b, equal_var=False).pvalue)


def welch_difference_ci(a, b, level: float = 0.95) -> tuple[float, float]:
    """Welch's interval of mean(a) - mean(b): the t interval with Welch-Satterthwaite degrees of freedom; the
    difference itself where both samples are constant, (nan, nan) under 2 values a side."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    if a.size < 2 or b.size < 2:
        return float("nan"), float("nan")
    if np.ptp(a) == 0 and np.ptp(b) == 0:
        difference = float(a[0] - b[0])
        return difference, difference
    interval = sps.ttest_ind(a, b, equal_var=False).confidence_interval(level)
    return float(interval.low), float(interval.high)


def spearman(a, b) -> tuple[float, float]:
    """Spearman's rank correlation of paired values and its two-sided p; (nan, nan) where either is constant or
    there are fewer than 3 pairs."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    if a.size < 3 or np.ptp(a) == 0 or np.ptp(b) == 0:
        return float("nan"), float("nan")
    result = sps.spearmanr(a, b)
    return float(result.statistic), float(result.pvalue)


def fisher_p(successes_a: int, trials_a: int, successes_b: int, trials_b: int) -> float:
    """Two-sided Fisher exact test on two success counts."""
    table = [[successes_a, trials_a - successes_a], [successes_b, trials_b - successes_b]]
    return float(sps.fisher_exact(table).pvalue)


def logrank_p(times_a, events_a, times_b, events_b) -> float:
    """Two-sided log-rank test of two time-to-event samples (events False = censored at that time)."""
    t = np.concatenate([times_a, times_b]).astype(np.float64)
    e = np.concatenate([events_a, events_b]).astype(bool)
    g = np.concatenate([np.zeros(len(times_a), bool), np.ones(len(times_b), bool)])
    observed_minus_expected, variance = 0.0, 0.0
    for time in np.unique(t[e]):
        at_risk = t >= time
        n, n_b = at_risk.sum(), (at_risk & g).sum()
        d = (e & (t == time)).sum()
        d_b = (e & (t == time) & g).sum()
        observed_minus_expected += d_b - d * n_b / n
        if n > 1:
            variance += d * (n_b / n) * (1 - n_b / n) * (n - d) / (n - 1)
    if variance == 0:
        return 1.0
    return float(sps.chi2.sf(observed_minus_expected**2 / variance, df=1))


def verdict(p: float) -> str:
    if not np.isfinite(p):
        return "n/a"
    return f"p = {p:.3g}" + ("" if p < ALPHA else " (not significant)")


def as_dict(s: Summary) -> dict:
    return asdict(s)
