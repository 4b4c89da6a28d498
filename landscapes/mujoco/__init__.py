"""Landscapes over policy parameters, evaluated by episodes in the MuJoCo engine.

``policy`` holds the policies (flat parameter vectors, Salimans observation normalization),
``pendulum`` the swing-up task of Kurenkov & Maksudov (2021) with its JAX twin as surrogate,
``humanoid`` batched episodes of gymnasium's Humanoid-v5, return for return, ``dynamics`` the
worlds they can be evaluated in (masses, friction, noise, delays, pushes). The registered
landscapes (``pendulum-swingup*``, ``humanoid``, ``humanoid-200``) are declared in
``landscapes.catalog``.
"""

from sigmascope.landscapes.mujoco import humanoid, pendulum
from sigmascope.landscapes.mujoco.policy import ObservationNormalizer, Policy, PolicyError

__all__ = ["ObservationNormalizer", "Policy", "PolicyError", "humanoid", "pendulum"]
