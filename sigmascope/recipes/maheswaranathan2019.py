"""Recipe: Maheswaranathan, Metz, Tucker, Choi & Sohl-Dickstein (2019), "Guided evolutionary
strategies", the least-squares demo of its reference notebooks (Figure 1).

Three methods on ``least-squares`` (n = 1000, m = 2000, a biased surrogate gradient with fresh
noise each step), from x = 0, for 10,000 iterations:

- Guided-ES: sigma 0.1, alpha 0.5, beta 2, k 1, one antithetic pair, SGD at 0.2;
- vanilla ES: the same estimator with alpha = 1 (isotropic) and beta 1, as every reference
  notebook runs it (beta 2 is the TF1 notebook's Guided-ES alone);
- gradient descent on the surrogate gradient alone, learning rate 5e-3.

The result is the ordering of loss - loss* (= f* - fitness): Guided-ES below vanilla ES below
surrogate gradient descent, which plateaus. The summary's ``claims`` state the ordering's two
steps as ratios of the median final gaps (the worse method's over the better's), each with its
bootstrap interval and the Mann-Whitney U test (``sigmascope.recipes.claims``). Runs are float32,
five seeds by default: at three, the two-sided Mann-Whitney test cannot go below p = 0.1, however
far apart the runs are, and every claim would stay undecided; at four it reaches 0.029 only
when every run of one method beats every run of the other, at five one pair out of order still
gives 0.016. The two
ES methods are one compiled call: they are one optimizer with per-run alpha and beta, so they
compile once, and every iteration evaluates all their runs' candidates, and computes all their
surrogate gradients, in one matrix product each; gradient descent is another call.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sigmascope import landscapes
from sigmascope.optimizers import GuidedES, Optimizer, RunRecord, SurrogateDescent, run_fused
from sigmascope.recipes import claims as claiming
from sigmascope.recipes.curves import Progress
from sigmascope.viewer import static

NAME = "maheswaranathan2019"
TITLE = "Maheswaranathan et al. 2019: Guided-ES on least squares with a biased surrogate"

ITERATIONS = 10_000
MEAN_EVERY = 100
DEFAULT_SEEDS = (0, 1, 2, 3, 4)  # 4 can decide only if every pair separates; 5 tolerates one out of order

# The report written at the end (robustness.report.build's settings). Sigma 0.01 per
# coordinate is a perturbation of length about 0.3 in 1000 dimensions. Fitness is a cost here
# (-loss), so scores are taken against each run's start (the share of improvement kept).
REPORT = {"sigma": 0.01}


@dataclass(frozen=True)
class Configuration:
    label: str
    slug: str

    def optimizer(self) -> Optimizer:
        if self.slug == "guided-es":
            return GuidedES(sigma=0.1, alpha=0.5, beta=2.0, subspace=1, population_size=2, learning_rate=0.2)
        if self.slug == "vanilla-es":
            return GuidedES(sigma=0.1, alpha=1.0, beta=1.0, subspace=1, population_size=2, learning_rate=0.2)
        return SurrogateDescent(learning_rate=5e-3)


def configurations() -> list[Configuration]:
    return [
        Configuration("Guided-ES", "guided-es"),
        Configuration("vanilla ES", "vanilla-es"),
        Configuration("gradient descent on the surrogate", "surrogate-descent"),
    ]


def work_units(seeds: Sequence[int]) -> int:
    return 2 * len(configurations()) * len(seeds) + 1


def run_all(seeds: Sequence[int] = DEFAULT_SEEDS, iterations: int = ITERATIONS, progress: Progress | None = None):
    problem = landscapes.get("least-squares")
    configs = configurations()
    results = []
    for group in (configs[:2], configs[2:]):  # the two ES methods together, then gradient descent
        if progress:
            progress(f"{' and '.join(c.label for c in group)}: {len(group) * len(seeds)} runs, one compiled call", 0)
        results += run_together(group, problem, seeds, iterations)
        if progress:
            progress("", len(group) * len(seeds))
    return results


def run_together(configs: Sequence[Configuration], problem, seeds: Sequence[int], iterations: int):
    """(configuration, record) for every configuration and seed, as one ``run_fused`` call: the
    configurations' optimizers must be of one kind and differ only in hyperparameters it sweeps
    per run (alpha and beta for the two ES methods)."""
    optimizers = [config.optimizer() for config in configs]
    if len({type(o) for o in optimizers}) != 1:
        raise ValueError("configurations run together must share one optimizer kind")
    base = optimizers[0]
    swept = {name: [getattr(o, name) for o in optimizers for _ in seeds] for name in base.swept
             if len({getattr(o, name) for o in optimizers}) > 1}
    fixed = {name: value for name, value in vars(base).items() if name not in swept}
    if any({k: v for k, v in vars(o).items() if k not in swept} != fixed for o in optimizers):
        raise ValueError("configurations run together may differ only in swept hyperparameters")
    # Every 100th mean: 10,000 means of 1000 parameters would make 40 MB records.
    records = run_fused(base, problem, iterations, seeds=list(seeds) * len(configs), dtype="float32",
                        mean_every=MEAN_EVERY, **swept)
    results = []
    for index, record in enumerate(records):
        config = configs[index // len(seeds)]
        record.run.update({"recipe": NAME, "label": config.label, "slug": config.slug})
        results.append((config, record))
    return results


def gap(record: RunRecord) -> np.ndarray:
    """loss - loss* per iteration, then after the last: f* - fitness."""
    best = record.landscape["constants"]["optimum_fitness"]
    return best - np.append(record.fitness, record.final_fitness)


def write(results, out: Path, progress: Progress | None = None) -> dict[str, list[Path]]:
    written: dict[str, list[Path]] = {"records": [], "pictures": []}
    if progress:
        progress(f"writing {len(results)} run records", 0)
    for config, record in results:
        written["records"].append(record.save(out / "least-squares" / f"{config.slug}_seed{record.seed}"))
        if progress:
            progress("", 1)
    curves = [(config.label, gap(record)) for config, record in results]
    written["pictures"].append(
        static.curves_png(curves, out / "fig1-least-squares.png", ylabel="loss - loss*", log=True, title=TITLE)
    )
    if progress:
        progress("", 1)
    return written


def summarize(results) -> dict:
    rows = []
    for config in configurations():
        gaps = np.array([gap(r) for c, r in results if c == config])
        checkpoints = sorted({0, min(1000, gaps.shape[1] - 1), gaps.shape[1] - 1})
        rows.append(
            {
                "label": config.label,
                "seeds": [r.seed for c, r in results if c == config],
                "median_gap_at": {str(t): float(np.median(gaps[:, t])) for t in checkpoints},
                "final_gaps": gaps[:, -1].tolist(),
            }
        )
    return {"recipe": NAME, "title": TITLE, "iterations": results[0][1].iterations, "configurations": rows,
            "claims": claims(rows)}


def claims(rows: list[dict]) -> list[dict]:
    """Figure 1's ordering, step by step: each method's final loss - loss* below the next's, as
    the ratio of median final gaps (the worse over the better: above 1 if the claim holds)."""
    by_label = {row["label"]: row for row in rows}
    order = [c.label for c in configurations() if c.label in by_label]
    return [claiming.compare(f"{better}'s final loss - loss* is below {worse}'s", by_label[worse]["final_gaps"],
                             by_label[better]["final_gaps"], (worse, better), unit="loss - loss* (dimensionless)")
            for better, worse in zip(order, order[1:])]
