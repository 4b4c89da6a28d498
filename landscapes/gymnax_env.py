"""gymnax's environments as landscapes: ``gymnax:ENV_ID``, the same policy, arguments, fitness and
seeding as ``jax:ENV_ID`` (``jax_control``), on the dynamics of the real gymnax (Lange 2022,
*gymnax: A JAX-based Reinforcement Learning Environment Library*), a pure JAX function, so that
the fused driver compiles every seed and configuration of an experiment into one call.

- Environments: gymnax's ports of gymnasium's classic control, ``ENVIRONMENTS`` (CartPole-v1,
  Acrobot-v1 and MountainCar-v0 with Discrete actions; Pendulum-v1 and MountainCarContinuous-v0
  with Box actions), with gymnax's default parameters. Their steps draw nothing (Acrobot's torque
  noise is 0 by default); gymnax's other environments (MinAtar's images, bsuite's and misc's
  random steps) are refused, since a policy of ``jax_control`` sees a vector and its episodes key
  only their resets.
- Episodes: ``jax_control.ControlEpisodes`` (its policy, action map, done mask and vmapped,
  jit-compiled rollouts), stepping gymnax's ``step_env``, not ``step``: ``step`` resets a
  finished episode in place and truncates at gymnax's ``max_steps_in_episode``, where the
  rollout's own mask and ``episode_steps`` do both. Initial states: gymnax's ``reset_env``, from
  the key ``jax:`` would reset from (``split(key, P * episodes)[i * episodes + j]``), so a
  point's episodes depend on its key alone, never on what shares its batch.
- States: gymnasium's ``env.unwrapped.state`` layout (``FIELDS``; gymnax's ``time`` and
  Pendulum's ``last_u`` are not dynamics and start at 0), so that ``jax_control.episode`` and the
  tests start ``jax:X``, ``gymnax:X`` and gymnasium's X from one state.
- Observations: as gymnax gives them (not rounded to float32 as gymnasium's are). Their bounds
  for ``scale_observations`` are gymnax's observation space's, where +-float32 max (CartPole's
  velocities) means unbounded, as gymnasium's inf does.
- Where gymnax's dynamics differ from gymnasium's: docs/extending.md (gymnax's classic control), checked step for step
  in tests/test_gymnax.py.

Needs the gymnax extra (``pip install 'sigmascope[gymnax]'``), which is never in the core.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from sigmascope.landscapes.base import Landscape, LandscapeError
from sigmascope.landscapes.classic_control import Box, Discrete
from sigmascope.landscapes.jax_control import Source, landscape_of

__all__ = ["ENVIRONMENTS", "FIELDS", "GymnaxEnvironment", "make"]

# gymnax's state fields in gymnasium's state order, per environment this kind accepts.
FIELDS = {
    "CartPole-v1": ("x", "x_dot", "theta", "theta_dot"),
    "Pendulum-v1": ("theta", "theta_dot"),
    "Acrobot-v1": ("joint_angle1", "joint_angle2", "velocity_1", "velocity_2"),
    "MountainCar-v0": ("position", "velocity"),
    "MountainCarContinuous-v0": ("position", "velocity"),
}
ENVIRONMENTS = tuple(FIELDS)
UNBOUNDED = float(np.finfo(np.float32).max)  # gymnax's bound for "no bound" (gymnasium writes inf)


def _bounds(values, shape) -> tuple[float, ...]:
    values = np.broadcast_to(np.asarray(values, dtype=float), shape).ravel()
    return tuple(float(np.sign(v) * np.inf) if abs(v) >= UNBOUNDED else float(v) for v in values)


class GymnaxEnvironment:
    """A gymnax environment with ``classic_control``'s protocol, for ``ControlEpisodes``:
    ``reset(key, dtype)``, ``observe(state)`` and ``step(state, action, first) -> (state, reward,
    terminated)`` on gymnasium's state vector; ``action_space``, ``observation_size``, bounds and
    ``max_episode_steps`` (gymnax's ``max_steps_in_episode``) from gymnax's spaces and params."""

    def __init__(self, env_id: str):
        from sigmascope.util.extras import require

        require("gymnax")
        import gymnax
        from gymnax.environments import spaces

        self.env_id, self.fields = env_id, FIELDS[env_id]
        self.env, self.params = gymnax.make(env_id)
        self.version = gymnax_version()
        self.max_episode_steps = int(self.params.max_steps_in_episode)
        action = self.env.action_space(self.params)
        if isinstance(action, spaces.Discrete):
            self.action_space = Discrete(int(action.n))
        else:
            self.action_space = Box(_bounds(action.low, action.shape), _bounds(action.high, action.shape))
        observation = self.env.observation_space(self.params)
        self.observation_size = int(np.prod(observation.shape))
        self.observation_low = _bounds(observation.low, observation.shape)
        self.observation_high = _bounds(observation.high, observation.shape)

    def _state(self, vector):
        """gymnax's state of ``vector`` (gymnasium's layout): the other fields (time) zero."""
        shapes = jax.eval_shape(self.env.reset_env, jax.random.key(0), self.params)[1]
        zeros = jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), shapes)
        return zeros.replace(**{field: vector[i] for i, field in enumerate(self.fields)})

    def _vector(self, state, dtype):
        return jnp.stack([jnp.asarray(getattr(state, field), dtype).reshape(()) for field in self.fields])

    def reset(self, key, dtype):
        return self._vector(self.env.reset_env(key, self.params)[1], dtype)

    def observe(self, state):
        observation = self.env.get_obs(self._state(state), self.params)
        return jnp.asarray(observation, state.dtype).reshape(self.observation_size)

    def step(self, state, action, first):
        # The key is never drawn from in these environments' steps (module docstring).
        _, moved, reward, terminated, _ = self.env.step_env(jax.random.key(0), self._state(state), action,
                                                            self.params)
        return self._vector(moved, state.dtype), jnp.asarray(reward, state.dtype).reshape(()), \
            jnp.asarray(terminated, bool).reshape(())


def gymnax_version() -> str:
    from importlib import metadata

    return metadata.version("gymnax")


@functools.cache
def environment(env_id: str) -> GymnaxEnvironment:
    """One ``GymnaxEnvironment`` per id, so that landscapes of it share compiled functions."""
    return GymnaxEnvironment(env_id)


def make(env_id: str, hidden=(), episode_steps: int | None = None, episodes: int = 1, squash: bool = True,
         name: str | None = None, scale_observations: bool = False) -> Landscape:
    """gymnax's ``env_id`` as a landscape over a policy's parameters (``pure_jax``: fusable),
    fitness = mean undiscounted return over ``episodes`` episodes of at most ``episode_steps``
    steps (default: gymnax's ``max_steps_in_episode``); maximized. The arguments are
    ``jax_control.make``'s; ``name`` defaults to ``gymnax:<env_id>``."""
    if env_id not in FIELDS:
        raise LandscapeError(f"unknown gymnax environment {env_id!r} for a landscape; valid: {', '.join(FIELDS)}")
    env = environment(env_id)
    source = Source(kind="gymnax", title=f"gymnax {env_id}", tags=frozenset({"gymnax", "jax-control"}),
                    dynamics=f"gymnax {env.version} {env_id} (step_env), default params",
                    initial_states="gymnax's reset_env from split(key, P * episodes)[i * episodes + j]")
    return landscape_of(env, source, hidden, episode_steps, episodes, squash, name, scale_observations,
                        functools.partial(make, env_id, tuple(hidden), episode_steps, episodes, squash, name,
                                          scale_observations))
