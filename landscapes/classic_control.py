"""gymnasium's classic-control environments as pure JAX functions: the dynamics behind the
``jax:`` landscapes (``jax_control``).

- Dynamics, termination and reward: gymnasium 1.4.0's ``classic_control`` source, statement by
  statement in the same order, with its float32 roundings: every observation is float32 (the
  policy sees float32 values); Acrobot's reset state is float32; MountainCarContinuous keeps its
  state in float32 between steps, and from its second step numpy's scalar promotion computes
  ``3 * position`` in float32 and, when the velocity is clipped or the action is beyond its
  bounds (gymnasium's force is then a Python float), ``position + velocity`` and the goal test
  (against float32(0.45)) in float32 too, the velocity's update as well for such an action. Everything else is float64.
- Initial states: gymnasium's reset distributions (uniform ranges), drawn by ``jax.random``.
- ``observation_low`` and ``observation_high``: gymnasium's observation space bounds (infinite
  where gymnasium's are), which ``jax:X`` with ``scale_observations`` maps onto [-1, 1].

Each environment has gymnasium's constants under gymnasium's names, ``reset(key, dtype)``,
``observe(state)`` and ``step(state, action, first) -> (state, reward, terminated)``; ``first``:
the state is the float64 one reset made (MountainCarContinuous's later states are float32).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

inf = math.inf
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


class CartPole:
    """cartpole.py, CartPoleEnv: Euler integration; reward 1 per step, the terminating one too."""

    env_id, max_episode_steps, observation_size, action_space = "CartPole-v1", 500, 4, Discrete(2)
    gravity, masscart, masspole, length, force_mag, tau = 9.8, 1.0, 0.1, 0.5, 10.0, 0.02
    total_mass = masspole + masscart
    polemass_length = masspole * length
    theta_threshold_radians = 12 * 2 * math.pi / 360
    x_threshold = 2.4
    observation_high = (x_threshold * 2, inf, theta_threshold_radians * 2, inf)
    observation_low = tuple(-b for b in observation_high)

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
    observation_low, observation_high = (-1.0, -1.0, -max_speed), (1.0, 1.0, max_speed)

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
    observation_low, observation_high = (min_position, -max_speed), (max_position, max_speed)

    def reset(self, key, dtype):
        return jnp.stack([jax.random.uniform(key, (), dtype, -0.6, -0.4), jnp.zeros((), dtype)])

    def observe(self, state):
        return _f32(state)

    def step(self, state, action, first):
        position, velocity = state
        force = jnp.clip(action[0], self.min_action, self.max_action)
        change = force * self.power - 0.0025 * jnp.cos(jnp.where(first, 3 * position, _f32(3 * position)))
        # An action beyond its bounds makes gymnasium's force a Python float (min/max return the
        # bound), so a float32 velocity plus it stays float32.
        single = ((action[0] < self.min_action) | (action[0] > self.max_action)) & ~first
        velocity = jnp.where(single, _f32(_f32(velocity) + _f32(change)), velocity + change)
        clipped = (jnp.abs(velocity) > self.max_speed) & ~first  # then a Python float meets a float32
        single = single | clipped  # position + velocity, and the goal test, in float32
        velocity = jnp.clip(velocity, -self.max_speed, self.max_speed)
        summed = (position.astype(jnp.float32) + velocity.astype(jnp.float32)).astype(position.dtype)
        position = jnp.where(single, summed, position + velocity)
        position = jnp.clip(position, self.min_position, self.max_position)
        velocity = jnp.where((position == self.min_position) & (velocity < 0), 0.0, velocity)
        goal = jnp.where(single, float(np.float32(self.goal_position)), self.goal_position)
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
    observation_high = (1.0, 1.0, 1.0, 1.0, MAX_VEL_1, MAX_VEL_2)
    observation_low = tuple(-b for b in observation_high)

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
    observation_low, observation_high = (min_position, -max_speed), (max_position, max_speed)
    reset, observe = MountainCarContinuous.reset, MountainCarContinuous.observe  # the same

    def step(self, state, action, first):
        position, velocity = state
        velocity = velocity + ((action - 1) * self.force + jnp.cos(3 * position) * (-self.gravity))
        velocity = jnp.clip(velocity, -self.max_speed, self.max_speed)
        position = jnp.clip(position + velocity, self.min_position, self.max_position)
        velocity = jnp.where((position == self.min_position) & (velocity < 0), 0.0, velocity)
        terminated = (position >= self.goal_position) & (velocity >= self.goal_velocity)
        return jnp.stack([position, velocity]), -jnp.ones_like(position), terminated


class CartPoleV0(CartPole):
    """CartPole-v0: CartPole-v1's dynamics and reward, episodes of at most 200 steps (gymnasium
    registers both versions from the same class; v0 is what Zhang et al. 2020 used)."""

    env_id, max_episode_steps = "CartPole-v0", 200


ENVIRONMENTS = {env.env_id: env for env in (CartPole(), CartPoleV0(), Pendulum(), MountainCarContinuous(), Acrobot(),
                                            MountainCar())}
