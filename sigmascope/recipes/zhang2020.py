"""Recipe: Zhang, Tran & Zhang (2020), "Accelerating Reinforcement Learning with a
Directional-Gaussian-Smoothing Evolution Strategy", Figure 1: DGS-ES against ES and ASEBO on
three of gym's classic-control tasks, average return of the policy against iterations.

Tasks (``jax:`` landscapes: every seed of a method on a task is one compiled call):

- CartPole-v0, episodes of at most 200 steps, discrete actions (the argmax of two outputs);
  solved at the maximum return, 200.
- Pendulum-v1, 200 steps (gymnasium keeps only v1: v0's reward, torque limit and time step, with
  details of the step revised).
- MountainCarContinuous-v0, 999 steps; the success return is 90. Twice: with the observations
  as gym gives them (the paper's "original environment settings"), and with them scaled from
  the observation space's bounds onto [-1, 1] (``scale_observations``). The paper does not say
  how observations reach its network; raw, the velocity (|v| <= 0.07) is all but invisible to
  a tanh unit with weights of order 1, and the task cannot be solved without it (a force that
  depends on the position alone does no net work over a swing).

The policy is the paper's: one hidden layer of 16 tanh units; continuous actions clipped to
the action space. Each seed starts from its own PyTorch-style initialization
(``Policy.initial_uniform``: the paper's networks were PyTorch's), the same starts for every
method. Fitness is one episode's return from a random reset; the per-iteration curves
are those single episodes of the mean policy (the paper's "average return"), and every final
policy is evaluated again on ``FINAL_EPISODES`` episodes.

Methods, each with its own published settings, never tuned here:

- DGS-ES, the paper's: M = 7 Gauss-Hermite points, r = 1, beta = 0.2, alpha = 2, gamma = 0.01,
  Adam at 0.1; M d episodes per iteration (d the policy's parameter count).
- ES as the paper ran it, estool's OpenES with the settings of estool's ``train.py``: 32
  candidates (8 workers x 4 trials) in antithetic pairs, centred ranks, sigma 0.1, Adam at 0.01,
  weight decay 0.005.
- ASEBO as its authors' code defaults (``asebo/train.py``): 100 antithetic pairs, sigma 0.1,
  Adam at 0.05 on the gradient rescaled to length d, 70 isotropic warm-up iterations, the
  subspace explaining 99.5 % of the decayed (0.99) gradient history, z-scored fitness.

Where sigmascope differs from those codes (``DEVIATIONS``, also in ``summary.json``): estool
anneals sigma (x 0.999 per iteration, to at least 0.02) and adds its weight decay to the ranked
rewards; ASEBO's authors sense a varying number of directions of unit length, and keep every
past gradient. The robustness report of the final policies is written at ES's sigma.

Seeds: 6 by default, one more than the paper's 5, because 6 is the fewest at which every claim
can be decided (``claims``; benchmarks/RESULTS.md, "zhang2020 and zhang2020-mujoco at the seeds
that decide"). A claim that a method's median run reaches a threshold is tested by the sign test
of more than half the runs getting there: two-sided, its smallest p is 2 / 2^n, 1/16 at 5 runs
(never below 0.05, so "every run reaches 200" stays undecided however the runs go) and 1/32 at
6. The comparisons (Gehan's and Mann-Whitney's tests) can be decided from 4 seeds a method on.
The seeds of a method on a task are one compiled call, so a sixth costs about a fifth more.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import jax
import numpy as np

from sigmascope import landscapes
from sigmascope.optimizers import ASEBO, DGSES, OpenES, Optimizer, run_fused
from sigmascope.recipes import claims as claiming
from sigmascope.recipes.curves import Progress
from sigmascope.viewer import static

NAME = "zhang2020"
TITLE = "Zhang et al. 2020, Figure 1: DGS-ES vs ES vs ASEBO on classic control"
ITERATIONS = 500  # per run, every task and method: the paper's MountainCar claim is "within 500"
DEFAULT_SEEDS = tuple(range(6))  # the fewest that decide every claim (module docstring)
HIDDEN = 16
FINAL_EPISODES = 20  # episodes of each final policy behind the summary's final returns
REPORT = {"sigma": 0.1, "perturbations": 100}  # ES's sigma; perturbation scores of the final policies
DEVIATIONS = (
    "ES: sigma fixed at 0.1 (estool anneals it by 0.999 per iteration down to 0.02); weight decay 0.005 as "
    "Salimans et al.'s L2 coefficient (estool subtracts 0.005 mean(theta^2) from the ranked rewards)",
    "ASEBO: always 100 antithetic pairs (the authors' code senses as many directions as the subspace has, "
    "at least 10, after the warm-up), directions of length sigma sqrt(d) (theirs: unit length), the PCA "
    "over the last 70 gradients (theirs: all of them, decayed)",
    "Pendulum-v1 for the paper's Pendulum-v0 (gymnasium keeps only v1: the same reward, torque limit and time "
    "step, details of the step revised)",
    "the policy's initialization is PyTorch's nn.Linear default (the paper does not give one)",
)


@dataclass(frozen=True)
class Task:
    label: str
    slug: str  # its folder under --out
    env_id: str
    threshold: float | None  # the success return (None: the final medians are reported instead)
    scale_observations: bool = False

    def landscape_args(self) -> dict:
        args = {"hidden": [HIDDEN], "squash": False}
        if self.scale_observations:
            # Its own name, so that the report and the records keep the two MountainCar runs apart.
            args.update(scale_observations=True, name=f"jax:{self.env_id}/scaled-observations")
        return args

    def landscape(self):
        return landscapes.get(f"jax:{self.env_id}", self.landscape_args())


TASKS = (
    Task("CartPole-v0", "cartpole", "CartPole-v0", 200.0),
    Task("Pendulum-v1", "pendulum", "Pendulum-v1", None),
    Task("MountainCarContinuous-v0", "mountaincar", "MountainCarContinuous-v0", 90.0),
    Task("MountainCarContinuous-v0, scaled observations", "mountaincar-scaled", "MountainCarContinuous-v0", 90.0,
         scale_observations=True),
)


@dataclass(frozen=True)
class Method:
    label: str
    slug: str

    def optimizer(self) -> Optimizer:
        if self.slug == "dgs-es":
            return DGSES(order=7, radius=1.0, beta=0.2, alpha=2.0, gamma=0.01, learning_rate=0.1, update="adam")
        if self.slug == "es":
            return OpenES(sigma=0.1, population_size=32, shaping="centered_ranks", learning_rate=0.01,
                          update="adam", weight_decay=0.005)
        return ASEBO(sigma=0.1, population_size=200, shaping="z_score", learning_rate=0.05, update="adam",
                     normalize=True, warmup=70, history=70, explained_variance=0.995, gradient_decay=0.99)


METHODS = (Method("DGS-ES", "dgs-es"), Method("ES", "es"), Method("ASEBO", "asebo"))


@dataclass(frozen=True)
class Configuration:
    task: Task
    method: Method

    @property
    def label(self) -> str:
        return f"{self.method.label} on {self.task.label}"


def configurations() -> list[Configuration]:
    return [Configuration(task, method) for task in TASKS for method in METHODS]


def work_units(seeds: Sequence[int]) -> int:
    return len(configurations()) * len(seeds) + 1


def run_all(seeds: Sequence[int] = DEFAULT_SEEDS, iterations: int = ITERATIONS, progress: Progress | None = None):
    """Every method on every task, all seeds of one (task, method) in one compiled call; each
    record's ``run`` also holds its final policy's mean return over ``FINAL_EPISODES`` episodes."""
    results = []
    for config in configurations():
        landscape = config.task.landscape()
        if progress:
            progress(f"{config.label}: {len(seeds)} runs, one compiled call", 0)
        starts = [landscape.task.policy.initial_uniform(seed=int(seed)) for seed in seeds]
        records = run_fused(config.method.optimizer(), landscape, iterations, seeds=[int(s) for s in seeds],
                            starts=starts)
        finals = final_returns(landscape, [record.final_mean for record in records])
        for record, final in zip(records, finals):
            record.run.update({"recipe": NAME, "label": config.method.label, "slug": config.method.slug,
                               "task": config.task.slug, "final_return": float(final),
                               "final_return_episodes": FINAL_EPISODES})
            results.append((config, record))
        if progress:
            progress("", len(seeds))
    return results


def final_returns(landscape, policies, episodes: int = FINAL_EPISODES, seed: int = 12345) -> np.ndarray:
    """The mean return of each policy (n,) over ``episodes`` episodes from fresh resets, the
    same resets for every policy (one evaluation key; episode j of a batch of ``episodes``
    copies starts from the j-th reset the key gives)."""
    key = jax.random.key(seed)
    return np.array([np.mean(np.asarray(landscape.fitness(np.repeat(np.asarray(theta)[None], episodes, 0), key)))
                     for theta in policies])


def curve(record) -> np.ndarray:
    """The return of the mean policy at iterations 0 .. T (the last: the final mean's)."""
    return np.append(record.fitness, record.final_fitness)


def write(results, out: Path, progress: Progress | None = None) -> dict[str, list[Path]]:
    """Records under ``out/<task>/<method>_seed<k>`` and one figure per task (``figures``)."""
    written: dict[str, list[Path]] = {"records": [], "pictures": []}
    if progress:
        progress(f"writing {len(results)} run records and {len(TASKS)} figures", 0)
    for config, record in results:
        written["records"].append(record.save(out / config.task.slug / f"{config.method.slug}_seed{record.seed}"))
    written["pictures"] = figures(results, out, "fig1", TITLE)
    if progress:
        progress("", 1)
    return written


def figures(results, out: Path, prefix: str, title: str) -> list[Path]:
    """Per task of ``results`` ((configuration, record) pairs), ``out/<prefix>-<task>.png``: per
    method the median over seeds of the return against iterations, the band from the minimum
    to the maximum (the paper's figures), and the task's threshold."""
    pictures = []
    for task in dict.fromkeys(config.task for config, _ in results):
        series = []
        for method in dict.fromkeys(config.method for config, _ in results):
            curves = np.array([curve(r) for c, r in results if c.task == task and c.method == method])
            series.append((method.label, np.arange(curves.shape[1]), curves))
        pictures.append(static.bands_png(
            series, out / f"{prefix}-{task.slug}.png", xlabel="iteration", ylabel="return of the mean policy",
            threshold=task.threshold, title=f"{task.label}: {title}", band=(0.0, 1.0)))
    return pictures


def first_reaching(values: np.ndarray, threshold: float) -> int | None:
    """The first iteration whose value is at least ``threshold``; None if none is."""
    hits = np.nonzero(values >= threshold)[0]
    return int(hits[0]) if hits.size else None


def _or_budget(iteration: int | None, budget: int) -> int:
    return budget if iteration is None else iteration  # a run that never reaches it counts as the budget


def task_summary(task, runs, budget: int) -> dict:
    """One task's block of ``summary.json`` from its (method, record) pairs: per method, the
    iterations to the threshold (of the median curve and of each seed; the budget if never),
    final returns and episodes per iteration."""
    rows = []
    for method in dict.fromkeys(method for method, _ in runs):
        records = [r for m, r in runs if m == method]
        curves = np.array([curve(r) for r in records])
        median = np.median(curves, axis=0)
        finals = [r.run["final_return"] for r in records]
        row = {
            "label": method.label, "seeds": [r.seed for r in records],
            **_spending(records[0]),
            "final_median_return": float(median[-1]), "final_returns": finals,
            "final_return_median": float(np.median(finals)),
            "median_return_at": {str(t): float(median[t]) for t in sorted({0, budget // 4, budget // 2, budget})},
        }
        if task.threshold is not None:
            reached = first_reaching(median, task.threshold)
            row["median_reached_threshold"] = reached is not None
            row["iterations_to_threshold_of_median"] = _or_budget(reached, budget)
            row["iterations_to_threshold"] = [_or_budget(first_reaching(c, task.threshold), budget) for c in curves]
            row["reached_threshold"] = [first_reaching(c, task.threshold) is not None for c in curves]
        rows.append(row)
    return {"task": task.label, "slug": task.slug, "threshold": task.threshold, "methods": rows}


def _spending(record) -> dict:
    """What one iteration costs: an ES iteration's episodes (its candidates), a policy-gradient
    update's environment steps (its episodes end where they may)."""
    if record.run.get("runner") == "policy-gradient":
        return {"env_steps_per_iteration": int(record.run["env_steps"][0])}
    steps = int(record.evaluations[1] - record.evaluations[0]) if record.iterations > 1 else None
    return {"episodes_per_iteration": steps}


def summarize(results) -> dict:
    """Per task, ``task_summary``; then the paper's claims, each with its interval, p-value and
    verdict (``claims``)."""
    budget = results[0][1].iterations
    tasks = []
    for task in TASKS:
        block = task_summary(task, [(c.method, r) for c, r in results if c.task == task], budget)
        tasks.append({**block, "landscape": task.landscape_args()})
    return {"recipe": NAME, "title": TITLE, "iterations": budget, "hidden_units": HIDDEN,
            "final_return_episodes": FINAL_EPISODES, "tasks": tasks, "claims": claims(tasks, budget),
            "deviations": list(DEVIATIONS),
            "figure_2": "reproduce zhang2020-mujoco (the MuJoCo tasks, scaled down; needs the mujoco extra)"}


def claims(tasks: list[dict], budget: int) -> list[dict]:
    """The paper's qualitative results of Figure 1 as claims with their uncertainty
    (``sigmascope.recipes.claims``): on both MountainCars, DGS-ES's median run reaches 90 within
    500 iterations, and in fewer than ES's and ASEBO's (the ratio of Kaplan-Meier medians of
    iterations to 90, the other's over DGS-ES's, Gehan's test: a run that never got there is
    censored at the budget); on CartPole each method's median run reaches 200 within the budget;
    on Pendulum DGS-ES's final return is above ES's (difference of medians, final policies'
    mean returns over ``FINAL_EPISODES`` episodes each)."""
    by_slug = {task["slug"]: {row["label"]: row for row in task["methods"]} for task in tasks}
    found = []
    for slug in ("mountaincar", "mountaincar-scaled"):
        rows = by_slug[slug]
        found.append(reaching(f"{slug}: DGS-ES's median run reaches 90 within {min(ITERATIONS, budget)} iterations",
                              rows["DGS-ES"], min(ITERATIONS, budget)))
        for label in ("ES", "ASEBO"):
            found.append(faster(f"{slug}: DGS-ES reaches 90 in fewer iterations than {label}", rows[label],
                                rows["DGS-ES"]))
    for label, row in by_slug["cartpole"].items():
        found.append(reaching(f"cartpole: {label}'s median run reaches the maximum, 200, within {budget} iterations",
                              row, budget))
    pendulum = by_slug["pendulum"]
    found.append(claiming.compare(
        "pendulum: DGS-ES's final return is above ES's", pendulum["DGS-ES"]["final_returns"],
        pendulum["ES"]["final_returns"], ("DGS-ES", "ES"), statistic="difference",
        unit=f"return (mean of {FINAL_EPISODES} episodes per final policy)"))
    return found


def reaching(claim: str, row: dict, within: int) -> dict:
    """``claims.reaches`` of one method's row: its runs' iterations to the threshold."""
    return claiming.reaches(claim, row["iterations_to_threshold"], [not r for r in row["reached_threshold"]], within,
                            row["label"], unit="iterations")


def faster(claim: str, slower: dict, quicker: dict) -> dict:
    """``claims.compare`` of iterations to the threshold, ``slower``'s over ``quicker``'s."""
    return claiming.compare(claim, slower["iterations_to_threshold"], quicker["iterations_to_threshold"],
                            (slower["label"], quicker["label"]),
                            censored=([not r for r in slower["reached_threshold"]],
                                      [not r for r in quicker["reached_threshold"]]), unit="iterations")
