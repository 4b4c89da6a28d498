"""gymnasium's classic-control environments in JAX: ``gym_env``'s landscape (fitness = a policy's
undiscounted episode return) as one pure JAX function, so that the fused driver
(``optimizers.run_fused``) compiles a whole experiment, every seed and configuration, into one call.

``make("CartPole-v1")`` (``jax:CartPole-v1``) takes ``gym_env.make``'s policy layout, action
mapping, start point and constants: a parameter vector is the same policy under ``jax:X`` and
``gym:X`` (linear, or a tanh MLP, ``mujoco/policy.py``; Box actions tanh-squashed onto [low, high],
or clipped without ``squash``; Discrete actions the argmax). Environments: ``ENVIRONMENTS``.

- Dynamics, termination and reward: gymnasium 1.4.0's ``classic_control`` source, statement by
  statement in the same order, with its float32 roundings: every observation is float32 (the
  policy sees float32 values); Acrobot's reset state is float32; MountainCarContinuous keeps its
  state in float32 between steps, and from its second step numpy's scalar promotion computes
  ``3 * position`` in float32 and, when the velocity is clipped, ``position + velocity`` and the
  goal test (against float32(0.45)) in float32 too. Everything else is float64.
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
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from sigmascope.landscapes.base import Landscape, LandscapeError, Parts

GYMNASIUM_VERSION = "1.4.0"  # the classic_control source these dynamics follow
pi = math.pi


class Box(NamedTuple):
    low: tuple[float, ...]
    high: tuple[float, ...]


class Discrete(NamedTuple):
    n: int
    start: int = 0


def _f32(x):
    """``x`` rounded to float32, kept in its own dtype (gymnasium's float32 arrays)."""
    return x.astype(jnp.float32).astype(x.dtype)


def _uniform(key, dtype, low, high):
    return jax.random.uniform(key, (len(low),), dtype, jnp.asarray(low, dtype), jnp.asarray(high, dtype))


# Each environment: gymnasium's constants under gymnasium's names, ``reset(key, dtype)``,
# ``observe(state)`` and ``step(state, action, first) -> (state, reward, terminated)``; ``first``:
# the state is the float64 one reset made (MountainCarContinuous's later states are float32).


class CartPole:
    """cartpole.py, CartPoleEnv: Euler integration; reward 1 per step, the terminating one too."""

    env_id, max_episode_steps, observation_size, action_space = "CartPole-v1", 500, 4, Discrete(2)
    gravity, masscart, masspole, length, force_mag, tau = 9.8, 1.0, 0.1, 0.5, 10.0, 0.02
    total_mass = masspole + masscart
    polemass_length = masspole * length
    theta_threshold_radians = 12 * 2 * math.pi / 360
    x_threshold = 2.4

    def reset(self, key, dtype):
        return _uniform(key, dtype, (-0.05,) * 4, (0.05,) * 4)

    def observe(self, state):
        return _f32(state)

    def step(self, state, action, first):
        x, x_dot, theta, theta_dot = state
        force = jnp.where(action == 1, self.force_mag, -self.force_mag)
        costheta, sintheta = jnp.cos(theta), jnp.sin(theta)
        temp = (force + self.polemass_length * theta_dot**2 * sintheta) / self.total_mass
        thetaacc = (self.gravity * sintheta - costheta * temp) / (
            self.length * (4.0 / 3.0 - self.masspole * costheta**2 / self.total_mass))
        xacc = temp - self.polemass_length * thetaacc * costheta / self.total_mass
        x, x_dot = x + self.tau * x_dot, x_dot + self.tau * xacc
        theta, theta_dot = theta + self.tau * theta_dot, theta_dot + self.tau * thetaacc
        terminated = ((x < -self.x_threshold) | (x > self.x_threshold)
                      | (theta < -self.theta_threshold_radians) | (theta > self.theta_threshold_radians))
        return jnp.stack([x, x_dot, theta, theta_dot]), jnp.ones_like(x), terminated


class Pendulum:
    """pendulum.py, PendulumEnv (g = 10): reward -(angle^2 + 0.1 speed^2 + 0.001 torque^2)."""

    env_id, max_episode_steps, observation_size = "Pendulum-v1", 200, 3
    max_speed, max_torque, dt, g, m, l = 8, 2.0, 0.05, 10.0, 1.0, 1.0  # noqa: E741 (gymnasium's name)
    action_space = Box((-max_torque,), (max_torque,))

    def reset(self, key, dtype):
        return _uniform(key, dtype, (-np.pi, -1.0), (np.pi, 1.0))

    def observe(self, state):
        return _f32(jnp.stack([jnp.cos(state[0]), jnp.sin(state[0]), state[1]]))

    def step(self, state, action, first):
        th, thdot = state
        g, m, l, dt = self.g, self.m, self.l, self.dt  # noqa: E741
        u = jnp.clip(action, -self.max_torque, self.max_torque)[0]
        costs = (((th + np.pi) % (2 * np.pi)) - np.pi) ** 2 + 0.1 * thdot**2 + 0.001 * (u**2)
        newthdot = thdot + (3 * g / (2 * l) * jnp.sin(th) + 3.0 / (m * l**2) * u) * dt
        newthdot = jnp.clip(newthdot, -self.max_speed, self.max_speed)
        return jnp.stack([th + newthdot * dt, newthdot]), -costs, jnp.zeros((), bool)


class MountainCarContinuous:
    """continuous_mountain_car.py, Continuous_MountainCarEnv: reward 100 at the goal, minus
    0.1 action^2 each step; float32 where numpy's promotion makes it so (module docstring)."""

    env_id, max_episode_steps, observation_size = "MountainCarContinuous-v0", 999, 2
    min_action, max_action, min_position, max_position, max_speed = -1.0, 1.0, -1.2, 0.6, 0.07
    goal_position, goal_velocity, power = 0.45, 0, 0.0015
    action_space = Box((min_action,), (max_action,))

    def reset(self, key, dtype):
        return jnp.stack([jax.random.uniform(key, (), dtype, -0.6, -0.4), jnp.zeros((), dtype)])

    def observe(self, state):
        return _f32(state)

    def step(self, state, action, first):
        position, velocity = state
        force = jnp.clip(action[0], self.min_action, self.max_action)
        velocity = velocity + (force * self.power - 0.0025 * jnp.cos(jnp.where(first, 3 * position,
                                                                                 _f32(3 * position))))
        clipped = (jnp.abs(velocity) > self.max_speed) & ~first  # then a Python float meets a float32
        velocity = jnp.clip(velocity, -self.max_speed, self.max_speed)
        summed = (position.astype(jnp.float32) + velocity.astype(jnp.float32)).astype(position.dtype)
        position = jnp.where(clipped, summed, position + velocity)
        position = jnp.clip(position, self.min_position, self.max_position)
        velocity = jnp.where((position == self.min_position) & (velocity < 0), 0.0, velocity)
        goal = jnp.where(clipped, float(np.float32(self.goal_position)), self.goal_position)
        terminated = (position >= goal) & (velocity >= self.goal_velocity)
        reward = jnp.where(terminated, 100.0, 0.0) - action[0] ** 2 * 0.1
        return _f32(jnp.stack([position, velocity])), reward, terminated


class Acrobot:
    """acrobot.py, AcrobotEnv ("book" dynamics, no torque noise, one RK4 step of dt): reward -1
    per step, 0 on the terminating one."""

    env_id, max_episode_steps, observation_size, action_space = "Acrobot-v1", 500, 6, Discrete(3)
    dt = 0.2
    LINK_LENGTH_1 = 1.0
    LINK_MASS_1, LINK_MASS_2 = 1.0, 1.0
    LINK_COM_POS_1, LINK_COM_POS_2 = 0.5, 0.5
    LINK_MOI = 1.0
    MAX_VEL_1, MAX_VEL_2 = 4 * pi, 9 * pi
    AVAIL_TORQUE = (-1.0, 0.0, +1)

    def reset(self, key, dtype):
        return _f32(_uniform(key, dtype, (-0.1,) * 4, (0.1,) * 4))

    def observe(self, s):
        return _f32(jnp.stack([jnp.cos(s[0]), jnp.sin(s[0]), jnp.cos(s[1]), jnp.sin(s[1]), s[2], s[3]]))

    def step(self, state, action, first):
        torque = jnp.asarray(self.AVAIL_TORQUE, state.dtype)[action]
        ns = _rk4(self._dsdt, jnp.append(state, torque), self.dt)
        ns = jnp.stack([_wrap(ns[0], -pi, pi), _wrap(ns[1], -pi, pi), jnp.clip(ns[2], -self.MAX_VEL_1, self.MAX_VEL_1),
                        jnp.clip(ns[3], -self.MAX_VEL_2, self.MAX_VEL_2)])
        terminated = -jnp.cos(ns[0]) - jnp.cos(ns[1] + ns[0]) > 1.0
        return ns, jnp.where(terminated, 0.0, -1.0), terminated

    def _dsdt(self, s_augmented):
        m1, m2, l1 = self.LINK_MASS_1, self.LINK_MASS_2, self.LINK_LENGTH_1
        lc1, lc2, I1, I2, g = self.LINK_COM_POS_1, self.LINK_COM_POS_2, self.LINK_MOI, self.LINK_MOI, 9.8
        a = s_augmented[-1]
        theta1, theta2, dtheta1, dtheta2 = s_augmented[0], s_augmented[1], s_augmented[2], s_augmented[3]
        cos, sin = jnp.cos, jnp.sin
        d1 = m1 * lc1**2 + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2 * cos(theta2)) + I1 + I2
        d2 = m2 * (lc2**2 + l1 * lc2 * cos(theta2)) + I2
        phi2 = m2 * lc2 * g * cos(theta1 + theta2 - pi / 2.0)
        phi1 = (
            -m2 * l1 * lc2 * dtheta2**2 * sin(theta2)
            - 2 * m2 * l1 * lc2 * dtheta2 * dtheta1 * sin(theta2)
            + (m1 * lc1 + m2 * l1) * g * cos(theta1 - pi / 2)
            + phi2
        )
        ddtheta2 = (a + d2 / d1 * phi1 - m2 * l1 * lc2 * dtheta1**2 * sin(theta2) - phi2) / (
            m2 * lc2**2 + I2 - d2**2 / d1)
        ddtheta1 = -(d2 * ddtheta2 + phi1) / d1
        return jnp.stack([dtheta1, dtheta2, ddtheta1, ddtheta2, jnp.zeros_like(a)])


def _rk4(derivs, y0, dt):
    """gymnasium's ``rk4`` over the times [0, dt]: one classical Runge-Kutta step; the state part."""
    dt2 = dt / 2.0
    k1 = derivs(y0)
    k2 = derivs(y0 + dt2 * k1)
    k3 = derivs(y0 + dt2 * k2)
    k4 = derivs(y0 + dt * k3)
    return (y0 + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4))[:4]


def _wrap(x, m, M):
    """gymnasium's ``wrap``: subtract, then add, M - m until m <= x <= M (a non-finite x as it is)."""
    diff = M - m
    x = lax.while_loop(lambda x: (x > M) & jnp.isfinite(x), lambda x: x - diff, x)
    return lax.while_loop(lambda x: (x < m) & jnp.isfinite(x), lambda x: x + diff, x)


class MountainCar:
    """mountain_car.py, MountainCarEnv: reward -1 per step."""

    env_id, max_episode_steps, observation_size, action_space = "MountainCar-v0", 200, 2, Discrete(3)
    min_position, max_position, max_speed, goal_position, goal_velocity = -1.2, 0.6, 0.07, 0.5, 0
    force, gravity = 0.001, 0.0025
    reset, observe = MountainCarContinuous.reset, MountainCarContinuous.observe  # the same

    def step(self, state, action, first):
        position, velocity = state
        velocity = velocity + ((action - 1) * self.force + jnp.cos(3 * position) * (-self.gravity))
        velocity = jnp.clip(velocity, -self.max_speed, self.max_speed)
        position = jnp.clip(position + velocity, self.min_position, self.max_position)
        velocity = jnp.where((position == self.min_position) & (velocity < 0), 0.0, velocity)
        terminated = (position >= self.goal_position) & (velocity >= self.goal_velocity)
        return jnp.stack([position, velocity]), -jnp.ones_like(position), terminated


ENVIRONMENTS = {env.env_id: env for env in (CartPole(), Pendulum(), MountainCarContinuous(), Acrobot(), MountainCar())}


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
    from sigmascope.files import is_prng_key

    return key if is_prng_key(key) else jax.random.wrap_key_data(jnp.asarray(key, jnp.uint32))


class ControlEpisodes:
    """The task behind a ``jax:`` landscape: the environment, policy, action map, step limit and
    episodes per evaluation; its functions are traceable (``episode`` and ``fitness`` compiled)."""

    def __init__(self, env, policy, actions: ActionMap, episode_steps: int, episodes: int):
        self.env, self.policy, self.actions = env, policy, actions
        self.episode_steps, self.episodes = episode_steps, episodes
        self.episode = jax.jit(functools.partial(self.run, record=True))

    def run(self, theta, state, record: bool = False) -> dict:
        """One episode of policy ``theta`` (n,) from ``state`` (as gymnasium's ``env.unwrapped.state``):
        ``return`` (NaN if the policy's output turned non-finite) and ``length`` (steps taken);
        with ``record``, per step t of ``episode_steps``: ``states`` (T + 1, s) and ``observations``
        (T + 1, d) (the first, then after each step), ``actions``, ``rewards`` (T,), ``terminated``
        (T,) and ``counted`` (T,): whether step t was taken (its reward counts)."""
        env, policy, actions = self.env, self.policy, self.actions
        dtype = jnp.result_type(float)
        theta, state = jnp.asarray(theta, dtype), jnp.asarray(state, dtype)

        def step(carry, t):
            state, total, length, alive, broken = carry
            outputs = policy.act_jax(theta, env.observe(state))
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
         name: str | None = None) -> Landscape:
    """gymnasium's classic-control ``env_id`` in JAX as a landscape over a policy's parameters
    (``pure_jax``: fusable), fitness = mean undiscounted return over ``episodes`` episodes of at
    most ``episode_steps`` steps (default: the spec's ``max_episode_steps``); maximized.
    ``hidden``, ``squash`` and the start point as ``gym_env.make``'s; ``name`` defaults to
    ``jax:<env_id>``."""
    from sigmascope.landscapes.mujoco.policy import Policy

    if env_id not in ENVIRONMENTS:
        raise LandscapeError(f"unknown JAX classic-control environment {env_id!r}; valid: {', '.join(ENVIRONMENTS)}")
    env = ENVIRONMENTS[env_id]
    steps = env.max_episode_steps if episode_steps is None else episode_steps
    for what, value in (("episode_steps", steps), ("episodes", episodes)):
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise LandscapeError(f"{env_id}: {what} must be an integer >= 1, got {value!r}")
    actions = ActionMap(env.action_space, squash)
    policy = Policy((env.observation_size, *tuple(hidden), actions.outputs), squash=actions.squash)
    task = ControlEpisodes(env, policy, actions, steps, episodes)
    hidden_text = f"MLP {'-'.join(map(str, policy.sizes[1:-1]))}" if len(policy.sizes) > 2 else "linear"
    kind = "argmax" if actions.discrete else "tanh-squashed" if actions.squash else "clipped"
    what = f"mean return of {episodes} episodes" if episodes > 1 else "return"
    constants = {
        "env_id": env_id, "dynamics": f"gymnasium {GYMNASIUM_VERSION} classic_control, in JAX",
        "observation_shape": [env.observation_size], "policy_sizes": list(policy.sizes), "layers": policy.layers,
        "hidden_activation": "tanh", "squash": policy.squash, "episode_steps": steps, "episodes": episodes,
        "fitness": "mean over episodes of the undiscounted return", "non_finite_output": "episode return NaN",
        "initial_states": "gymnasium's reset ranges, uniform by jax.random from split(key, P * episodes)"
                          "[i * episodes + j]",
        "observation_normalization": False, "action_mapping": actions.constants(),
    }
    return Landscape(
        name=name or f"jax:{env_id}", dimension=policy.size, start=tuple(policy.initial(seed=0)),
        description=f"gymnasium {env_id} in JAX, {what} of at most {steps} steps, {hidden_text} policy, {kind} actions",
        fitness_fn=task.fitness, deterministic=False, pure_jax=True, tags=frozenset({"gymnasium", "jax-control"}),
        constants=constants, task=task,
        rebuild=functools.partial(make, env_id, tuple(hidden), episode_steps, episodes, squash, name))
