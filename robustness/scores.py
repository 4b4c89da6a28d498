"""Scores of a perturbation study.

Lehman et al. (2018), section 4: the robustness score of a solution is the median fitness of
its perturbed copies divided by its own (unperturbed) fitness: 1 means the neighbourhood is as
good as the point, 0.05 that a typical perturbation keeps 5 % of the performance.

That ratio only means "fraction of performance kept" when fitness is positive and 0 means no
performance. For costs (fitness = -cost <= 0) or a fitness that can be negative it is nonsense:
a worse perturbed median gives a ratio above 1. So every score here is taken against a
*baseline*: the fitness that counts as no performance at all.

    score = (median perturbed - baseline) / (unperturbed - baseline)

- ``baseline=None`` (Lehman's score): the baseline is 0, and the score is defined only when the
  unperturbed fitness is > 0.
- ``baseline=b`` (e.g. the fitness at the run's start, or a policy that does nothing): defined
  only when the unperturbed fitness is above b.

When it is not defined, ``score`` is None and ``note`` says why: the score is never a silent NaN
or a misleading number. "Fraction keeping at least q" uses the same baseline: the share of
perturbations with fitness - baseline >= q (unperturbed - baseline).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

from sigmascope.robustness.perturb import PerturbationStudy

QUANTILES = (0.05, 0.25, 0.5, 0.75, 0.95)
KEEPS = (0.5, 0.9)  # "fraction of perturbations keeping at least q of the performance"


@dataclass(frozen=True)
class Robustness:
    score: float | None  # None when not defined (see note)
    note: str  # how the score was taken, or why it is not defined
    baseline: float  # the fitness that counts as no performance
    unperturbed: float  # fitness of theta, mean over repeats
    median: float  # median perturbed fitness
    mean: float
    quantiles: dict[str, float]  # "0.05" -> the 5 % quantile of the perturbed fitness
    keeping: dict[str, float | None]  # "0.5" -> share keeping >= 50 % (None: undefined)
    sigma: float
    perturbations: int
    repeats: int
    scale: str

    def to_dict(self) -> dict:
        return asdict(self)


def robustness_score(perturbed, unperturbed: float, baseline: float | None = None) -> tuple[float | None, str]:
    """(score, note): (median(perturbed) - b) / (unperturbed - b), b = baseline or 0."""
    perturbed = np.asarray(perturbed, dtype=float)
    if perturbed.size == 0:
        return None, "no perturbations"
    reference = 0.0 if baseline is None else float(baseline)
    if not math.isfinite(unperturbed) or not math.isfinite(reference):
        return None, "the unperturbed fitness or the baseline is not finite"
    span = unperturbed - reference
    if span <= 0:
        if baseline is None:
            return None, (
                f"undefined: the unperturbed fitness is {unperturbed:.6g} <= 0, so median / unperturbed "
                "is no fraction of performance (costs?); give a baseline: the fitness that counts as "
                "no performance, e.g. the run's start"
            )
        return None, f"undefined: the unperturbed fitness {unperturbed:.6g} is not above the baseline {reference:.6g}"
    score = (float(np.median(perturbed)) - reference) / span
    how = "median perturbed / unperturbed (Lehman 2018)" if baseline is None else (
        f"(median perturbed - baseline) / (unperturbed - baseline), baseline {reference:.6g}"
    )
    return score, how


def score(study: PerturbationStudy, baseline: float | None = None, quantiles: Sequence[float] = QUANTILES,
          keeps: Sequence[float] = KEEPS) -> Robustness:
    """Every number the reports and ``sigmascope robustness`` show for one study."""
    perturbed = study.perturbed
    value, note = robustness_score(perturbed, study.unperturbed, baseline)
    reference = 0.0 if baseline is None else float(baseline)
    span = study.unperturbed - reference
    keeping = {
        f"{q:g}": (float(np.mean(perturbed - reference >= q * span)) if value is not None else None) for q in keeps
    }
    return Robustness(
        score=value,
        note=note,
        baseline=reference,
        unperturbed=study.unperturbed,
        median=float(np.median(perturbed)),
        mean=float(np.mean(perturbed)),
        # one partition for every quantile: the same values as one call each, in a third of the time
        quantiles={f"{q:g}": float(v) for q, v in zip(quantiles, np.quantile(perturbed, list(quantiles)))},
        keeping=keeping,
        sigma=study.sigma,
        perturbations=study.perturbations,
        repeats=study.repeats,
        scale=study.scale,
    )
