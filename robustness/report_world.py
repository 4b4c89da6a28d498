"""The report's second kind of robustness: to the world (``robustness.dynamics``), beside the
parameter robustness of Lehman et al. (2018), and how the two relate.

For one landscape's runs, ``world_part`` makes each run's dynamics study (the same numbers as
``sigmascope robustness --dynamics``), the per-method rows, the pairwise tests and the verdict
exactly as for the parameter scores, and the rank correlation of the two scores across runs:
Spearman's rho (``scipy.stats.spearmanr``) over the runs where both are defined, with its
p-value and a percentile bootstrap 95 % interval (runs resampled with replacement, seeded).
A positive rho says the runs whose neighbourhood in parameter space is good are also the ones
that tolerate another world; no peer library measures either, let alone both.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field

import numpy as np

from sigmascope.optimizers.records import RunRecord
from sigmascope.robustness import runs as robust

RESAMPLES = 2000  # of the correlation's bootstrap
CONFIDENCE = 0.95


@dataclass
class WorldPart:
    """One landscape's dynamics robustness: per-run entries, methods, tests, verdict, correlation."""

    factors: dict[str, list[float]]
    entries: list[dict]  # per run, in the runs' order (``robust.study_runs_dynamics``)
    methods: list[dict]
    comparisons: list[dict]
    verdict: dict
    correlation: dict  # rho, p, interval, n (runs with both scores defined), notes
    pairs: list[dict] = field(default_factory=list)  # per run: label, seed, parameter and dynamics score

    def to_dict(self) -> dict:
        return asdict(self)


def world_part(group: Sequence[tuple[str, RunRecord]], parameter_entries: Sequence[dict], factors: dict,
               points: int, episodes: int, seed: int, baseline, level: float) -> WorldPart:
    """The dynamics studies of ``group`` and their statistics; ``parameter_entries`` are the
    same runs' parameter-robustness entries (for the correlation)."""
    entries = robust.study_runs_dynamics(group, factors, points, episodes, seed, baseline)
    rows = robust.methods(entries)
    comparisons = robust.comparisons(rows, seed=seed)
    (verdict,) = robust.most_robust(rows, comparisons, level)
    pairs = [{"label": world["label"], "seed": world["seed"], "parameter_score": parameter["score"],
              "dynamics_score": world["score"]} for world, parameter in zip(entries, parameter_entries)]
    both = [(p["parameter_score"], p["dynamics_score"]) for p in pairs
            if p["parameter_score"] is not None and p["dynamics_score"] is not None]
    return WorldPart(factors={k: list(v) for k, v in factors.items()}, entries=entries, methods=rows,
                     comparisons=comparisons, verdict=verdict, correlation=rank_correlation(both, seed), pairs=pairs)


def rank_correlation(pairs: Sequence[tuple[float, float]], seed: int = 0, resamples: int = RESAMPLES) -> dict:
    """Spearman's rho of (x, y) pairs, its p-value and a bootstrap interval; None where there
    are too few pairs or no spread (``notes`` says which)."""
    from scipy import stats

    result = {"n": len(pairs), "rho": None, "p": None, "interval": None, "notes": []}
    x, y = (np.asarray(v, dtype=float) for v in zip(*pairs)) if pairs else (np.array([]), np.array([]))
    if len(pairs) < 3:
        result["notes"].append("fewer than three runs with both scores defined: no correlation")
        return result
    if np.ptp(x) == 0 or np.ptp(y) == 0:
        result["notes"].append("one of the scores is the same for every run: no rank correlation")
        return result
    with warnings.catch_warnings():  # tied ranks: scipy's p-value stands, it may warn
        warnings.simplefilter("ignore", RuntimeWarning)
        rho, p = stats.spearmanr(x, y)
    result["rho"], result["p"] = float(rho), float(p)
    rng = np.random.default_rng(seed)
    samples = []
    for _ in range(resamples):
        pick = rng.integers(0, len(x), len(x))
        if np.ptp(x[pick]) and np.ptp(y[pick]):
            samples.append(_spearman(x[pick], y[pick]))
    if samples:
        tail = (1 - CONFIDENCE) / 2
        result["interval"] = [float(np.quantile(samples, tail)), float(np.quantile(samples, 1 - tail))]
    return result


def _spearman(x: np.ndarray, y: np.ndarray) -> float:
    """Pearson's r of the ranks (average ranks for ties): Spearman's rho, without scipy's checks."""
    from scipy.stats import rankdata

    rx, ry = rankdata(x) - (len(x) + 1) / 2, rankdata(y) - (len(y) + 1) / 2
    return float(rx @ ry / math.sqrt((rx @ rx) * (ry @ ry)))


def sweep_curves(part: WorldPart, labels: Sequence[str], colours: dict[str, str]) -> dict[str, list[dict]]:
    """Per factor, per method: the median over its runs of each run's median return at each
    value, with the runs' inter-quartile band."""
    curves: dict[str, list[dict]] = {}
    for name in part.factors:
        curves[name] = []
        for label in labels:
            runs = [e["sweeps"][name] for e in part.entries if e["label"] == label]
            if not runs:
                continue
            medians = np.array([run["median"] for run in runs])  # (runs, values)
            curves[name].append({"label": label, "colour": colours[label], "values": runs[0]["values"],
                                 "median": np.median(medians, axis=0).tolist(),
                                 "q25": np.quantile(medians, 0.25, axis=0).tolist(),
                                 "q75": np.quantile(medians, 0.75, axis=0).tolist()})
    return curves


def summary_lines(landscape: str, part: WorldPart, p_value, level: float) -> list[str]:
    """What the report's summary says of a landscape's world robustness and the correlation."""
    verdict, factors = part.verdict, ", ".join(f"{k} {lo:g}:{hi:g}" for k, (lo, hi) in part.factors.items())
    if verdict["best"] is None:
        line = f"{landscape}, the world ({factors}): no run has a defined dynamics score"
    else:
        line = (f"{landscape}, the world ({factors}): most world-robust is {verdict['best']} "
                f"(median dynamics score {verdict['median_score']:.3f})")
        if verdict["tests"]:
            tests = ", ".join(f"{t['other']} p = {p_value(t['p'])}" for t in verdict["tests"])
            count = len(verdict["tests"])
            if verdict["significant"]:
                line += ", significantly more than " + (f"each of the {count} other methods" if count > 1 else
                                                         "the other method")
            else:
                line += ", not significantly more than " + (f"all {count} other methods" if count > 1 else
                                                             "the other method") + f" at p < {level:g}"
            line += f" (Mann-Whitney U: {tests})"
    correlation = part.correlation
    if correlation["rho"] is None:
        tail = f"; parameter against world robustness: {correlation['notes'][0]}."
    else:
        interval = correlation["interval"]
        shown = f", 95 % CI {interval[0]:.2f} to {interval[1]:.2f}" if interval else ""
        tail = (f"; parameter against world robustness across {correlation['n']} runs: Spearman rho = "
                f"{correlation['rho']:.2f}{shown}, p = {p_value(correlation['p'])}.")
    return [line + tail]
