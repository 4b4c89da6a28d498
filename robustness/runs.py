"""Robustness of the runs in run records: one perturbation study per run at its final mean, and
comparisons of the methods (configurations) across their independent runs.

What ``sigmascope robustness`` prints and what the report shows come from here, so the two
always agree. A *method* is one configuration on one landscape (its records share a label, e.g.
"ES sigma 0.16"); its runs are its seeds.
"""

from __future__ import annotations

import itertools
import json
from collections import defaultdict
from collections.abc import Sequence

import numpy as np

from sigmascope import landscapes
from sigmascope.optimizers.records import RunRecord
from sigmascope.robustness.dynamics import EPISODES, POINTS, dynamics_score, dynamics_studies
from sigmascope.robustness.perturb import RobustnessError, perturbation_studies
from sigmascope.robustness.scores import score
from sigmascope.robustness.stats import compare


def baseline_of(record: RunRecord, baseline) -> float | None:
    """The fitness that counts as no performance: None (Lehman: 0), the run's fitness at its
    first mean ("start"), or a number."""
    if baseline in (None, "zero"):
        return None
    if baseline == "start":
        return float(record.fitness[0])
    return float(baseline)


def study_runs(loaded: Sequence[tuple[str, RunRecord]], sigmas: Sequence[float], perturbations: int = 1000,
               repeats: int = 1, seed: int = 0, baseline=None,
               per_layer: bool = False) -> list[list[tuple[dict, np.ndarray]]]:
    """For each ``(source, record)`` and each sigma: (entry, perturbed fitness (N,)) of a study
    of the run's final mean. ``entry`` holds the run's identity and every number of
    ``robustness.score``; ``source`` names the file in errors. Runs on one landscape are
    studied in one batch (``perturbation_studies``): the same numbers as one study per run.
    ``per_layer`` scales perturbations per layer of a policy (the landscape's ``layers``
    constant, which policy landscapes carry), relative to each layer's magnitude."""
    result: list[list] = [[None] * len(sigmas) for _ in loaded]
    for landscape, members in _by_landscape(loaded):
        layers = None
        if per_layer:
            layers = landscape.constants.get("layers")
            if layers is None:
                raise RobustnessError(f"{landscape.name!r} has no layers (it is no policy): per-layer scale "
                                      "needs them; leave it out for isotropic perturbations")
        pairs = [(i, k) for i in members for k in range(len(sigmas))]
        try:
            studies = perturbation_studies(landscape, [loaded[i][1].final_mean for i, _ in pairs],
                                           [sigmas[k] for _, k in pairs], perturbations, repeats, seed, layers)
        except RobustnessError as error:
            where = loaded[pairs[error.index][0]][0] if error.index is not None else "runs"
            raise RobustnessError(f"{where or 'run'}: {error}") from None
        for (i, k), study in zip(pairs, studies):
            source, record = loaded[i]
            entry = {**_identity(source, record, landscape), **score(study, baseline_of(record, baseline)).to_dict()}
            result[i][k] = (entry, study.perturbed)
    return result


def study_runs_dynamics(loaded: Sequence[tuple[str, RunRecord]], factors: dict[str, tuple[float, float]],
                        points: int = POINTS, episodes: int = EPISODES, seed: int = 0, baseline=None) -> list[dict]:
    """For each ``(source, record)``: the entry of a dynamics study of the run's final mean
    (``robustness.dynamics``): the run's identity and every number of ``dynamics_score``, with
    ``score``, ``unperturbed`` (nominal) and ``median`` (randomized) as ``methods`` and
    ``comparisons`` take them. Runs on one landscape run in one batch."""
    result: list = [None] * len(loaded)
    for landscape, members in _by_landscape(loaded):
        try:
            studies = dynamics_studies(landscape, [loaded[i][1].final_mean for i in members], factors, points,
                                       episodes, seed)
        except RobustnessError as error:
            raise RobustnessError(f"{loaded[members[0]][0] or 'run'}: {error}") from None
        except ValueError as error:  # a factor the task's model has nothing for (dynamics.check_factors)
            raise RobustnessError(f"{landscape.name}: {error}") from None
        for i, study in zip(members, studies):
            source, record = loaded[i]
            result[i] = {**_identity(source, record, landscape), "kind": "dynamics",
                         **dynamics_score(study, baseline_of(record, baseline))}
    return result


def _by_landscape(loaded: Sequence[tuple[str, RunRecord]]):
    """(landscape, indices of its runs) for the runs of each landscape: they share a batch. A
    stateful landscape's runs each bring their own state (observation statistics), so those
    are grouped per state."""
    groups: dict[str, list[int]] = defaultdict(list)
    for i, (_, record) in enumerate(loaded):
        groups[json.dumps([record.landscape, record.landscape_state], sort_keys=True, default=str)].append(i)
    for members in groups.values():
        try:
            landscape = landscapes.for_record(loaded[members[0]][1])
        except (landscapes.LandscapeError, landscapes.UnknownNameError) as error:
            raise landscapes.LandscapeError(f"{loaded[members[0]][0] or 'run'}: {error}") from None
        yield landscape, members


def _identity(source: str, record: RunRecord, landscape) -> dict:
    return {"file": source, "landscape": landscape.name, "label": record.label,
            "optimizer": record.optimizer.get("name"), "seed": record.seed, "final_fitness": record.final_fitness}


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
    """Per landscape: the method with the highest median score; the Mann-Whitney p-value
    against each other method where both have at least two defined scores (``tests``); the
    methods that could not be tested (``untested``); and whether the best beats every tested
    method at ``level``."""
    verdicts = []
    for landscape in dict.fromkeys(row["landscape"] for row in method_rows):
        rows = [r for r in method_rows if r["landscape"] == landscape]
        scored = [r for r in rows if r["median_score"] is not None]
        if not scored:
            verdicts.append({"landscape": landscape, "best": None, "median_score": None, "tests": [],
                             "untested": [r["label"] for r in rows], "significant": False})
            continue
        best = max(scored, key=lambda r: r["median_score"])
        tests, untested = [], []
        for comparison in comparison_rows:
            if comparison["landscape"] != landscape or best["label"] not in (comparison["a"], comparison["b"]):
                continue
            other = comparison["b"] if comparison["a"] == best["label"] else comparison["a"]
            if comparison["mann_whitney_p"] is None:
                untested.append(other)
            else:
                tests.append({"other": other, "p": comparison["mann_whitney_p"]})
        verdicts.append({
            "landscape": landscape,
            "best": best["label"],
            "median_score": best["median_score"],
            "tests": tests,
            "untested": untested,
            "significant": bool(tests) and all(t["p"] < level for t in tests),
        })
    return verdicts
