"""The built-in landscapes, declared without importing them: name, description, tags and the
factory that makes one (``module:function`` under ``sigmascope.landscapes``, with keyword
arguments). The registry lists and describes them from here, so ``sigmascope list`` needs
neither JAX nor MuJoCo; a landscape's module is imported the first time one is made.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass

LEHMAN = frozenset({"synthetic", "paper:lehman2018"})
KURENKOV_PENDULUM = frozenset({"mujoco", "paper:kurenkov2021"})


@dataclass(frozen=True)
class BuiltIn:
    name: str
    description: str
    tags: frozenset[str]
    factory: str  # "module:function", the module under sigmascope.landscapes
    arguments: tuple[tuple[str, object], ...] = ()  # the factory's keyword arguments

    def make(self):
        module, _, function = self.factory.partition(":")
        return getattr(importlib.import_module(f"sigmascope.landscapes.{module}"), function)(**dict(self.arguments))


BUILT_IN = {entry.name: entry for entry in (
    BuiltIn("donut", "Gaussian peak whose neighbourhood, peak included, is a zero-fitness hole", LEHMAN,
            "synthetic:make", (("name", "donut"),)),
    BuiltIn("narrowing-path", "fitness rises to the right along a path that narrows to nothing", LEHMAN,
            "synthetic:make", (("name", "narrowing-path"),)),
    BuiltIn("fleeting-peaks", "rising ramp with a row of small local optima; the tallest is last", LEHMAN,
            "synthetic:make", (("name", "fleeting-peaks"),)),
    BuiltIn("gradient-gap", "rising ramp cut by a flat zero-fitness gap with better ground beyond", LEHMAN,
            "synthetic:make", (("name", "gradient-gap"),)),
    BuiltIn("gradient-cliff", "rising ramp that drops to zero for good: nothing lies beyond the edge", LEHMAN,
            "synthetic:make", (("name", "gradient-cliff"),)),
    BuiltIn("least-squares", "Guided-ES demo: least squares, n = 1000, with a biased, noisy surrogate gradient",
            frozenset({"paper:maheswaranathan2019", "synthetic"}), "least_squares:make"),
    BuiltIn("massspring", "DiffTaichi's mass-spring robot walking right, naive contact (Kurenkov & Maksudov 2021, "
            "3.2); surrogate: the naive simulator's gradient", frozenset({"jax", "paper:kurenkov2021"}),
            "massspring:make", (("collision", "naive"),)),
    BuiltIn("massspring-toi", "the same robot with the time-of-impact contact fix; surrogate: that simulator's "
            "gradient", frozenset({"jax", "paper:kurenkov2021"}), "massspring:make", (("collision", "toi"),)),
    BuiltIn("pendulum-swingup", "MuJoCo pendulum swing-up (Kurenkov & Maksudov 2021), MLP 64-64, surrogate: the "
            "JAX twin's gradient", KURENKOV_PENDULUM, "mujoco.pendulum:make", (("surrogate", "gradient"),)),
    BuiltIn("pendulum-swingup-steps", "the same, surrogate: 10 steps of the run's own update rule in the JAX twin "
            "(Algorithm 2; Adam at 1e-3 outside a run)", KURENKOV_PENDULUM, "mujoco.pendulum:make",
            (("surrogate", "steps"),)),
    BuiltIn("pendulum-swingup-tanh", "pendulum swing-up, the policy's output squashed by tanh (the paper's "
            "--smooth); surrogate: the twin's gradient", KURENKOV_PENDULUM, "mujoco.pendulum:make",
            (("surrogate", "gradient"), ("squash", True))),
    BuiltIn("pendulum-swingup-steps-tanh", "pendulum swing-up with tanh output; surrogate: 10 steps of the run's "
            "own update rule in the JAX twin (Algorithm 2)", KURENKOV_PENDULUM, "mujoco.pendulum:make",
            (("surrogate", "steps"), ("squash", True))),
    BuiltIn("humanoid", "gymnasium's Humanoid-v5 (1000 steps), linear policy on normalized observations, "
            "fitness = return", frozenset({"mujoco", "paper:lehman2018", "paper:salimans2017"}),
            "mujoco.humanoid:make"),
    BuiltIn("humanoid-200", "Humanoid-v5 cut to 200 steps (3 s), linear policy: the scaled-down task of "
            "lehman2018-humanoid", frozenset({"mujoco", "paper:lehman2018"}), "mujoco.humanoid:make",
            (("episode_steps", 200), ("name", "humanoid-200"))),
)}
