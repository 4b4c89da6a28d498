"""Recipe: Lehman, Chen, Clune & Stanley (2018), section 4 ("ES is more than a finite-difference
approximator"): on the humanoid, ES finds policies more robust to parameter perturbation than
TRPO's and a GA's of the same return, and TRPO's are more robust than the GA's. Scaled down to
fit two cores:

- the task is gymnasium's Humanoid-v5 cut to 200 steps (3 s; ``humanoid-200``) with a linear
  policy on Salimans-normalized observations (5933 parameters), instead of 1000 steps and a
  256-256 MLP (167k parameters);
- populations of 40 instead of thousands: OpenAI-ES with Salimans et al.'s humanoid
  hyperparameters, as Lehman et al.'s appendix uses them (20 antithetic pairs, sigma 0.02,
  centred ranks, L2 coefficient 0.005: the decay that keeps the parameters small against
  sigma), but Adam at 0.005 instead of their 0.01; and the GA of Such et al. (40 individuals,
  the best 5 % as parents as Lehman et al.'s appendix A.2 keeps them: 2 of 40, mutation sigma
  ``GA_SIGMA``, elitism, the elite picked by re-evaluating the top 10 on 30 episodes each,
  which the episode counts include);
- "trained to a common return": every run stops once its mean (the GA's elite) has returned at
  least ``COMMON_RETURN`` in ``PATIENCE`` iterations in a row (returns vary with the reset noise:
  a single lucky episode would otherwise end a GA run within a few generations), or after
  ``ITERATIONS``. The zero policy returns about 200 (it falls after about 40 steps).

Adam at 0.01 does not train at 40 candidates a generation, where Salimans et al. had 10,000
episodes and a gradient estimate about 16 times less noisy: with it no ES run reaches the
common return in 150 iterations (seeds 0-3 end at returns 170-189, below the zero policy's
200; without the L2 term seeds 0 and 1 end at 181 and 163), while at 0.005 with the L2 term
seeds 0 and 1 reach it in 53 and 61 iterations.

Two departures from Salimans et al.'s training, kept on purpose at this scale: the observation
statistics learn from 10 % of a generation's episodes (theirs: 1 % of 10,000; 1 % of 40 would
be a single episode every few generations), and the actions carry no noise (theirs: N(0, 0.01)
added in training), so that a policy's return depends on its parameters and the reset alone.
The summary lists both (``deviations``).

The paper's third method, TRPO (OpenAI baselines', as theirs), trains the same linear policy
with baselines' MuJoCo settings (``optimizers.TRPO``: 1024 environment steps per update, on the
same normalized observations, its running statistics learnt from its own rollouts) but the
trust region of Lehman et al.'s appendix A.3, a max KL of 0.1 nats (baselines': 0.01), to the
same common return with the same patience, at most ``ITERATIONS`` updates; its record counts
environment steps (``run["env_steps"]``) as well as episodes.

Robustness is then studied at ES's sigma (0.02) and at the GA's, every run's final policy
perturbed with isotropic Gaussian noise, scores = median perturbed return / unperturbed return,
and the methods compared pairwise (Mann-Whitney U, Welch, Cliff's delta) in ``summary.json``,
with the paper's three claims (ES more robust than TRPO, ES more robust than the GA, TRPO more
robust than the GA) each checked at both sigmas: the difference of median scores with its
bootstrap interval, the Mann-Whitney p and a verdict (``claims``, ``sigmascope.recipes.claims``);
the report shows the study at ES's sigma with its sweep, and the claims.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sigmascope import landscapes
from sigmascope.optimizers import TRPO, GeneticAlgorithm, OpenES, Optimizer, run, train
from sigmascope.recipes import claims as claiming
from sigmascope.recipes.curves import Progress
from sigmascope.robustness import runs as robust
from sigmascope.viewer import static

NAME = "lehman2018-humanoid"
TITLE = "Lehman et al. 2018, section 4, scaled down: ES vs GA vs TRPO policies on Humanoid-v5 (200 steps), robustness"
ITERATIONS = 150  # at most, per run
DEFAULT_SEEDS = (0, 1, 2, 3)
LANDSCAPE = "humanoid-200"
COMMON_RETURN = 300.0
PATIENCE = 3  # iterations in a row at the common return: one lucky reset must not end a run
ES_SIGMA = 0.02
ES_LEARNING_RATE = 0.005  # Salimans et al.: 0.01, with 250 times more episodes per generation
ES_L2 = 0.005  # Salimans et al.'s l2coeff (configurations/humanoid.json)
ELITE_CANDIDATES, ELITE_EPISODES = 10, 30  # Such et al.: the top 10 re-evaluated on 30 episodes each
GA_SIGMA = 0.00224  # Lehman et al.'s (and Such et al.'s) humanoid mutation sigma
POPULATION = 40
GA_PARENTS = POPULATION // 20  # Lehman et al., A.2: the top 5 % breed
TRPO_MAX_KL = 0.1  # Lehman et al., A.3 (baselines' MuJoCo default: 0.01), nats per sample
STUDY_PERTURBATIONS = 100
DEVIATIONS = (
    "ES's Adam at 0.005, not Salimans et al.'s 0.01: at 40 candidates a generation 0.01 does not reach the "
    "common return in 150 iterations",
    "observation statistics from 10 % of each generation's episodes (Salimans et al.: 1 % of 10,000)",
    "no action noise in training (Salimans et al.: N(0, 0.01) added to every action)",
)

# The report: the study at ES's sigma (and its 0.25x-4x sweep), fewer perturbations than the
# default so that it takes minutes, not an hour, on two cores. And the world's robustness: are
# ES's parameter-robust walkers also robust to a heavier or lighter body, other ground friction
# and shoves (robustness.dynamics)? 5 values x 4 episodes per factor, 20 random worlds per run:
# 84 episodes a run.
REPORT = {"sigma": ES_SIGMA, "perturbations": 60,
          "dynamics": {"mass": (0.7, 1.3), "friction": (0.5, 1.5), "push": (0.0, 50.0)},
          "dynamics_points": 5, "dynamics_episodes": 4}


@dataclass(frozen=True)
class Method:
    label: str
    slug: str
    sigma: float | None  # its search distribution's spread; TRPO has none in parameter space

    def optimizer(self) -> Optimizer:
        if self.slug == "es":
            return OpenES(sigma=self.sigma, population_size=POPULATION, learning_rate=ES_LEARNING_RATE,
                          update="adam", weight_decay=ES_L2)
        return GeneticAlgorithm(sigma=self.sigma, population_size=POPULATION, truncation=GA_PARENTS,
                                elite_candidates=ELITE_CANDIDATES, elite_episodes=ELITE_EPISODES)

    def run(self, iterations: int, seed: int, backend=None):
        """One run to the common return, on a fresh landscape (its observation statistics are the
        run's own). TRPO runs in this process whatever the backend."""
        landscape = landscapes.get(LANDSCAPE)
        if self.slug == "trpo":
            return train(TRPO(max_kl=TRPO_MAX_KL), landscape, iterations, seed=seed, stop_at=COMMON_RETURN,
                         stop_patience=PATIENCE)
        return run(self.optimizer(), landscape, iterations, seed=seed, stop_at=COMMON_RETURN,
                   stop_patience=PATIENCE, backend=backend)


METHODS = (Method("ES", "es", ES_SIGMA), Method("GA", "ga", GA_SIGMA), Method("TRPO", "trpo", None))
STUDY_SIGMAS = (ES_SIGMA, GA_SIGMA)  # the studies: at ES's sigma and at the GA's (Lehman et al.'s two)
CLAIMS = (("ES", "TRPO"), ("ES", "GA"), ("TRPO", "GA"))  # the paper's: the first more robust than the second


def configurations() -> list[Method]:
    return list(METHODS)


def work_units(seeds: Sequence[int]) -> int:
    return len(METHODS) * len(seeds) + 1


def run_all(seeds: Sequence[int] = DEFAULT_SEEDS, iterations: int = ITERATIONS, progress: Progress | None = None,
            backend=None):
    """Every method on every seed; ``backend`` evaluates the episodes (the local one by default,
    or an ``optimizers.ray_backend.RayBackend``: the records do not depend on it)."""
    results = []
    for method in METHODS:
        for seed in seeds:
            if progress:
                progress(f"{method.label}, seed {seed}: to a return of {COMMON_RETURN:g}", 0)
            record = method.run(iterations, int(seed), backend)
            record.run.update({"recipe": NAME, "label": method.label, "slug": method.slug})
            results.append((method, record))
            if progress:
                progress("", 1)
    return results


def write(results, out: Path, progress: Progress | None = None) -> dict[str, list[Path]]:
    written: dict[str, list[Path]] = {"records": [], "pictures": []}
    if progress:
        progress(f"writing {len(results)} run records", 0)
    for method, record in results:
        written["records"].append(record.save(out / LANDSCAPE / f"{method.slug}_seed{record.seed}"))
    curves = [(method.label, np.append(record.fitness, record.final_fitness)) for method, record in results]
    ylabel = "return of the mean (ES; TRPO's deterministic policy) or elite (GA)"
    written["pictures"].append(static.curves_png(curves, out / "training-returns.png", ylabel=ylabel, title=TITLE))
    if progress:
        progress("", 1)
    return written


def summarize(results) -> dict:
    """Training (iterations and episodes to the common return) and robustness at each method's
    sigma with the statistical comparison."""
    loaded = [(f"{method.slug}_seed{record.seed}", record) for method, record in results]
    training = []
    for method in METHODS:
        records = [r for m, r in results if m == method]
        training.append({
            "label": method.label, "sigma": method.sigma, "seeds": [r.seed for r in records],
            "reached_common_return": [bool(r.final_fitness >= COMMON_RETURN) for r in records],
            "iterations": [r.iterations for r in records],
            "episodes": [int(r.evaluations[-1]) for r in records],
            **({"env_steps": [int(r.run["env_steps"][-1]) if r.iterations else 0 for r in records]}
               if method.slug == "trpo" else {}),
            "final_returns": [r.final_fitness for r in records],
        })
    robustness = []
    studied = robust.study_runs(loaded, STUDY_SIGMAS, perturbations=STUDY_PERTURBATIONS)
    for k, sigma in enumerate(STUDY_SIGMAS):
        entries = [per_sigma[k][0] for per_sigma in studied]
        rows = robust.methods(entries)
        robustness.append({"sigma": sigma, "methods": rows, "comparisons": robust.comparisons(rows)})
    return {"recipe": NAME, "title": TITLE, "landscape": LANDSCAPE, "common_return": COMMON_RETURN,
            "training": training, "robustness": robustness, "claims": claims(robustness),
            "deviations": list(DEVIATIONS)}


def claims(robustness: list[dict], level: float = 0.05) -> list[dict]:
    """Each of the paper's three claims at each studied sigma, "A is more robust than B": the
    difference of median scores A - B, its bootstrap interval and the two-sided Mann-Whitney U
    test (``sigmascope.recipes.claims``: held when the interval lies above 0 and p < ``level``),
    with the median scores, Welch's p and Cliff's delta (of A against B) beside them."""
    found = []
    for first, second in CLAIMS:
        for block in robustness:
            medians = {row["label"]: row["median_score"] for row in block["methods"]}
            scores = {row["label"]: row["scores"] for row in block["methods"]}
            pair = next((c for c in block["comparisons"] if {c["a"], c["b"]} == {first, second}), None)
            delta = None if pair is None or pair["cliffs_delta"] is None else \
                pair["cliffs_delta"] * (1 if pair["a"] == first else -1)
            found.append(claiming.compare(
                f"{first} more robust than {second}", scores.get(first, []), scores.get(second, []), (first, second),
                statistic="difference", unit="robustness score (median perturbed / unperturbed return)",
                level=level, sigma=block["sigma"], median_scores=medians,
                mann_whitney_p=pair["mann_whitney_p"] if pair else None, welch_p=pair["welch_p"] if pair else None,
                cliffs_delta=delta))
    return found


def scores(summary: dict, sigma: float) -> dict[str, list[float]]:
    """Per method label, the runs' robustness scores at ``sigma`` (for tests and notebooks)."""
    block = next(b for b in summary["robustness"] if b["sigma"] == sigma)
    return {row["label"]: row["scores"] for row in block["methods"]}

