"""Robustness of the runs in run records: one perturbation study per run at its final mean, and
comparisons of the methods (configurations) across their independent runs.

What ``sigmascope robustness`` prints and what the report shows come from here, so the two
always agree. A *method* is one configuration on one landscape (its records share a label, e.g.
"ES sigma 0.16"); its runs are its seeds.
"""

from __future__ import annotations

import itertools
from collections import defaultdict
from typing import Sequence

import numpy as np

import landscapes
from optimizers.records import RunRecord
from robustness.perturb import RobustnessError, perturbation_study
from robustness.scores import score
from robustness.stats import compare

BASELINES = ("zero", "start")  # besides a number: Lehman's 0, or the run's fitness at its start


def baseline_of(record: RunRecord, baseline) -> float | None:
    """The fitness that counts as no performance: None (Lehman: 0), the run's fitness at its
    first mean ("start"), or a number."""
    if baseline in (None, "zero"):
        return None
    if baseline == "start":
        return float(record.fitness[0])
    return float(baseline)


def study_run(record: RunRecord, sigma: float, perturbations: int = 1000, repeats: int = 1, seed: int = 0,
              baseline=None, source: str = "") -> tuple[dict, np.ndarray]:
    """(entry, perturbed fitness (N,)) for the run's final mean. ``entry`` holds the run's
    identity and every number of ``robustness.score``; ``source`` names the file in errors."""
    landscape = landscapes.from_config(record.landscape)
    try:
        study = perturbation_study(landscape, record.final_mean, sigma, perturbations, repeats, seed)
    except RobustnessError as error:
        raise RobustnessError(f"{source or 'run'}: {error}") from None
    result = score(study, baseline_of(record, baseline))
    entry = {
        "file": source,
        "landscape": landscape.name,
        "label": record.label,
        "optimizer": record.optimizer.get("name"),
        "seed": record.seed,
        "final_fitness": record.final_fitness,
        **result.to_dict(),
    }
    return entry, study.perturbed


def methods(entries: Sequence[dict]) -> list[dict]:
    """Per (landscape, label): the runs' scores and their median and quartiles; runs whose score
    is undefined are counted, not hidden."""
    grouped: dict[tuple[str, str], list[dict]] = defaultdict(list)
    for entry in entries:
        grouped[entry["landscape"], entry["label"]].append(entry)
    rows = []
    for (landscape, label), group in grouped.items():
        scores = [e["score"] for e in group if e["score"] is not None]
        rows.append({
            "landscape": landscape,
            "label": label,
            "runs": len(group),
            "scores": scores,
            "undefined": len(group) - len(scores),
            "median_score": float(np.median(scores)) if scores else None,
            "score_quartiles": [float(q) for q in np.quantile(scores, [0.25, 0.75])] if scores else None,
            "median_unperturbed": float(np.median([e["unperturbed"] for e in group])),
            "median_perturbed": float(np.median([e["median"] for e in group])),
        })
    return rows


def comparisons(method_rows: Sequence[dict], seed: int = 0) -> list[dict]:
    """Every pair of methods on the same landscape, by their defined scores (Mann-Whitney U,
    Welch, effect sizes, bootstrap intervals; ``robustness.stats.compare``)."""
    result = []
    by_landscape: dict[str, list[dict]] = defaultdict(list)
    for row in method_rows:
        by_landscape[row["landscape"]].append(row)
    for landscape, rows in by_landscape.items():
        for a, b in itertools.combinations(rows, 2):
            result.append({"landscape": landscape, "a": a["label"], "b": b["label"],
                           **compare(a["scores"], b["scores"], seed=seed)})
    return result


def most_robust(method_rows: Sequence[dict], comparison_rows: Sequence[dict], level: float = 0.05) -> list[dict]:
    """Per landscape: the method with the highest median score, and whether it beats every other
    method with scores by Mann-Whitney U at ``level`` (the largest p-value it needs)."""
    verdicts = []
    for landscape in dict.fromkeys(row["landscape"] for row in method_rows):
        rows = [r for r in method_rows if r["landscape"] == landscape and r["median_score"] is not None]
        if not rows:
            verdicts.append({"landscape": landscape, "best": None, "significant": False, "max_p": None})
            continue
        best = max(rows, key=lambda r: r["median_score"])
        p_values = [c["mann_whitney_p"] for c in comparison_rows
                    if c["landscape"] == landscape and best["label"] in (c["a"], c["b"])]
        known = [p for p in p_values if p is not None]
        verdicts.append({
            "landscape": landscape,
            "best": best["label"],
            "median_score": best["median_score"],
            "max_p": max(known) if known else None,
            "significant": bool(known) and len(known) == len(p_values) and max(known) < level,
        })
    return verdicts
