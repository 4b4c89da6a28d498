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
