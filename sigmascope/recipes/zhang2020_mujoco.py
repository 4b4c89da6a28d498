"""Recipe: Zhang, Tran & Zhang (2020), Figure 2, scaled down to two cores: DGS-ES against ES and
ASEBO on MuJoCo locomotion and control, return of the mean policy against iterations.

The paper's tasks are PyBullet's (HopperBulletEnv-v0, InvertedPendulumBulletEnv-v0 and
ReacherBulletEnv-v0: 1000, 1000 and 150 steps); here they are gymnasium's MuJoCo
InvertedPendulum-v5 (1000 steps), Reacher-v5 (50 steps) and, with ``--full``, Hopper-v5 (1000
steps), ``gym:`` landscapes with their own observations and rewards, continuous actions clipped
to the action space; TRPO and PPO train on the same tasks with the landscape's observation
normalization (``normalize_observations``), as baselines' MuJoCo runs normalize observations,
and normalize their returns themselves (``optimizers.policy_gradient.normalization``). Methods
and settings are ``zhang2020``'s (DGS-ES as the paper, ES as estool's ``train.py``, ASEBO as its
authors' code).

What is scaled by default (``SCALED``, also in ``summary.json``), so that the run takes minutes
on 2 cores: ``ITERATIONS`` iterations (the paper plots InvertedPendulum reaching 1000 at about
30) and no Hopper. The policy (16 tanh hidden units) and every method's settings are
the paper's: DGS-ES evaluates M d = 7 x 97 = 679 InvertedPendulum episodes per iteration (up to
1000 steps each) and 7 x 210 = 1470 Reacher episodes. A linear policy would have made the run
about 20 times cheaper, but it changes the comparison: with 5 and 22 parameters a radius-1
perturbation of one weight saturates the action, and DGS-ES then made no progress on Reacher
in 40 iterations (median return -100 throughout, measured), where with the hidden layer it
reaches -10 in two.

Seeds: 6 by default and with ``--full``, the paper's 5 and one more; it was 3, at which no
claim could be held (``claims``; benchmarks/RESULTS.md, "zhang2020 and zhang2020-mujoco at the
seeds that decide"). Every claim compares two methods' runs, by Gehan's exact permutation test
or Mann-Whitney's, whose smallest two-sided p is 2 / C(2n, n): 0.1 at 3 seeds a side, 0.029 at
4, 0.0079 at 5. On InvertedPendulum a run that does not balance within the budget is censored,
and DGS-ES did not in 15 iterations at one seed of the first 5 (seed 1). At 5 seeds one such run
leaves every InvertedPendulum claim undecided, however the other method's runs go: Gehan's p is
then 0.048, but 3 or more of 5 resampled DGS-ES runs are censored in 5.8 % of the bootstrap's
resamples, so the interval of the ratio reaches 1. At 6 seeds one such run gives p = 0.015 and
an interval above 1 (4 of 6 censored: 0.9 % of resamples). The sixth seed costs a fifth more.

``--full`` runs Hopper-v5 too and ``FULL_ITERATIONS`` iterations: DGS-ES then needs
7 x 243 = 1701 Hopper episodes of up to 1000 steps per iteration, a job for ``--backend ray``
on a cluster. Of the paper's reinforcement-learning baselines, TRPO and PPO run
(``optimizers.policy_gradient``, OpenAI baselines' MuJoCo settings, one iteration one policy
update, always in this process); DDPG and TD3 do not.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from sigmascope import landscapes
from sigmascope.optimizers import run
from sigmascope.recipes import claims as claiming
from sigmascope.recipes import zhang2020
from sigmascope.recipes.curves import Progress
from sigmascope.recipes.zhang2020 import final_returns

NAME = "zhang2020-mujoco"
TITLE = "Zhang et al. 2020, Figure 2, scaled: DGS-ES vs ES vs ASEBO on MuJoCo tasks"
ITERATIONS = 15
DEFAULT_SEEDS = tuple(range(6))  # the fewest that decide the claims with one run censored (module docstring)
FULL_ITERATIONS = 400  # the paper's Hopper: DGS-ES highest of all within 400 iterations
FULL_SEEDS = DEFAULT_SEEDS
FINAL_EPISODES = 10
REPORT = {"sigma": 0.1, "perturbations": 50}
SCALED = (
    f"{ITERATIONS} iterations, Hopper-v5 only with --full",
)
DIFFERENT = "gymnasium's MuJoCo tasks (v5) instead of PyBullet's; Reacher's episodes are 50 steps (PyBullet's: 150)"
NOT_RUN = ("DDPG and TD3, two of the paper's reinforcement-learning baselines (off-policy: no trainer here); "
           "TRPO and PPO run, each iteration one policy update of baselines' MuJoCo batch (1024 and 2048 steps)")


@dataclass(frozen=True)
class Task:
    label: str
    slug: str
    env_id: str
    threshold: float | None  # the maximum return, or None (final medians reported)

    def landscape(self, normalize_observations: bool = False):
        """The paper's policy: 16 tanh hidden units, continuous actions clipped; with
        ``normalize_observations``, its inputs normalized by running statistics (the policy
        gradients' landscape: baselines' MuJoCo runs normalize observations, and the
        statistics the policy trains with must be the ones its record is scored with)."""
        args = {"hidden": [zhang2020.HIDDEN], "squash": False}
        return landscapes.get(f"gym:{self.env_id}", {**args, "normalize_observations": True}
                              if normalize_observations else args)


TASKS = (Task("InvertedPendulum-v5", "invertedpendulum", "InvertedPendulum-v5", 1000.0),
         Task("Reacher-v5", "reacher", "Reacher-v5", None))
HOPPER = Task("Hopper-v5", "hopper", "Hopper-v5", None)


@dataclass(frozen=True)
class PolicyGradient:
    """A reinforcement-learning baseline of the paper's Figure 2, trained by
    ``optimizers.policy_gradient`` with OpenAI baselines' MuJoCo settings (the paper ran
    baselines' own code, whose ``run.py`` normalizes observations and returns on MuJoCo: here
    observations by the landscape, returns by the method); one of its iterations is one policy
    update (1024 transitions for TRPO, 2048 for PPO)."""

    label: str
    slug: str

    def train(self, landscape, iterations: int, seed: int, start):
        from sigmascope.optimizers.policy_gradient.train import train

        return train(self.slug, landscape, iterations, seed=seed, start=start)


RL_BASELINES = (PolicyGradient("TRPO", "trpo"), PolicyGradient("PPO", "ppo"))


@dataclass(frozen=True)
class Configuration:
    task: Task
    method: zhang2020.Method | PolicyGradient

    @property
    def label(self) -> str:
        return f"{self.method.label} on {self.task.label}"


def configurations(full: bool = False) -> list[Configuration]:
    tasks = (*TASKS, HOPPER) if full else TASKS
    return [Configuration(task, method) for task in tasks for method in (*zhang2020.METHODS, *RL_BASELINES)]


def work_units(seeds: Sequence[int], full: bool = False) -> int:
    return len(configurations(full)) * len(seeds) + 1


def run_all(seeds: Sequence[int] = DEFAULT_SEEDS, iterations: int | None = None, progress: Progress | None = None,
            backend=None, full: bool = False):
    """Every method on every task and seed: the evolution strategies ask/tell (``backend``
    evaluates their episodes: this process by default, or Ray actors), TRPO and PPO in this
    process; each record's ``run`` holds its final policy's mean return over ``FINAL_EPISODES``
    episodes."""
    iterations = iterations or (FULL_ITERATIONS if full else ITERATIONS)
    results = []
    for config in configurations(full):
        for seed in seeds:
            if progress:
                progress(f"{config.label}, seed {seed}", 0)
            trains = isinstance(config.method, PolicyGradient)
            landscape = config.task.landscape(normalize_observations=trains)
            start = landscape.task.policy.initial_uniform(seed=int(seed))
            if trains:
                record = config.method.train(landscape, iterations, int(seed), start)
                # Scored with the statistics it ended with, frozen: final episodes must not teach them.
                landscape = landscape.frozen(landscape.state())
            else:
                record = run(config.method.optimizer(), landscape, iterations, seed=int(seed), start=start,
                             backend=backend)
            final = final_returns(landscape, [record.final_mean], episodes=FINAL_EPISODES)[0]
            record.run.update({"recipe": NAME, "label": config.method.label, "slug": config.method.slug,
                               "task": config.task.slug, "final_return": float(final),
                               "final_return_episodes": FINAL_EPISODES, "full": full})
            results.append((config, record))
            if progress:
                progress("", 1)
    return results


def write(results, out: Path, progress: Progress | None = None) -> dict[str, list[Path]]:
    """Records under ``out/<task>/<method>_seed<k>``; one figure per task, median and min-max band."""
    written: dict[str, list[Path]] = {"records": [], "pictures": []}
    if progress:
        progress(f"writing {len(results)} run records", 0)
    for config, record in results:
        written["records"].append(record.save(out / config.task.slug / f"{config.method.slug}_seed{record.seed}"))
    written["pictures"] = zhang2020.figures(results, out, "fig2", TITLE)
    if progress:
        progress("", 1)
    return written


def summarize(results) -> dict:
    budget = results[0][1].iterations
    full = bool(results[0][1].run["full"])
    tasks = [zhang2020.task_summary(task, [(c.method, r) for c, r in results if c.task == task], budget)
             for task in dict.fromkeys(config.task for config, _ in results)]
    return {"recipe": NAME, "title": TITLE, "iterations": budget, "full": full,
            "final_return_episodes": FINAL_EPISODES, "tasks": tasks, "claims": claims(tasks),
            "scaled": [] if full else list(SCALED), "tasks_differ": DIFFERENT,
            "deviations": list(zhang2020.DEVIATIONS[:2]),
            "not_run": NOT_RUN}


def claims(tasks: list[dict]) -> list[dict]:
    """Figure 2's qualitative results as claims with their uncertainty (``sigmascope.recipes.claims``):
    InvertedPendulum, DGS-ES reaches the maximum, 1000, in fewer iterations than each other method
    (the ratio of Kaplan-Meier medians of iterations to 1000, Gehan's test: a run that never got
    there censored at the budget); Reacher, DGS-ES's final return above ES's; Hopper (``--full``),
    DGS-ES's above each other method's (differences of median final returns, Mann-Whitney U)."""
    by_slug = {task["slug"]: {row["label"]: row for row in task["methods"]} for task in tasks}
    rows = by_slug["invertedpendulum"]
    found = [zhang2020.faster(f"invertedpendulum: DGS-ES reaches the maximum, 1000, in fewer iterations than {label}",
                              rows[label], rows["DGS-ES"]) for label in rows if label != "DGS-ES"]
    found.append(_above("reacher", by_slug["reacher"], "ES"))
    if "hopper" in by_slug:
        found += [_above("hopper", by_slug["hopper"], label) for label in by_slug["hopper"] if label != "DGS-ES"]
    return found


def _above(slug: str, rows: dict, other: str) -> dict:
    """DGS-ES's final return above ``other``'s on task ``slug``: the difference of medians."""
    return claiming.compare(f"{slug}: DGS-ES's final return is above {other}'s", rows["DGS-ES"]["final_returns"],
                            rows[other]["final_returns"], ("DGS-ES", other), statistic="difference",
                            unit=f"return (mean of {FINAL_EPISODES} episodes per final policy)")
