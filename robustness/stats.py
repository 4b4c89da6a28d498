"""Comparing methods by their scores across independent runs (Lehman et al. 2018, Figure 8 and
section 4: ES against GA and TRPO on the humanoid, Mann-Whitney U, p < 0.01).

For two samples a and b (one value per independent run, e.g. each run's robustness score):

- Mann-Whitney U, two-sided (scipy.stats.mannwhitneyu): does one tend to exceed the other?
  No normality assumed; the test Lehman uses.
- Welch's t-test (scipy.stats.ttest_ind with equal_var=False): do the means differ? Unequal
  variances allowed.
- Effect sizes: Cliff's delta = P(a > b) - P(a < b) in [-1, 1] (= 2 U_a / (n_a n_b) - 1), and
  Hedges' g (Cohen's d with the small-sample correction 1 - 3 / (4 (n_a + n_b) - 9)).
- Percentile bootstrap 95 % intervals of the differences of medians and of means (each sample
  resampled with replacement on its own, ``resamples`` times, seeded).

Tests need at least two values per side; Welch's test also needs some spread. When a number
cannot be computed it is None and ``notes`` says why.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence

import numpy as np

RESAMPLES = 10_000
CONFIDENCE = 0.95


def compare(a: Sequence[float], b: Sequence[float], seed: int = 0, resamples: int = RESAMPLES) -> dict:
    """Tests, effect sizes and bootstrap intervals for a against b (see the module)."""
    from scipy import stats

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

    u = stats.mannwhitneyu(a, b, alternative="two-sided")
    result["mann_whitney_u"] = float(u.statistic)
    result["mann_whitney_p"] = float(u.pvalue)
    result["cliffs_delta"] = 2.0 * float(u.statistic) / (a.size * b.size) - 1.0

    pooled = math.sqrt(((a.size - 1) * a.var(ddof=1) + (b.size - 1) * b.var(ddof=1)) / (a.size + b.size - 2))
    if a.var(ddof=1) + b.var(ddof=1) > 0:
        with warnings.catch_warnings():  # nearly equal values: scipy warns, the p-value stands
            warnings.simplefilter("ignore", RuntimeWarning)
            welch = stats.ttest_ind(a, b, equal_var=False)
        result["welch_t"], result["welch_p"] = float(welch.statistic), float(welch.pvalue)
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
