"""Comparing methods by their scores across independent runs (Lehman et al. 2018, Figure 8 and
section 4: ES against GA and TRPO on the humanoid, Mann-Whitney U, p < 0.01).

For two samples a and b (one value per independent run, e.g. each run's robustness score):

- Mann-Whitney U, two-sided: does one tend to exceed the other? No normality assumed; the test
  Lehman uses. As scipy.stats.mannwhitneyu computes it by default: the exact null distribution
  when a side has at most 8 values and no value is tied, else the normal approximation with
  the tie and continuity corrections.
- Welch's t-test (as scipy.stats.ttest_ind with equal_var=False): do the means differ? Unequal
  variances allowed; Welch-Satterthwaite degrees of freedom.
- Effect sizes: Cliff's delta = P(a > b) - P(a < b) in [-1, 1] (= 2 U_a / (n_a n_b) - 1), and
  Hedges' g (Cohen's d with the small-sample correction 1 - 3 / (4 (n_a + n_b) - 9)).
- Percentile bootstrap 95 % intervals of the differences of medians and of means (each sample
  resampled with replacement on its own, ``resamples`` times, seeded).

Tests need at least two values per side; Welch's test also needs some spread. When a number
cannot be computed it is None and ``notes`` says why.

For values a run may not have reached (the spending, in episodes, simulations or iterations, at
which a run first reached a threshold: a run that never did within its budget is *censored*
there, its true value only known to exceed it), three more, which ``sigmascope.recipes.claims``
uses to state the papers' claims:

- ``kaplan_meier_median``: the Kaplan-Meier (1958) estimate of the median, the smallest value t
  at which the estimated share of runs not yet there, S(t), is at most 1/2; infinite when S never
  falls that far (the median run is censored). Vectorized over resamples.
- ``gehan``: Gehan's (1965) generalized Wilcoxon test of two censored samples: each pair (i, j)
  scores +1 when i is surely above j, -1 when surely below, 0 when censoring leaves it open; W is
  the sum over a against b, and its two-sided p-value is exact, from the permutation distribution
  of W (Mantel's 1967 form: W is the sum over a of each value's score against the pooled sample,
  so the distribution is that of sums of n_a of those scores, counted exactly). Without censoring
  W = 2 U_a - n_a n_b, Mann-Whitney's.
- ``percentile_interval``: the percentile bootstrap interval (Efron & Tibshirani 1993, ch. 13)
  of resampled statistics that may be infinite, from order statistics (no interpolation).

The two tests are written here on scipy.special's distribution functions rather than called
from scipy.stats, whose import (0.75 s) was an eighth of ``sigmascope reproduce lehman2018``;
the tests check them against scipy.stats.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

RESAMPLES = 10_000
CONFIDENCE = 0.95


def compare(a: Sequence[float], b: Sequence[float], seed: int = 0, resamples: int = RESAMPLES) -> dict:
    """Tests, effect sizes and bootstrap intervals for a against b (see the module)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise ValueError("compare takes finite values only")
    result: dict = {"n_a": int(a.size), "n_b": int(b.size), "notes": []}
    result["median_a"] = float(np.median(a)) if a.size else None
    result["median_b"] = float(np.median(b)) if b.size else None
    if a.size < 2 or b.size < 2:
        result["notes"].append("fewer than two runs on a side: no tests")
        for name in ("mann_whitney_u", "mann_whitney_p", "welch_t", "welch_p", "cliffs_delta", "hedges_g",
                     "median_difference", "median_difference_ci", "mean_difference", "mean_difference_ci"):
            result[name] = None
        return result

    u, p = mann_whitney(a, b)
    result["mann_whitney_u"] = u
    result["mann_whitney_p"] = p
    result["cliffs_delta"] = 2.0 * u / (a.size * b.size) - 1.0

    pooled = math.sqrt(((a.size - 1) * a.var(ddof=1) + (b.size - 1) * b.var(ddof=1)) / (a.size + b.size - 2))
    if a.var(ddof=1) + b.var(ddof=1) > 0:
        result["welch_t"], result["welch_p"] = welch(a, b)
    else:
        result["welch_t"] = result["welch_p"] = None
        result["notes"].append("no spread on either side: no Welch test")
    if pooled > 0:
        correction = 1.0 - 3.0 / (4.0 * (a.size + b.size) - 9.0)
        result["hedges_g"] = float((a.mean() - b.mean()) / pooled * correction)
    else:
        result["hedges_g"] = None

    rng = np.random.default_rng(seed)
    resampled_a = a[rng.integers(0, a.size, (resamples, a.size))]
    resampled_b = b[rng.integers(0, b.size, (resamples, b.size))]
    tails = [100 * (1 - CONFIDENCE) / 2, 100 * (1 + CONFIDENCE) / 2]
    for name, statistic in (("median", np.median), ("mean", np.mean)):
        differences = statistic(resampled_a, axis=1) - statistic(resampled_b, axis=1)
        result[f"{name}_difference"] = float(statistic(a) - statistic(b))
        result[f"{name}_difference_ci"] = [float(v) for v in np.percentile(differences, tails)]
    return result


def mann_whitney(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """(U of a, two-sided p) of the Mann-Whitney U test, as scipy.stats.mannwhitneyu's default
    (method "auto", continuity corrected)."""
    from scipy import special

    both = np.concatenate([a, b])
    values, inverse, ties = np.unique(both, return_inverse=True, return_counts=True)
    average_rank = np.cumsum(ties) - (ties - 1) / 2.0  # ranks from 1; tied values share the mean
    ranks = average_rank[inverse]
    n1, n2 = a.size, b.size
    u1 = float(np.sum(ranks[:n1]) - n1 * (n1 + 1) / 2)
    u = max(u1, n1 * n2 - u1)  # the larger U: the upper tail, doubled
    if (n1 <= 8 or n2 <= 8) and np.all(ties == 1):
        tail = _u_counts(n1, n2)[int(round(u)):].sum() / math.comb(n1 + n2, n1)
    else:
        n = n1 + n2
        spread = math.sqrt(n1 * n2 / 12 * ((n + 1) - float(np.sum(ties**3 - ties)) / (n * (n - 1))))
        tail = float(special.ndtr(-(u - n1 * n2 / 2 - 0.5) / spread)) if spread > 0 else 1.0
    return u1, float(min(1.0, 2.0 * tail))


def _u_counts(n1: int, n2: int) -> np.ndarray:
    """How many of the C(n1 + n2, n1) orderings of two untied samples give each U in 0..n1 n2:
    the coefficients of the Gaussian binomial [n1 + n2 choose n1]_q (floats: they can pass
    2^63 for large samples, and only their ratio to the total matters)."""
    small, large = sorted((n1, n2))
    counts = np.zeros(small * large + 1)
    counts[0] = 1.0
    for i in range(1, small + 1):  # times (1 - q^(large + i)), then over (1 - q^i)
        counts[large + i:] -= counts[: counts.size - large - i].copy()
        # dividing by (1 - q^i) is a running sum along each residue class modulo i
        padded = np.zeros(-(-counts.size // i) * i)
        padded[: counts.size] = counts
        counts = np.cumsum(padded.reshape(-1, i), axis=0).reshape(-1)[: counts.size]
    return counts


def welch(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """(t, two-sided p) of Welch's t-test, as scipy.stats.ttest_ind(equal_var=False)."""
    from scipy import special

    va, vb = a.var(ddof=1) / a.size, b.var(ddof=1) / b.size
    t = float((a.mean() - b.mean()) / math.sqrt(va + vb))
    freedom = (va + vb) ** 2 / (va**2 / (a.size - 1) + vb**2 / (b.size - 1))
    return t, float(2.0 * special.stdtr(freedom, -abs(t)))


def kaplan_meier_median(times, censored) -> np.ndarray | float:
    """The Kaplan-Meier (1958) median of ``times`` (..., n), ``censored`` (..., n) True where a
    run never got there (its time only a lower bound), along the last axis: the smallest time t
    with S(t) <= 1/2, in the times' units; inf where S stays above 1/2. At a tie an event counts
    before a censoring, as in the product-limit estimate."""
    times = np.asarray(times, dtype=float)
    censored = np.broadcast_to(np.asarray(censored, dtype=bool), times.shape)
    order = np.lexsort((censored, times), axis=-1)  # by time, events before censorings at a tie
    sorted_times = np.take_along_axis(times, order, -1)
    events = ~np.take_along_axis(censored, order, -1)
    at_risk = times.shape[-1] - np.arange(times.shape[-1])
    survival = np.cumprod(1.0 - events / at_risk, axis=-1)
    below = survival <= 0.5 + 1e-12  # S falls only at events: the first such point is one
    first = np.argmax(below, axis=-1)
    median = np.where(below.any(axis=-1), np.take_along_axis(sorted_times, first[..., None], -1)[..., 0], np.inf)
    return float(median) if median.ndim == 0 else median


def gehan(a, b, a_censored=None, b_censored=None) -> tuple[float, float]:
    """(W of a, two-sided exact permutation p) of Gehan's (1965) generalized Wilcoxon test; see
    the module. W > 0: a tends to be the larger. Censored values are lower bounds."""
    x = np.concatenate([np.asarray(a, dtype=float), np.asarray(b, dtype=float)])
    flags = [np.zeros(len(a), bool) if a_censored is None else np.asarray(a_censored, bool),
             np.zeros(len(b), bool) if b_censored is None else np.asarray(b_censored, bool)]
    censored = np.concatenate(flags)
    event = ~censored
    # surely[i, j]: i is surely above j: j reached its value, and i's is larger (or i, censored
    # at or above j's value, is larger still)
    surely = event[None, :] & ((x[None, :] < x[:, None]) | (censored[:, None] & (x[None, :] <= x[:, None])))
    scores = (surely.sum(axis=1) - surely.sum(axis=0)).astype(int)  # each value against the pooled sample
    w = int(scores[: len(a)].sum())
    counts = _subset_sum_counts(scores, len(a))  # offset: index k is the sum k - offset
    offset = int(np.abs(scores).sum())
    sums = np.arange(counts.size) - offset
    p = counts[np.abs(sums) >= abs(w)].sum() / counts.sum()
    return float(w), float(min(1.0, p))


def _subset_sum_counts(scores: np.ndarray, k: int) -> np.ndarray:
    """How many of the C(n, k) choices of k of the integer ``scores`` give each sum, for sums
    from -sum|scores| to +sum|scores| (a knapsack count; floats, as only their ratios matter)."""
    offset = int(np.abs(scores).sum())
    counts = np.zeros((k + 1, 2 * offset + 1))
    counts[0, offset] = 1.0
    for score in scores:
        shifted = np.roll(counts[:-1], int(score), axis=1)  # no wrap: |partial sums| <= offset
        counts[1:] += shifted
    return counts[k]


def percentile_interval(values, confidence: float = CONFIDENCE) -> list[float]:
    """[low, high]: the percentile bootstrap interval (Efron & Tibshirani 1993, ch. 13) of the
    resampled statistics ``values``, as order statistics, so that infinite values (a censored
    median) give an unbounded side rather than a nan."""
    ordered = np.sort(np.asarray(values, dtype=float))
    tail = (1.0 - confidence) / 2.0
    low = ordered[int(math.floor(tail * ordered.size))]
    high = ordered[max(0, int(math.ceil((1.0 - tail) * ordered.size)) - 1)]
    return [float(low), float(high)]
