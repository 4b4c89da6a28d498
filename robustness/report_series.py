"""The series each figure of the robustness report draws, cut down to what a screen shows.

Per landscape and method: the mean trajectories and, on the slider, the kept populations over
the 2-D landscape; fitness at the mean against expected fitness (Lehman et al. 2018, Figure 3);
learning curves against evaluations; the perturbed fitness for the violins (Figures 7/8); the
median score against the perturbation scale. ``robustness.figures`` turns them into plotly
figures. The two random subsamplings (populations, violins) draw from ``draws``: streams of the
study's seed, one per figure kind and landscape.
"""

from __future__ import annotations

import zlib
from collections.abc import Sequence

import numpy as np

from sigmascope.landscapes.base import Landscape
from sigmascope.optimizers.records import RunRecord
from sigmascope.robustness.expected import expected_fitness_along
from sigmascope.robustness.report_model import (
    FRAMES,
    POINTS,
    POPULATION_POINTS,
    VIOLIN_POINTS,
    Settings,
    Studies,
)
from sigmascope.util.arrays import decimate, evenly_spaced

Group = Sequence[tuple[str, RunRecord]]  # one landscape's (source, record) pairs
# Which stream of the study's seed each kind of draw takes (SeedSequence spawn keys).
POPULATION_DRAWS, VIOLIN_DRAWS = 1, 2


def draws(seed: int, stream: int, landscape: str) -> np.random.Generator:
    """The generator of one kind of draw on one landscape, derived from the study's seed: the
    same seed gives the same figures, and a figure's draw does not depend on which other
    landscapes or figures the report holds (nor on their order)."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(stream, zlib.crc32(landscape.encode()))))


def trajectories(group: Group, colours: dict[str, str]) -> list[dict]:
    """Every run's mean trajectory over a 2-D landscape, at most ``POINTS`` means each."""
    result = []
    for _, record in group:
        path = decimate(record.mean_trajectory, POINTS)
        result.append({"label": record.label, "seed": record.seed, "colour": colours[record.label],
                       "x": path[:, 0], "y": path[:, 1]})
    return result


def populations(group: Group, labels: Sequence[str], colours: dict[str, str], rng: np.random.Generator) -> dict | None:
    """Per method, the kept populations of all its runs at up to ``FRAMES`` iterations (the
    slider's steps), at most ``POPULATION_POINTS`` points per step (drawn with ``rng``)."""
    having = [record for _, record in group if record.has_population]
    if not having:
        return None
    kept = sorted(set().union(*(set(r.population_iterations.tolist()) for r in having)))
    iterations = [int(kept[i]) for i in evenly_spaced(len(kept), FRAMES)]
    result = []
    for label in labels:
        records = [r for r in having if r.label == label]
        if not records:
            continue
        frames = []
        for iteration in iterations:
            points = [r.population[list(r.population_iterations).index(iteration)]
                      for r in records if iteration in r.population_iterations]
            points = np.concatenate(points) if points else np.zeros((0, 2))
            if len(points) > POPULATION_POINTS:
                points = points[rng.choice(len(points), POPULATION_POINTS, replace=False)]
            frames.append({"x": points[:, 0], "y": points[:, 1]})
        result.append({"label": label, "colour": colours[label], "frames": frames})
    return {"iterations": iterations, "groups": result}


def fitness_curves(group: Group, labels: Sequence[str], colours: dict[str, str], landscape: Landscape,
                   seed: int) -> list[dict]:
    """Per method, the median over its runs of fitness at the mean and expected fitness
    (Figure 3): estimated afresh for pure-JAX landscapes (JAX key ``seed``), the optimizer's
    own population mean otherwise."""
    curves = []
    for label in labels:
        traces = []
        for record in (r for _, r in group if r.label == label):
            if landscape.pure_jax:
                traces.append(expected_fitness_along(record, landscape, seed=seed, points=POINTS // 2))
            else:
                index = evenly_spaced(record.iterations, POINTS // 2)
                traces.append({"iterations": index.tolist(), "fitness_at_mean": record.fitness[index].tolist(),
                               "expected_fitness": record.expected_fitness[index].tolist()})
        # The longest run's iterations: runs of one method share them unless some stopped early
        # (CMA-ES on pycma's criteria), which np.interp then holds at their last value.
        grid = np.asarray(max(traces, key=lambda t: t["iterations"][-1])["iterations"], dtype=float)
        curves.append({"label": label, "colour": colours[label], "iterations": grid.tolist(),
                       "fitness_at_mean": _median_on(grid, traces, "fitness_at_mean"),
                       "expected_fitness": _median_on(grid, traces, "expected_fitness"),
                       "expected_source": "fresh samples" if landscape.pure_jax else "the optimizer's population"})
    return curves


def _median_on(grid: np.ndarray, traces: Sequence[dict], key: str) -> list[float] | None:
    """The median over ``traces`` of ``key``, each interpolated to ``grid``; None if a trace lacks it."""
    if any(t[key] is None for t in traces):
        return None
    return np.median([np.interp(grid, t["iterations"], t[key]) for t in traces], axis=0).tolist()


def learning_curves(group: Group, labels: Sequence[str], colours: dict[str, str]) -> list[dict]:
    """Per method, the median and inter-quartile range across its runs against evaluations."""
    curves = []
    for label in labels:
        records = [r for _, r in group if r.label == label]
        longest = max(records, key=lambda r: r.evaluations[-1] if r.iterations else 0)  # as fitness_curves
        grid = decimate(np.asarray(longest.evaluations, dtype=float), POINTS)
        values = np.array([np.interp(grid, r.evaluations, r.fitness) for r in records])
        q25, median, q75 = np.quantile(values, [0.25, 0.5, 0.75], axis=0)
        curves.append({"label": label, "colour": colours[label], "evaluations": grid, "median": median,
                       "q25": q25, "q75": q75})
    return curves


def violins(studies: Studies, settings: Settings, labels: Sequence[str], colours: dict[str, str],
            rng: np.random.Generator) -> list[dict]:
    """Per method, its runs' perturbed fitness pooled (at most ``VIOLIN_POINTS`` values, drawn
    with ``rng``) and each run's unperturbed fitness, at the study's sigma."""
    at_sigma = studies.at(settings.sigma)
    groups = []
    for label in labels:
        pooled = np.concatenate([s.perturbed for s in at_sigma if s.label == label])
        if pooled.size > VIOLIN_POINTS:
            pooled = rng.choice(pooled, VIOLIN_POINTS, replace=False)
        groups.append({"label": label, "colour": colours[label], "perturbed": pooled,
                       "unperturbed": [s.entry["unperturbed"] for s in at_sigma if s.label == label]})
    return groups


def sweep(studies: Studies, settings: Settings, labels: Sequence[str], colours: dict[str, str]) -> list[dict]:
    """Per method, the median defined score at each sigma of the sweep (None: none defined)."""
    curves = []
    for label in labels:
        medians = []
        for sigma in settings.sweep_sigmas:
            defined = [s.score for s in studies.at(sigma) if s.label == label and s.score is not None]
            medians.append(float(np.median(defined)) if defined else None)
        curves.append({"label": label, "colour": colours[label], "sigmas": settings.sweep_sigmas,
                       "median_scores": medians})
    return curves
