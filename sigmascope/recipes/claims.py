"""The papers' claims as every recipe states them: an estimate with its bootstrap interval, a
test's p-value and a verdict, one rule for all (issue 36, item 6).

A claim compares two methods' runs, one value per seed (``compare``: "Guided-ES reaches the
threshold in fewer real episodes than vanilla ES"), or says where one method's median run gets
(``reaches``: "DGS-ES's median run reaches 200 within 500 iterations"). Each gives a dict:

- ``claim``: the statement; ``statistic``: what is estimated, with its order ("ratio of
  Kaplan-Meier medians, vanilla ES / Guided-ES"), ``unit``: the values' unit;
- ``estimate`` and ``ci95`` [low, high]: the statistic and its 95 % percentile bootstrap interval
  (Efron & Tibshirani 1993, ch. 13; each side resampled with replacement on its own,
  ``RESAMPLES`` times, seeded); in the dict a bound of None is infinite (a median censored at
  the budget: a ratio's upper bound, or both bounds of a median censored in at least 97.5 % of
  the resamples, which ``notes`` then says), and an estimate of None is infinite or, when both
  medians are censored, unknown;
- ``no_effect`` and ``claimed``: the statistic's value if the claim were void (1 for a ratio, 0
  for a difference, the budget for ``reaches``) and the side the claim puts it ("above" or
  "below");
- ``test`` and ``p_value``: two-sided, so that the test and the two-sided interval both err
  towards the claim at most 2.5 % of the time; ``seeds``: runs per method; ``medians``;
- ``verdict`` (``verdict``): "held" when the interval lies wholly on the claimed side of no effect
  *and* p < ``LEVEL``; "not held" when it lies wholly on the other side; otherwise "undecided at
  N seeds" (the seeds did not decide it; more might). ``held`` is verdict == "held" (the key the
  summaries had before).

Values a run may not reach (the spending to a threshold: ``censored`` True where a run never
got there within its budget, its value then the budget, a lower bound) are not counted as the
budget: their medians are Kaplan-Meier's (1958; ``robustness.stats.kaplan_meier_median``,
infinite when the median run is censored, so that a ratio's interval may be unbounded above) and
their test Gehan's (1965) generalized Wilcoxon test with its exact permutation p-value. A
resample in which both medians are censored says nothing about their ratio and counts as no
effect, which can only pull the interval towards it. Plain values (scores, returns, losses)
take ordinary medians and the Mann-Whitney U test (as scipy.stats.mannwhitneyu's default).
``reaches`` tests with the sign test whether more than half the runs got there (binomial,
two-sided).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from sigmascope.robustness import stats

LEVEL = 0.05
RESAMPLES = stats.RESAMPLES


def verdict(ci: Sequence[float | None] | None, p: float | None, no_effect: float, claimed: str,
            seeds: Sequence[int], level: float = LEVEL) -> str:
    """"held", "not held" or "undecided at N seeds" (the module's rule). ``ci``: [low, high],
    infinite where unbounded (None as a bound: unbounded on its side); ``claimed``: "above" or
    "below" ``no_effect``; ``seeds``: runs per method."""
    if ci is not None and p is not None:
        low = -math.inf if ci[0] is None else ci[0]
        high = math.inf if ci[1] is None else ci[1]
        on_claimed, on_other = (low > no_effect, high < no_effect) if claimed == "above" else \
            (high < no_effect, low > no_effect)
        if on_claimed and p < level:
            return "held"
        if on_other:
            return "not held"
    counts = sorted(set(seeds))
    if len(counts) == 1:
        return f"undecided at {counts[0]} seed{'' if counts[0] == 1 else 's'}"
    return f"undecided at {' / '.join(map(str, seeds))} seeds"


def compare(claim: str, a: Sequence[float], b: Sequence[float], labels: tuple[str, str], *,
            statistic: str = "ratio", claimed: str = "above", censored: tuple | None = None, unit: str = "",
            seed: int = 0, resamples: int = RESAMPLES, level: float = LEVEL, **context) -> dict:
    """The claim that ``statistic`` ("ratio": median a / median b; "difference": median a -
    median b) lies ``claimed`` ("above" or "below") no effect, from a's and b's runs (one value
    each, in ``unit``). ``censored``: (a's flags, b's flags), True where a run never reached its
    value's threshold (Kaplan-Meier medians and Gehan's test then). ``context`` joins the dict."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    flags = None if censored is None else tuple(np.asarray(f, dtype=bool) for f in censored)
    survival = flags is not None
    median = _medians(flags)
    no_effect = 1.0 if statistic == "ratio" else 0.0
    combine = _ratio if statistic == "ratio" else _difference
    kind = f"{statistic} of {'Kaplan-Meier ' if survival else ''}medians"
    result = {"claim": claim, "statistic": f"{kind}, {labels[0]} {'/' if statistic == 'ratio' else '-'} {labels[1]}",
              "unit": unit, "no_effect": no_effect, "claimed": claimed, **context,
              "seeds": {labels[0]: int(a.size), labels[1]: int(b.size)},
              "medians": {labels[0]: _finite(median(a, 0)), labels[1]: _finite(median(b, 1))}}
    if survival:
        result["censored"] = {labels[0]: int(flags[0].sum()), labels[1]: int(flags[1].sum())}
    medians = median(a, 0), median(b, 1)
    # both medians censored: the statistic is unknown (None), though a resample counts it as no effect
    result["estimate"] = None if np.all(np.isinf(medians)) else _finite(combine(*medians, no_effect))
    result["ci95"], result["test"], result["p_value"] = None, None, None
    if a.size >= 2 and b.size >= 2:
        rng = np.random.default_rng(seed)
        draws = [rng.integers(0, side.size, (resamples, side.size)) for side in (a, b)]
        values = combine(median(a[draws[0]], 0, draws[0]), median(b[draws[1]], 1, draws[1]), no_effect)
        result["ci95"] = stats.percentile_interval(values)
        if survival:
            result["test"] = "Gehan's generalized Wilcoxon, exact permutation p, two-sided"
            result["p_value"] = stats.gehan(a, b, *flags)[1]
        else:
            result["test"] = "Mann-Whitney U, two-sided"
            result["p_value"] = stats.mann_whitney(a, b)[1]
    return _decided(result, level)


def reaches(claim: str, spent: Sequence[float], censored: Sequence[bool], budget: float, label: str, *,
            unit: str = "", seed: int = 0, resamples: int = RESAMPLES, level: float = LEVEL, **context) -> dict:
    """The claim that ``label``'s median run gets to a threshold within ``budget``: the
    Kaplan-Meier median of ``spent`` (``censored`` True where a run never got there), claimed
    below the budget; the sign test of more than half the runs getting there."""
    spent, flags = np.asarray(spent, dtype=float), np.asarray(censored, dtype=bool)
    estimate = stats.kaplan_meier_median(spent, flags)
    reached = int((~flags).sum())
    result = {"claim": claim, "statistic": f"Kaplan-Meier median, {label}", "unit": unit, "no_effect": float(budget),
              "claimed": "below", **context, "seeds": {label: int(spent.size)}, "medians": {label: _finite(estimate)},
              "censored": {label: int(flags.sum())}, "estimate": _finite(estimate), "ci95": None, "test": None,
              "p_value": None}
    if spent.size >= 2:
        draws = np.random.default_rng(seed).integers(0, spent.size, (resamples, spent.size))
        values = stats.kaplan_meier_median(spent[draws], flags[draws])
        result["ci95"] = stats.percentile_interval(values)
        tail = min(_binomial_tail(reached, spent.size), _binomial_tail(spent.size - reached, spent.size))
        result["test"] = f"sign test of more than half the runs reaching it ({reached} of {spent.size}), two-sided"
        result["p_value"] = min(1.0, 2.0 * tail)
    return _decided(result, level)


def _decided(result: dict, level: float) -> dict:
    """The verdict from the interval's float bounds, then the bounds for JSON (None: infinite)."""
    result["verdict"] = verdict(result["ci95"], result["p_value"], result["no_effect"], result["claimed"],
                                list(result["seeds"].values()), level)
    result["held"] = result["verdict"] == "held"
    if result["ci95"] is not None:
        if result["ci95"][0] == math.inf:
            result["notes"] = ["the statistic is infinite (a median censored) in at least 97.5 % of the "
                               "resamples: both bounds are infinite"]
        result["ci95"] = [_finite(v) for v in result["ci95"]]
    return result


def _medians(flags):
    """median(values, side, draws=None): plain, or Kaplan-Meier with side's censoring flags
    (resampled as the values were, by ``draws``)."""
    def median(values, side, draws=None):
        if flags is None:
            return np.median(values, axis=-1) if values.size else math.nan
        censored = flags[side] if draws is None else flags[side][draws]
        return stats.kaplan_meier_median(values, censored) if values.size else math.nan
    return median


def _ratio(a, b, no_effect):
    """a / b where a censored median is infinite: inf / finite is inf, finite / inf is 0, and
    inf / inf (nothing known) counts as no effect."""
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = np.asarray(a, dtype=float) / np.asarray(b, dtype=float)
    both = np.isinf(a) & np.isinf(b)
    return np.where(both, no_effect, ratio)


def _difference(a, b, no_effect):
    with np.errstate(invalid="ignore"):
        difference = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    return np.where(np.isnan(difference), no_effect, difference)


def _finite(value) -> float | None:
    """A number for JSON: None for an infinite (unbounded) or undefined one."""
    value = float(value)
    return value if math.isfinite(value) else None


def _binomial_tail(k: int, n: int) -> float:
    """P(X >= k) for X ~ Binomial(n, 1/2)."""
    return sum(math.comb(n, i) for i in range(k, n + 1)) / 2.0**n

