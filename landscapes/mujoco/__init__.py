"""Landscapes over policy parameters, evaluated by episodes in the MuJoCo engine.

``policy`` holds the policies (flat parameter vectors, Salimans observation normalization),
``pendulum`` the swing-up task of Kurenkov & Maksudov (2021) with its JAX twin as surrogate,
``humanoid`` batched episodes of gymnasium's Humanoid-v5, return for return.
"""

from sigmascope.landscapes.mujoco import humanoid, pendulum
from sigmascope.landscapes.mujoco.policy import ObservationNormalizer, Policy, PolicyError
from sigmascope.landscapes.registry import register

register(
    "pendulum-swingup",
    "MuJoCo pendulum swing-up (Kurenkov & Maksudov 2021), MLP 64-64, surrogate: the JAX twin's gradient",
    {"mujoco", "paper:kurenkov2021"},
)(lambda: pendulum.make("gradient"))
register(
    "pendulum-swingup-steps",
    "the same, surrogate: 10 Adam steps (lr 1e-3) in the JAX twin (Algorithm 2; runs pass their own rule)",
    {"mujoco", "paper:kurenkov2021"},
)(lambda: pendulum.make("steps"))
register(
    "pendulum-swingup-tanh",
    "pendulum swing-up, the policy's output squashed by tanh (the paper's --smooth); surrogate: the twin's gradient",
    {"mujoco", "paper:kurenkov2021"},
)(lambda: pendulum.make("gradient", squash=True))
register(
    "pendulum-swingup-steps-tanh",
    "pendulum swing-up with tanh output; surrogate: 10 Adam steps in the JAX twin (Algorithm 2)",
    {"mujoco", "paper:kurenkov2021"},
)(lambda: pendulum.make("steps", squash=True))

register(
    "humanoid",
    "gymnasium's Humanoid-v5 (1000 steps), linear policy on normalized observations, fitness = return",
    {"mujoco", "paper:lehman2018", "paper:salimans2017"},
)(lambda: humanoid.make())
register(
    "humanoid-200",
    "Humanoid-v5 cut to 200 steps (3 s), linear policy: the scaled-down task of lehman2018-humanoid",
    {"mujoco", "paper:lehman2018"},
)(lambda: humanoid.make(episode_steps=200, name="humanoid-200"))

__all__ = ["ObservationNormalizer", "Policy", "PolicyError", "humanoid", "pendulum"]
