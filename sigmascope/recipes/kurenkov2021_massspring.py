"""Recipe: Kurenkov & Maksudov (2021), section 3.2 and Figure 2, "when DRS gradients are
misleading": DiffTaichi's mass-spring robot (``landscapes/massspring.py``) learns to walk right,
with the gradient of a simulator whose naive contact handling makes that gradient useless for
gradient descent, and Guided-ES that uses it anyway.

Four methods, each seed from the same controller (``Controller.initial(seed)``, DiffTaichi's
initialization), all with the reference code's update, a step of length 0.2 along the
normalized gradient estimate (update rule ``normalized``):

- gradient descent on the naive simulator's gradient (``massspring``);
- gradient descent on the time-of-impact simulator's gradient (``massspring-toi``: that
  simulator is also what its curve measures);
- vanilla ES (OpenAI-ES with raw fitness, 10 antithetic pairs, sigma 0.01 per coordinate);
- Guided-ES with the naive gradient (10 pairs, sigma 0.01 over the whole vector, alpha 0.5,
  beta 2, the last k = 4 gradients), on ``massspring``.

The hyperparameters are the reference script's (mass_spring_experiment.sh), not searched.

What is spent is *simulations*, counted as the reference code counts them: vanilla ES 2P = 20
per iteration, Guided-ES 2P + 1 = 21 (its gradient comes from one more simulation, at the
mean), gradient descent 1. A curve's point t is the fitness of the mean after t iterations,
against the t x (simulations per iteration) spent to get there. ES runs get ``ITERATIONS``
simulations each; gradient descent at most ``GD_ITERATIONS`` iterations (the reference ran
2000: enough to see it stall, and each iteration differentiates a whole episode).

The ES budget is a deliberate deviation, to fit two cores: the reference ran Guided-ES for
5,000 iterations (about 105,000 simulations) and vanilla ES for 10,000 (200,000). A run that has
not reached the threshold within ``ITERATIONS`` simulations is censored there; the summary says
how many were (``censored_at_budget``) and counts them as slower than any run that reached it,
so where vanilla ES is censored the speed-up of Guided-ES is understated. The claim
(``claims``: Guided-ES reaches the threshold in fewer simulations than vanilla ES) treats them
as censored at the simulations they spent: the ratio of Kaplan-Meier medians with its bootstrap
interval, and Gehan's test (``sigmascope.recipes.claims``).

Threshold ("a satisfactory distance"): the paper's plot counts the task as solved near a
"total reward" of 38.5, which is 100 x the head's final x; the head starts at 0.225, so that is
a distance of 0.16 here.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sigmascope import landscapes
from sigmascope.landscapes import massspring
from sigmascope.optimizers import (
    GuidedES,
    OpenES,
    Optimizer,
    RunRecord,
    SurrogateDescent,
    run_fused,
)
from sigmascope.recipes import claims as claiming
from sigmascope.recipes import curves
from sigmascope.recipes.curves import Progress
from sigmascope.viewer import static

NAME = "kurenkov2021-massspring"
TITLE = "Kurenkov & Maksudov 2021: Guided-ES by a misleading simulator gradient, the mass-spring robot"
ITERATIONS = 10_000  # the budget: simulations per ES run (--iterations overrides it)
GD_ITERATIONS = 2000
DEFAULT_SEEDS = tuple(range(10))  # the paper ran 5-6; runs vary so much that 10 are needed for a median
THRESHOLD = 0.16  # grid units: the paper's "solved" total reward 38.5 less the head's start, 22.5
STEP = 0.2  # the reference's step length along the normalized gradient
DEVIATIONS = (
    "ES runs get 10,000 simulations, where the reference ran Guided-ES for about 105,000 and vanilla ES for "
    "200,000: runs that did not reach the threshold are censored at the budget (censored_at_budget), which "
    "understates Guided-ES's speed-up when vanilla ES is censored",
)

# The report at the end: robustness of the final controllers, at the ES's own sigma (0.01 per
# coordinate); scores against each run's start (the share of the distance gained that is kept).
REPORT = {"sigma": 0.01, "perturbations": 100, "baseline": "start"}


@dataclass(frozen=True)
class Method:
    label: str
    slug: str
    landscape: str
    simulations_per_iteration: int
    hyperparameters: dict = field(default_factory=dict)

    def optimizer(self) -> Optimizer:
        h = self.hyperparameters
        if self.slug.startswith("gd-"):
            return SurrogateDescent(learning_rate=STEP, update="normalized")
        if self.slug == "vanilla-es":
            return OpenES(sigma=h["sigma"], population_size=2 * h["pairs"], shaping="none",
                          learning_rate=STEP, update="normalized")
        return GuidedES(sigma=h["sigma"], alpha=h["alpha"], beta=h["beta"], subspace=h["k"],
                        population_size=2 * h["pairs"], learning_rate=STEP, update="normalized")

    def iterations(self, budget: int) -> int:
        steps = max(1, budget // self.simulations_per_iteration)
        return min(steps, GD_ITERATIONS) if self.slug.startswith("gd-") else steps


METHODS = (
    Method("gradient descent, naive gradient", "gd-naive", "massspring", 1),
    Method("gradient descent, time-of-impact gradient", "gd-toi", "massspring-toi", 1),
    Method("vanilla ES", "vanilla-es", "massspring", 20, {"sigma": 0.01, "pairs": 10}),
    Method("Guided-ES, naive gradient", "guided-es", "massspring", 21,
           {"sigma": 0.01, "pairs": 10, "alpha": 0.5, "beta": 2.0, "k": 4}),
)


def configurations() -> list[Method]:
    return list(METHODS)


def work_units(seeds: Sequence[int]) -> int:
    return len(METHODS) + 1


def start(seed: int) -> np.ndarray:
    """Seed ``seed``'s initial controller, shared by every method."""
    robot = massspring.robot_b()
    return massspring.Controller.for_robot(robot).initial(seed=seed)


def run_all(seeds: Sequence[int] = DEFAULT_SEEDS, iterations: int = ITERATIONS, progress: Progress | None = None):
    """Every method on every seed (one compiled call per method, vmapped over the seeds)."""
    seeds = [int(s) for s in seeds]
    results = []
    for method in METHODS:
        steps = method.iterations(iterations)
        if progress:
            progress(f"{method.label}: {len(seeds)} seeds x {steps} iterations", 0)
        records = run_fused(method.optimizer(), landscapes.get(method.landscape), steps, seeds=seeds,
                            starts=[start(s) for s in seeds], mean_every=max(1, steps // 20))
        for record in records:
            record.run.update({"recipe": NAME, "label": method.label, "slug": method.slug, "budget": iterations,
                               "simulations_per_iteration": method.simulations_per_iteration})
            results.append((method, record))
        if progress:
            progress("", 1)
    return results


def learning_curve(record: RunRecord) -> tuple[np.ndarray, np.ndarray]:
    """(simulations spent, distance of the mean then): t iterations cost t x their simulations."""
    per = int(record.run["simulations_per_iteration"])
    spent = np.arange(record.iterations + 1) * per
    return spent, np.append(record.fitness, record.final_fitness)


def simulations_to(record: RunRecord, level: float = THRESHOLD) -> int:
    """Simulations spent when the mean first walked ``level`` or further; the budget if never."""
    spent, distance = learning_curve(record)
    return curves.first_spent(spent, distance >= level, int(record.run["budget"]))


def last_fifth(record: RunRecord) -> float:
    """Mean distance of the mean over the run's last fifth of iterations: where it stays, not
    the best it touched (the paper notes that Guided-ES swings between iterations)."""
    distance = learning_curve(record)[1]
    return float(np.mean(distance[-max(1, len(distance) // 5):]))


def _reached(record: RunRecord) -> bool:
    return bool(np.any(learning_curve(record)[1] >= THRESHOLD))


def _median_or_none(hits: list[int | None]) -> float | None:
    """The median of simulations to the threshold, a run that never reached it counting as
    more than any that did; None when the median run did not reach it."""
    median = float(np.median([h if h is not None else np.inf for h in hits]))
    return median if np.isfinite(median) else None


def write(results, out: Path, progress: Progress | None = None) -> dict[str, list[Path]]:
    written: dict[str, list[Path]] = {"records": [], "pictures": []}
    if progress:
        progress(f"writing {len(results)} run records", 0)
    for method, record in results:
        written["records"].append(record.save(out / "massspring" / f"{method.slug}_seed{record.seed}"))
    budget = int(results[0][1].run["budget"])
    series = []
    for method in METHODS:
        records = [r for m, r in results if m == method]
        if records:
            grid, values = curves.on_a_grid([learning_curve(r) for r in records], budget)
            reach = min(budget, max(int(learning_curve(r)[0][-1]) for r in records))
            series.append((method.label, grid[:reach], values[:, :reach]))
    written["pictures"].append(static.bands_png(
        series, out / "fig2-massspring.png", xlabel="simulations (log scale)", ylabel="distance walked by the head",
        threshold=THRESHOLD, title=TITLE, log_x=True))  # gradient descent acts in its first hundred
    written["pictures"].append(_gaits_png(results, out / "massspring-gaits.png"))
    if progress:
        progress("", 1)
    return written


def _gaits_png(results, path: Path) -> Path:
    """Each method's farthest final controller, the robot drawn at a few instants of its episode."""
    robot = massspring.robot_b()
    rows = []
    for method in METHODS:
        records = [r for m, r in results if m == method]
        if not records:
            continue
        best = max(records, key=lambda r: r.final_fitness)
        collision = landscapes.get(method.landscape).constants["collision"]
        trace = massspring.simulate(best.final_mean, collision, robot, record=True)
        rows.append((f"{method.label}, seed {best.seed}: {best.final_fitness:.3f}", np.asarray(trace["positions"])))
    return static.mass_spring_png(rows, robot.springs, robot.actuation > 0, massspring.Constants().ground, path)


def summarize(results) -> dict:
    from scipy import stats

    rows = []
    for method in METHODS:
        records = [r for m, r in results if m == method]
        if not records:
            continue
        hits = [simulations_to(r) if _reached(r) else None for r in records]
        rows.append({
            "label": method.label, "slug": method.slug, "landscape": method.landscape,
            "seeds": [r.seed for r in records], "hyperparameters": method.hyperparameters,
            "simulations_per_iteration": method.simulations_per_iteration,
            "iterations": records[0].iterations, "simulations_spent": int(learning_curve(records[0])[0][-1]),
            "simulations_to_threshold": hits, "reached": sum(h is not None for h in hits),
            "censored_at_budget": sum(h is None for h in hits),
            "median_simulations_to_threshold": _median_or_none(hits),
            "final_distances": [r.final_fitness for r in records],
            "last_fifth_distances": [last_fifth(r) for r in records],
            "best_distances": [float(learning_curve(r)[1].max()) for r in records],
        })
    by_slug = {row["slug"]: row for row in rows}
    comparison = None
    if "guided-es" in by_slug and "vanilla-es" in by_slug:
        guided, vanilla = by_slug["guided-es"], by_slug["vanilla-es"]
        comparison = {"question": "does Guided-ES reach the threshold in fewer simulations than vanilla ES?",
                      "never_reached_counts_as": "more than any run that reached it"}
        if None not in (guided["median_simulations_to_threshold"], vanilla["median_simulations_to_threshold"]):
            comparison["median_ratio"] = (vanilla["median_simulations_to_threshold"]
                                          / guided["median_simulations_to_threshold"])
        if len(guided["seeds"]) > 1:
            def never(hits):  # ranks only: inf is "last"
                return [h if h is not None else np.inf for h in hits]

            test = stats.mannwhitneyu(never(guided["simulations_to_threshold"]),
                                      never(vanilla["simulations_to_threshold"]), alternative="less")
            comparison.update({"mann_whitney_u": float(test.statistic), "p_one_sided": float(test.pvalue)})
    return {"recipe": NAME, "title": TITLE, "budget_simulations": int(results[0][1].run["budget"]),
            "gd_iterations": GD_ITERATIONS, "threshold": THRESHOLD, "methods": rows,
            "guided_vs_vanilla": comparison, "claims": claims(rows), "deviations": list(DEVIATIONS)}


def claims(rows: list[dict]) -> list[dict]:
    """Figure 2's claim: Guided-ES with the misleading gradient reaches the threshold in fewer
    simulations than vanilla ES; a run that never did is censored at the simulations it spent."""
    by_slug = {row["slug"]: row for row in rows}
    if "guided-es" not in by_slug or "vanilla-es" not in by_slug:
        return []
    guided, vanilla = by_slug["guided-es"], by_slug["vanilla-es"]

    def spent(row):
        hits = row["simulations_to_threshold"]
        return [row["simulations_spent"] if h is None else h for h in hits], [h is None for h in hits]

    (v, v_censored), (g, g_censored) = spent(vanilla), spent(guided)
    return [claiming.compare(f"{guided['label']} reaches the threshold in fewer simulations than {vanilla['label']}",
                             v, g, (vanilla["label"], guided["label"]), censored=(v_censored, g_censored),
                             unit="simulations")]
