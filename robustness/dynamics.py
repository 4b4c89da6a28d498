"""Robustness to the world: how much of a policy's return survives when the dynamics differ
from the ones it was trained in (the question of sim-to-real transfer; Kurenkov & Maksudov
2021 train a pendulum policy on a model and run it on another).

A dynamics study of one policy, for factors f with ranges [low_f, high_f]
(``landscapes.mujoco.dynamics.FACTORS``):

- the nominal return: the mean over E episodes in the nominal world (what the score divides
  by, as Lehman's divides by the fitness), and their median (what compares with the sweeps'
  and the randomized medians);
- a sweep per factor: f at K evenly spaced values of its range (the delay at each whole
  number of control steps in it, at most K), every other factor nominal, E episodes each.
  Every point uses the same E episode seeds (common random numbers: the reset noise of
  episode e is the same at every point, so a curve's wiggles are the factor's, not the
  seeds');
- domain randomization: D = K E episodes, each in a world with every given factor drawn
  uniformly from its range (the delay uniformly among its whole numbers), and its own seed.

The dynamics score is Lehman's score with the randomized returns as the perturbed fitness:
(median randomized - baseline) / (nominal - baseline), with the same baseline rules
(``robustness.scores``): baseline 0 by default (defined only for a positive nominal return),
or the run's start, or a number. Each sweep point gets the same ratio of its median.

The episodes of a study (and of all runs on one landscape) run as one batch, as a population
does; each draws everything random from its own seed, which the study's seed and its place in
the study decide, so a run's study alone equals its part of a batch of many runs, bit for
bit. Where an episode cannot depend on its seed (a deterministic task in a world without noise
or pushes) it is run once and its return stands for all E. A study is reproducible from
(landscape, theta, factors, K, E, seed).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from sigmascope.landscapes.base import Landscape
from sigmascope.landscapes.mujoco.dynamics import FACTORS, World, with_factor
from sigmascope.robustness.perturb import RobustnessError
from sigmascope.robustness.scores import QUANTILES, robustness_score

POINTS, EPISODES = 9, 10  # a sweep's values per factor, and episodes per value (defaults)
CHUNK_EPISODES = 1024  # episodes evaluated in one call of the task (memory: one MjData each)


MAX_DELAY = 1_000  # control steps: the longest delay a sweep may ask for (each step of it is a buffered action)


def parse_factors(text: str) -> dict[str, tuple[float, float]]:
    """``"mass=0.7:1.3,friction,push=0:50"`` -> ``{"mass": (0.7, 1.3), "friction": (0.5, 1.5),
    "push": (0.0, 50.0)}``: a bare name takes its default range. ``ValueError`` saying what is
    wrong."""
    factors: dict[str, tuple[float, float]] = {}
    for part in (p.strip() for p in text.split(",")):
        name, _, span = part.partition("=")
        if name not in FACTORS:
            raise ValueError(f"unknown dynamics factor {name!r} in {text!r}; the factors are {', '.join(FACTORS)}")
        if name in factors:
            raise ValueError(f"the factor {name!r} is given twice in {text!r}")
        if not span:
            factors[name] = tuple(float(v) for v in FACTORS[name].default_range)
            continue
        low, colon, high = span.partition(":")
        try:
            pair = (float(low), float(high)) if colon else (float(low), float(low))
        except ValueError:
            raise ValueError(f"{part!r}: expected {name}=LOW:HIGH, two numbers") from None
        if not all(math.isfinite(v) and v >= 0 for v in pair) or pair[0] > pair[1]:
            raise ValueError(f"{part!r}: LOW:HIGH must be finite, >= 0 and LOW <= HIGH")
        if FACTORS[name].unit == "scale" and pair[0] <= 0:
            # A body without mass, or a world without gravity's sign, is not a perturbation of this
            # one: MuJoCo goes unstable and every return is NaN.
            raise ValueError(f"{part!r}: {name} is a scale of the nominal world, so LOW must be > 0")
        if FACTORS[name].integer and pair[1] > MAX_DELAY:
            raise ValueError(f"{part!r}: at most {MAX_DELAY} {FACTORS[name].unit}")
        factors[name] = pair
    return factors


@dataclass(frozen=True)
class DynamicsStudy:
    landscape: str
    factors: dict[str, tuple[float, float]]  # factor -> (low, high)
    episodes: int  # E, per world of the nominal world and the sweeps
    seed: int
    nominal_returns: np.ndarray  # (E,)
    sweeps: dict[str, tuple[np.ndarray, np.ndarray]]  # factor -> (values (K,), returns (K, E))
    draws: np.ndarray  # (D, factors) the randomized worlds' values, in the order of ``factors``
    randomized: np.ndarray  # (D,) returns in the randomized worlds

    @property
    def nominal(self) -> float:
        return float(np.mean(self.nominal_returns))

    @property
    def nominal_median(self) -> float:
        return float(np.median(self.nominal_returns))


def sweep_values(name: str, low: float, high: float, points: int) -> np.ndarray:
    """The values a sweep takes: K evenly spaced, or each whole number for the delay (at most K)."""
    if FACTORS[name].integer:
        whole = np.arange(math.ceil(low), math.floor(high) + 1)
        if not len(whole):
            raise RobustnessError(f"the delay range {low:g}:{high:g} holds no whole number of control steps")
        return whole[np.unique(np.round(np.linspace(0, len(whole) - 1, min(points, len(whole)))).astype(int))]
    return np.linspace(low, high, points) if high > low else np.array([low])


def _draw_world(rng: np.random.Generator, factors: dict[str, tuple[float, float]]) -> tuple[World, list[float]]:
    values = []
    for name, (low, high) in factors.items():
        if FACTORS[name].integer:
            values.append(float(rng.integers(math.ceil(low), math.floor(high) + 1)))
        else:
            values.append(float(rng.uniform(low, high)))
    world = World()
    for name, value in zip(factors, values):
        world = with_factor(world, name, value)
    return world, values


@dataclass
class StudyPlan:
    """The worlds and seeds of one study, and where each part's returns go."""

    worlds: list[World]
    seeds: list[int]
    sweep_values: dict[str, np.ndarray]
    draws: np.ndarray

    @property
    def size(self) -> int:
        return len(self.worlds)


def study_plan(factors: dict[str, tuple[float, float]], points: int, episodes: int, seed: int) -> StudyPlan:
    """Nominal (E), then each sweep (K E, point by point), then the randomized draws (K E)."""
    rng = np.random.default_rng(seed)
    episode_seeds = [int(s) for s in rng.integers(0, 2**62, episodes)]
    worlds, seeds = [World()] * episodes, list(episode_seeds)
    values = {name: sweep_values(name, low, high, points) for name, (low, high) in factors.items()}
    for name, sweep in values.items():
        for value in sweep:
            worlds += [with_factor(World(), name, value)] * episodes
            seeds += episode_seeds
    draws = []
    for _ in range(points * episodes):
        world, drawn = _draw_world(rng, factors)
        worlds.append(world)
        seeds.append(int(rng.integers(0, 2**62)))
        draws.append(drawn)
    return StudyPlan(worlds, seeds, values, np.asarray(draws, dtype=float).reshape(-1, len(factors)))


def dynamics_studies(landscape: Landscape, thetas: Sequence, factors: dict[str, tuple[float, float]],
                     points: int = POINTS, episodes: int = EPISODES, seed: int = 0) -> list[DynamicsStudy]:
    """One dynamics study per policy of ``thetas`` (each (n,)) on ``landscape``, every episode of
    all of them in one batch (see the module)."""
    task = landscape.task
    if not hasattr(task, "world_returns"):
        raise RobustnessError(f"{landscape.name!r} has no world to perturb: dynamics perturbations need a MuJoCo "
                              f"task: pendulum-swingup*, humanoid, humanoid-200, or {gym_mujoco_tasks()}")
    if not factors:
        raise RobustnessError("give at least one dynamics factor")
    if points < 1 or episodes < 1:
        raise RobustnessError(f"points and episodes must be >= 1, got {points} and {episodes}")
    plan = study_plan(factors, points, episodes, seed)
    thetas = [np.asarray(theta, dtype=float) for theta in thetas]
    returns = _evaluate(landscape, thetas, plan)
    return [_study(landscape, plan, factors, episodes, seed, row) for row in returns]


def gym_mujoco_tasks() -> str:
    """gymnasium's MuJoCo environments as ``gym:`` specs, the newest version of each, read from
    its registry (no environment is made); a hint at them when gymnasium is not installed."""
    try:
        from gymnasium.envs.registration import registry
    except ImportError:
        return "a gym: MuJoCo environment (gym:Hopper-v5, ...; the gym and mujoco extras)"
    newest: dict[str, tuple[int, str]] = {}
    for env_id, spec in registry.items():
        if isinstance(spec.entry_point, str) and spec.entry_point.startswith("gymnasium.envs.mujoco"):
            version = spec.version if spec.version is not None else -1
            if version >= newest.get(spec.name, (-2, ""))[0]:
                newest[spec.name] = (version, env_id)
    return ", ".join(f"gym:{env_id}" for _, env_id in sorted(newest.values(), key=lambda v: v[1])) or \
        "a gym: MuJoCo environment"


def _evaluate(landscape: Landscape, thetas: list[np.ndarray], plan: StudyPlan) -> np.ndarray:
    """Returns (policies, plan.size): each distinct episode once (a world without randomness on
    a deterministic task is the same episode whatever its seed), in chunks."""
    keys, wanted = {}, []
    for i in range(len(thetas)):
        for world, seed in zip(plan.worlds, plan.seeds):
            key = (i, world, seed if world.is_random() or not landscape.deterministic else 0)
            wanted.append(keys.setdefault(key, len(keys)))
    distinct = list(keys)
    values = np.empty(len(distinct))
    for start in range(0, len(distinct), CHUNK_EPISODES):
        part = distinct[start:start + CHUNK_EPISODES]
        values[start:start + len(part)] = landscape.task.world_returns(
            np.stack([thetas[i] for i, _, _ in part]), [w for _, w, _ in part], np.array([s for _, _, s in part]))
    if not np.all(np.isfinite(values)):
        raise RobustnessError(f"{landscape.name!r} returned a non-finite return in a perturbed world")
    return values[np.asarray(wanted)].reshape(len(thetas), plan.size)


def _study(landscape, plan: StudyPlan, factors, episodes: int, seed: int, returns: np.ndarray) -> DynamicsStudy:
    nominal, at = returns[:episodes], episodes
    sweeps = {}
    for name, values in plan.sweep_values.items():
        sweeps[name] = (values, returns[at:at + len(values) * episodes].reshape(len(values), episodes))
        at += len(values) * episodes
    return DynamicsStudy(landscape.name, dict(factors), episodes, seed, nominal, sweeps, plan.draws, returns[at:])


def dynamics_score(study: DynamicsStudy, baseline: float | None = None) -> dict:
    """Every number ``sigmascope robustness --dynamics`` shows for one study: the score and its
    note, the nominal mean (``unperturbed``, the score's) and median, the randomized median and
    quantiles, and per sweep point the median,
    quartiles and relative score (None where the score is undefined)."""
    score, note = robustness_score(study.randomized, study.nominal, baseline)
    reference = 0.0 if baseline is None else float(baseline)
    span = study.nominal - reference

    def relative(value: float) -> float | None:
        return (value - reference) / span if score is not None else None

    sweeps = {}
    for name, (values, returns) in study.sweeps.items():
        medians = np.median(returns, axis=1)
        sweeps[name] = {"values": values.tolist(), "median": medians.tolist(),
                        "quartiles": np.quantile(returns, [0.25, 0.75], axis=1).T.tolist(),
                        "relative": [relative(m) for m in medians]}
    return {
        "score": score, "note": note, "baseline": reference,
        "unperturbed": study.nominal, "nominal_median": study.nominal_median,
        "median": float(np.median(study.randomized)),
        "quantiles": {f"{q:g}": float(np.quantile(study.randomized, q)) for q in QUANTILES},
        "factors": {name: list(span_) for name, span_ in study.factors.items()},
        "points": max(len(v) for v, _ in study.sweeps.values()), "episodes": study.episodes,
        "draws": len(study.randomized), "study_seed": study.seed, "sweeps": sweeps,
    }
