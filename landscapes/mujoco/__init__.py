"""Landscapes over policy parameters, evaluated by episodes in the MuJoCo engine.

``policy`` holds the policies (flat parameter vectors, Salimans observation normalization),
``pendulum`` the swing-up task of Kurenkov & Maksudov (2021) with its JAX twin as surrogate,
``humanoid`` batched episodes of gymnasium's Humanoid-v5, return for return.
"""

from landscapes.mujoco import pendulum
from landscapes.mujoco.policy import ObservationNormalizer, Policy, PolicyError
from landscapes.registry import register

register(
    "pendulum-swingup",
    "MuJoCo pendulum swing-up (Kurenkov & Maksudov 2021), MLP 64-64, surrogate: the JAX twin's gradient",
    {"mujoco", "paper:kurenkov2021"},
)(lambda: pendulum.make("gradient"))
register(
    "pendulum-swingup-steps",
    "the same, surrogate: 10 Adam steps in the JAX twin (Kurenkov & Maksudov's Algorithm 2)",
    {"mujoco", "paper:kurenkov2021"},
)(lambda: pendulum.make("steps"))

__all__ = ["ObservationNormalizer", "Policy", "PolicyError", "pendulum"]
