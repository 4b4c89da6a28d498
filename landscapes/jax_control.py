"""gymnasium's classic-control environments in JAX: ``gym_env``'s landscape (fitness = a policy's
undiscounted episode return) as one pure JAX function, so that the fused driver
(``optimizers.run_fused``) compiles a whole experiment, every seed and configuration, into one call.

``make("CartPole-v1")`` (``jax:CartPole-v1``) takes ``gym_env.make``'s policy layout, action
mapping, start point and constants: a parameter vector is the same policy under ``jax:X`` and
``gym:X`` (linear, or a tanh MLP, ``mujoco/policy.py``; Box actions tanh-squashed onto [low, high],
or clipped without ``squash``; Discrete actions the argmax). Environments: ``ENVIRONMENTS``.

- Dynamics, termination, reward and observation bounds: ``classic_control`` (gymnasium 1.4.0's
  source in JAX, with its float32 roundings).
- Observations reach the policy as the environment gives them, or with ``scale_observations``
  mapped affinely from the observation space's bounds [low, high] onto [-1, 1], each coordinate
  whose bounds are both finite (CartPole's velocities, unbounded, stay as they are): a fixed
  rescaling, no statistics. MountainCarContinuous's velocity (|v| <= 0.07) is otherwise all but
  invisible to a tanh unit with weights of order 1.
- Initial states: gymnasium's reset distributions (uniform ranges), drawn by ``jax.random``:
  episode j of vector i of a batch of P starts from ``jax.random.split(key, P * episodes)[i *
  episodes + j]``. gymnasium's numpy Generator cannot be reproduced in JAX, so ``jax:X`` and
  ``gym:X`` start from other states for the same key: the distributions are the same, the draws
  are not.
- Episodes: ``lax.scan`` over ``episode_steps`` steps (default: the spec's ``max_episode_steps``)
  with a done mask: no reward counts after the terminating step (whose own reward counts), a
  finished episode's state stays put; a non-finite policy output ends its episode with a NaN
  return. Fitness: the mean return over ``episodes`` episodes.
- Rounding: the same operations, but XLA on CPU contracts multiply-adds into FMAs, has its own
  tanh, and squares by multiplying where numpy's scalar ``**`` calls pow: float64 states differ
  from gymnasium's in the last bits (observations, rounded to float32, mostly not at all). An
  unstable trajectory magnifies that, as it would any two float implementations: a balancing
  CartPole doubles it every 10 steps (1e-9 after about 200 steps; the return stays the same).
- Precision: the dynamics run in float64 with JAX's x64 mode (the CLI enables it), else in
  float32.

``landscape_of`` makes the landscape of any environment with ``classic_control``'s protocol:
``gymnax_env`` makes ``gymnax:X`` with it, on gymnax's dynamics.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from sigmascope.landscapes.base import Landscape, LandscapeError, Parts
from sigmascope.landscapes.classic_control import ENVIRONMENTS, GYMNASIUM_VERSION, Discrete

__all__ = ["ENVIRONMENTS", "ActionMap", "ControlEpisodes", "Source", "episode", "landscape_of", "make"]


class ActionMap:
    """``gym_env.ActionMap`` for one policy output y (outputs,) in JAX, with its constants."""

    def __init__(self, space, squash: bool):
        self.discrete = isinstance(space, Discrete)
        self.space, self.squash = space, bool(squash) and not self.discrete  # argmax ignores a squash
        self.outputs = space.n if self.discrete else len(space.low)
        if not self.discrete:
            low, high = np.asarray(space.low, float), np.asarray(space.high, float)
            self.centre, self.half_width = (high + low) / 2, (high - low) / 2

    def __call__(self, y):
        if self.discrete:
            return jnp.argmax(y) + self.space.start
        actions = self.centre + self.half_width * y
        return actions if self.squash else jnp.clip(actions, np.asarray(self.space.low), np.asarray(self.space.high))

    def constants(self) -> dict:
        if self.discrete:
            return {"space": "Discrete", "n": self.space.n, "start": self.space.start, "map": "start + argmax(y)"}
        return {"space": "Box", "shape": [self.outputs], "low": list(self.space.low), "high": list(self.space.high),
                "map": "(high + low) / 2 + (high - low) / 2 * y where both bounds are finite, else y"
                       + ("" if self.squash else "; clipped to [low, high]")}


def _typed(key):
    from sigmascope.util.keys import is_prng_key

    return key if is_prng_key(key) else jax.random.wrap_key_data(jnp.asarray(key, jnp.uint32))


class ObservationScaling:
    """``scale_observations``: o -> (o - centre) / half_width on the coordinates whose bounds
    [low, high] are both finite, the identity on the others."""

    def __init__(self, low, high):
        low, high = np.asarray(low, float), np.asarray(high, float)
        bounded = np.isfinite(low) & np.isfinite(high)
        low, high = np.where(bounded, low, 0.0), np.where(bounded, high, 0.0)  # no inf - inf (a NaN warning)
        self.centre = np.where(bounded, (high + low) / 2, 0.0)
        self.half_width = np.where(bounded, (high - low) / 2, 1.0)

    def __call__(self, observation):
        return (observation - self.centre) / self.half_width

    def constants(self) -> dict:
        return {"map": "(o - centre) / half_width", "centre": self.centre.tolist(),
                "half_width": self.half_width.tolist()}


class _JaxSlots:
    """``count`` episodes of a ``ControlEpisodes`` stepped from numpy (``base.EpisodeSlots``):
    slot i's episode from ``jax.random.key(seed)``; the env does not truncate."""

    def __init__(self, task: ControlEpisodes, count: int):
        self.states, self.first = [None] * count, np.ones(count, bool)
        self.reset, self.observe_one = jax.jit(task.reset), jax.jit(task.observe)
        self.observe = jax.jit(jax.vmap(task.observe))
        self.advance = jax.jit(jax.vmap(task.step))

    def observations(self) -> np.ndarray:
        return np.asarray(self.observe(jnp.stack(self.states)))

    def restart(self, i: int, seed: int) -> np.ndarray:
        self.states[i], self.first[i] = self.reset(jax.random.key(seed)), True
        return np.asarray(self.observe_one(self.states[i]))

    def step(self, actions) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        states, rewards, terminated = self.advance(jnp.stack(self.states), jnp.asarray(actions), self.first)
        self.states, self.first[:] = list(states), False
        return np.asarray(rewards), np.asarray(terminated), np.zeros(len(self.first), bool)


class ControlEpisodes:
    """The task behind a ``jax:`` landscape: the environment, policy, action map, step limit,
    episodes per evaluation and observation scaling (None: none); its functions are traceable
    (``episode`` and ``fitness`` compiled)."""

    def __init__(self, env, policy, actions: ActionMap, episode_steps: int, episodes: int,
                 scaling: ObservationScaling | None = None):
        self.env, self.policy, self.actions, self.scaling = env, policy, actions, scaling
        self.episode_steps, self.episodes = episode_steps, episodes
        self.episode = jax.jit(functools.partial(self.run, record=True))

    def policy_input(self, state):
        """What the policy sees of ``state``: the observation, scaled when asked."""
        observation = self.env.observe(state)
        return observation if self.scaling is None else self.scaling(observation)

    # SteppedInJax (base.py), for the policy-gradient baselines: the episodes the fitness scores,
    # one step at a time; the policy sees what ``observe`` gives (no running normalizer).
    normalizer = None

    @property
    def discrete(self) -> bool:
        return self.actions.discrete

    def env_actions(self, actions):
        """The env's action for a policy action (a category, or u; traceable): the action map, clipped."""
        space = self.actions.space
        if self.discrete:
            return actions + space.start
        return jnp.clip(self.actions(actions), np.asarray(space.low, float), np.asarray(space.high, float))

    def reset(self, key):
        return self.env.reset(key, jnp.result_type(float))

    def observe(self, state):
        return self.policy_input(state)

    def step(self, state, action, first):
        return self.env.step(state, action, first)

    def episode_slots(self, count: int, seed: int) -> _JaxSlots:
        return _JaxSlots(self, count)

    def run(self, theta, state, record: bool = False) -> dict:
        """One episode of policy ``theta`` (n,) from ``state`` (as gymnasium's ``env.unwrapped.state``):
        ``return`` (NaN if the policy's output turned non-finite) and ``length`` (steps taken);
        with ``record``, per step t of ``episode_steps``: ``states`` (T + 1, s) and ``observations``
        (T + 1, d) (the first, then after each step; as the environment gives them, before any
        scaling), ``actions``, ``rewards`` (T,), ``terminated``
        (T,) and ``counted`` (T,): whether step t was taken (its reward counts)."""
        env, policy, actions = self.env, self.policy, self.actions
        dtype = jnp.result_type(float)
        theta, state = jnp.asarray(theta, dtype), jnp.asarray(state, dtype)

        def step(carry, t):
            state, total, length, alive, broken = carry
            outputs = policy.act_jax(theta, self.policy_input(state))
            finite = jnp.all(jnp.isfinite(outputs))
            broken, alive = broken | (alive & ~finite), alive & finite
            action = actions(outputs)
            moved, reward, terminated = env.step(state, action, t == 0)
            total, length = total + jnp.where(alive, reward, 0.0), length + alive
            state = jnp.where(alive, moved, state)
            out = (moved, env.observe(moved), action, reward, terminated, alive) if record else None
            return (state, total, length, alive & ~terminated, broken), out

        start = (state, jnp.zeros((), dtype), jnp.zeros((), int), jnp.ones((), bool), jnp.zeros((), bool))
        (_, total, length, _, broken), trace = lax.scan(step, start, jnp.arange(self.episode_steps))
        result = {"return": jnp.where(broken, jnp.nan, total), "length": length}
        if record:
            states, observations, taken, rewards, terminated, counted = trace
            result.update(states=jnp.concatenate([state[None], states]), actions=taken, rewards=rewards,
                          observations=jnp.concatenate([env.observe(state)[None], observations]),
                          terminated=terminated, counted=counted)
        return result

    def returns(self, thetas, keys):
        """Returns (P, k) of policies ``thetas`` (P, n), episode j of row i from ``keys[i, j]``."""
        def one(theta, key):
            return self.run(theta, self.env.reset(key, jnp.result_type(float)))["return"]

        return jax.vmap(jax.vmap(one, in_axes=(None, 0)))(thetas, keys)

    def fitness(self, thetas, key):
        """Mean returns (...) of ``thetas`` (..., n) for the evaluation ``key`` (module docstring)."""
        thetas = jnp.asarray(thetas)
        flat = thetas.reshape(-1, thetas.shape[-1])
        keys = jax.random.split(_typed(key), flat.shape[0] * self.episodes).reshape(flat.shape[0], self.episodes)
        means = self.returns(flat, keys).mean(axis=1).reshape(thetas.shape[:-1])
        return means.astype(thetas.dtype) if jnp.issubdtype(thetas.dtype, jnp.floating) else means

    # A batch in parts (the Ray backend): each row's episodes take their keys from the whole batch's.
    def parts(self) -> Parts:
        return Parts(self._begin, self._evaluate, lambda context, extras: None)

    def _begin(self, key, size: int) -> dict:
        return {"key": np.asarray(jax.random.key_data(_typed(key))), "size": int(size)}

    def _evaluate(self, context: dict, thetas, first: int):
        thetas = np.asarray(thetas, dtype=float).reshape(-1, self.policy.size)
        count, k = context["size"], self.episodes
        keys = jax.random.split(_typed(context["key"]), count * k).reshape(count, k)[first:first + len(thetas)]
        return np.asarray(_compiled_returns(self, thetas, keys).mean(axis=1)), None


@functools.partial(jax.jit, static_argnums=0)
def _compiled_returns(task: ControlEpisodes, thetas, keys):
    return task.returns(thetas, keys)


def episode(landscape: Landscape, theta, state) -> dict:
    """One recorded episode of a ``jax:`` landscape's policy ``theta`` (n,) from the environment
    state ``state`` (gymnasium's ``env.unwrapped.state`` layout), as numpy arrays: see
    ``ControlEpisodes.run``."""
    if not isinstance(landscape.task, ControlEpisodes):
        raise LandscapeError(f"landscape {landscape.name!r} is not a JAX classic-control landscape")
    return {name: np.asarray(value) for name, value in landscape.task.episode(theta, state).items()}


def make(env_id: str, hidden=(), episode_steps: int | None = None, episodes: int = 1, squash: bool = True,
         name: str | None = None, scale_observations: bool = False) -> Landscape:
    """gymnasium's classic-control ``env_id`` in JAX as a landscape over a policy's parameters
    (``pure_jax``: fusable), fitness = mean undiscounted return over ``episodes`` episodes of at
    most ``episode_steps`` steps (default: the spec's ``max_episode_steps``); maximized.
    ``hidden``, ``squash`` and the start point as ``gym_env.make``'s; ``name`` defaults to
    ``jax:<env_id>``; ``scale_observations``: the policy sees observations mapped from the
    observation space's finite bounds onto [-1, 1] (module docstring)."""
    if env_id not in ENVIRONMENTS:
        raise LandscapeError(f"unknown JAX classic-control environment {env_id!r}; valid: {', '.join(ENVIRONMENTS)}")
    source = Source(kind="jax", title=f"gymnasium {env_id} in JAX", tags=frozenset({"gymnasium", "jax-control"}),
                    dynamics=f"gymnasium {GYMNASIUM_VERSION} classic_control, in JAX",
                    initial_states="gymnasium's reset ranges, uniform by jax.random from split(key, P * episodes)"
                                   "[i * episodes + j]")
    return landscape_of(ENVIRONMENTS[env_id], source, hidden, episode_steps, episodes, squash, name,
                        scale_observations,
                        functools.partial(make, env_id, tuple(hidden), episode_steps, episodes, squash, name,
                                          scale_observations))


class Source(NamedTuple):
    """Where a landscape's environment comes from, for its name, description, tags and constants:
    ``kind`` (the spec's prefix: ``jax``, ``gymnax``), ``title`` (the description's start),
    ``dynamics`` and ``initial_states`` (the constants a record compares)."""

    kind: str
    title: str
    tags: frozenset
    dynamics: str
    initial_states: str


def landscape_of(env, source: Source, hidden=(), episode_steps: int | None = None, episodes: int = 1,
                 squash: bool = True, name: str | None = None, scale_observations: bool = False,
                 rebuild=None) -> Landscape:
    """The landscape of a policy on ``env`` (``classic_control``'s protocol: ``env_id``,
    ``reset``, ``observe``, ``step``, ``action_space``, ``observation_size``, its bounds and
    ``max_episode_steps``), as ``make`` describes; ``jax:`` and ``gymnax:`` landscapes alike."""
    from sigmascope.landscapes.mujoco.policy import Policy

    env_id = env.env_id
    steps = env.max_episode_steps if episode_steps is None else episode_steps
    for what, value in (("episode_steps", steps), ("episodes", episodes)):
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise LandscapeError(f"{env_id}: {what} must be an integer >= 1, got {value!r}")
    actions = ActionMap(env.action_space, squash)
    policy = Policy((env.observation_size, *tuple(hidden), actions.outputs), squash=actions.squash)
    if not isinstance(scale_observations, bool):
        raise LandscapeError(f"{env_id}: scale_observations must be true or false, got {scale_observations!r}")
    scaling = ObservationScaling(env.observation_low, env.observation_high) if scale_observations else None
    task = ControlEpisodes(env, policy, actions, steps, episodes, scaling)
    hidden_text = f"MLP {'-'.join(map(str, policy.sizes[1:-1]))}" if len(policy.sizes) > 2 else "linear"
    kind = "argmax" if actions.discrete else "tanh-squashed" if actions.squash else "clipped"
    what = f"mean return of {episodes} episodes" if episodes > 1 else "return"
    constants = {
        "env_id": env_id, "dynamics": source.dynamics,
        "observation_shape": [env.observation_size], "policy_sizes": list(policy.sizes), "layers": policy.layers,
        "hidden_activation": "tanh", "squash": policy.squash, "episode_steps": steps, "episodes": episodes,
        "fitness": "mean over episodes of the undiscounted return", "non_finite_output": "episode return NaN",
        "initial_states": source.initial_states, "observation_normalization": False,
        "action_mapping": actions.constants(),
    }
    if scaling is not None:  # only when asked, so that the constants of older records still match
        constants["observation_scaling"] = scaling.constants()
    scaled = ", scaled observations" if scaling is not None else ""
    return Landscape(
        name=name or f"{source.kind}:{env_id}", dimension=policy.size, start=tuple(policy.initial(seed=0)),
        description=f"{source.title}, {what} of at most {steps} steps, {hidden_text} policy, {kind} actions{scaled}",
        fitness_fn=task.fitness, deterministic=False, pure_jax=True, tags=source.tags,
        constants=constants, task=task, rebuild=rebuild)
