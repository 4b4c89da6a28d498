"""Pendulum swing-up, modelled on Kurenkov & Maksudov's rig (2021, section 3.1 and their
reference code), in MuJoCo, with a differentiable JAX twin as its surrogate.

The rig: an arm of mass m = 0.125 kg whose centre of mass is l = 0.155 m from the axis, inertia
J = 0.00475 kg m^2 about the axis, driven by a motor of torque constant k = 0.06499 N m/A at a
current u clamped to +-1 A (0.065 N m, a third of m g l: the policy must pump energy), viscous
friction b = 0.00109 N m s/rad. Control at 100 Hz (dt = 0.01 s) for 500 steps, from hanging
at rest.

Angle phi (rad) is 0 hanging down, positive in the motor's direction. The policy observes the
angle in the paper's frame, q = phi + 3 pi / 2 (hanging is q = 1.5 pi), multi-turn (not
wrapped: a wrap would put a jump exactly at the horizontal the swing must reach), with the
velocity: the last four (q, q') pairs, newest first (8 numbers; at the start all four are
the resting state), and outputs a current, clipped to the limit. (At rest a policy therefore
sees a non-zero input and can act; with phi = 0 every zero-bias network would stay still.)

The episode departs from the reference code's in two small ways, on purpose: that code runs 499
dynamics steps, sums the energy errors of the states before each (E_0 .. E_498, the resting
start included) and keeps the policy silent while t <= 3, before its four-pair history has
filled; here the history starts filled with the resting state, so the policy acts from the
first step, and the cost sums the 500 states after each step (leaving out the resting start's
(m g l)^2 = 0.036 J^2 and adding the last state's). The recipe's threshold is set on this rig's
own floor, measured with this cost (``energy_pumping_cost``), so it is not affected.

Cost (the paper's section "Cost Function"): sum over the 500 steps of (E_t - E_target)^2 with
E_t = 0.5 J phi'^2 - m g l cos phi the arm's energy after step t, in J, and E_target =
m g l sin(2 pi) = 0 in their frame: the energy of swinging exactly to the horizontal, i.e. "swinging
constantly at 180 degrees". Hanging at rest costs 500 (m g l)^2 = 18.0 (their initial cost is
about 17.9). Fitness = -cost (maximized, as everywhere).

"The real system" is MuJoCo (``RigParameters``): the numbers above plus Coulomb friction,
sensor noise and actuation delay if asked. The surrogate (``surrogate_cost``) is the same
pendulum written in JAX with semi-implicit Euler, by default with the sim-to-real gap a
rig's history suggests (``SURROGATE_DEFAULTS``): torque constant 0.045 N m/A (their own
estimates span 0.031 to 0.065) and no Coulomb friction. MuJoCo's Euler integrator treats the
joint damping implicitly and friction loss as a soft constraint, a further small mismatch.

Two surrogate gradients, as in the paper:

- Algorithm 1: the raw simulator gradient, -grad cost_sim(theta) (an ascent direction of fitness);
- Algorithm 2: theta_sim - theta after T_sim = 10 steps of an optimizer on cost_sim from theta.
  In Kurenkov & Maksudov's code those steps are the run's own update rule at the run's own
  learning rate (they refuse Adam there); ``make(..., simulator_rule=)`` takes that rule as an
  optax transformation, and the recipe, its search and ``sigmascope hardware train`` pass the
  run's. Without one (the registered ``*-steps`` landscapes, which cannot know the run) the
  steps are Adam at 1e-3.

Unstable episodes (a non-finite state or action, or MuJoCo's bad-acceleration warning) are
flagged and get ``WORST_FITNESS``: the cost of 500 steps at twice the energy error of hanging
at rest, 4 x 18.0 = 72.1, finite so that no optimizer ever sees NaN.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass

import numpy as np

from sigmascope.landscapes.base import Landscape
from sigmascope.landscapes.mujoco import bodies
from sigmascope.landscapes.mujoco.batch import BatchedPhysics
from sigmascope.landscapes.mujoco.dynamics import World, WorldBatch
from sigmascope.landscapes.mujoco.pendulum_episodes import HISTORY, OBSERVED_OFFSET, EpisodicSwingUp, ObservedHistory
from sigmascope.landscapes.mujoco.policy import Policy, PolicyError
from sigmascope.landscapes.seeds import episode_seeds, point_seeds
from sigmascope.util.extras import require

HIDDEN = (64, 64)


@dataclass(frozen=True)
class RigParameters:
    """The pendulum's physics; defaults are the paper's rig model (SI units)."""

    mass: float = 0.125  # kg
    length: float = 0.155  # m, axis to centre of mass
    inertia: float = 0.00475  # kg m^2 about the axis
    gravity: float = 9.8  # m/s^2
    torque_constant: float = 0.06499  # N m/A
    viscous_friction: float = 0.00109  # N m s/rad
    coulomb_friction: float = 0.001  # N m (the rig model has none; a real bearing has some)
    current_limit: float = 1.0  # A
    dt: float = 0.01  # s
    steps: int = 500
    sensor_noise: float = 0.0  # std of the angle (rad) and velocity (rad/s) readings, drawn per episode
    delay: int = 0  # control steps between a command and its effect

    @property
    def mgl(self) -> float:
        return self.mass * self.gravity * self.length


SURROGATE_DEFAULTS = dataclasses.replace(RigParameters(), torque_constant=0.045, coulomb_friction=0.0)
WORST_FITNESS = -4 * RigParameters().steps * RigParameters().mgl ** 2


def mjcf(rig: RigParameters) -> str:
    """The MJCF model of the rig: one hinge, the arm's mass and inertia, a current-driven motor."""
    centre = rig.inertia - rig.mass * rig.length**2  # inertia about the centre of mass
    if centre <= 0:
        raise ValueError(f"inertia {rig.inertia} is below m l^2 = {rig.mass * rig.length ** 2:.6g}: no such arm")
    return f"""
<mujoco model="pendulum-rig">
  <option timestep="{rig.dt!r}" gravity="0 0 -{rig.gravity!r}" integrator="Euler">
    <flag contact="disable" autoreset="disable"/>
  </option>
  <worldbody>
    <body name="arm">
      <joint name="hinge" type="hinge" axis="0 -1 0" damping="{rig.viscous_friction!r}"
             frictionloss="{rig.coulomb_friction!r}"/>
      <inertial pos="0 0 -{rig.length!r}" mass="{rig.mass!r}"
                diaginertia="{centre!r} {centre!r} {centre!r}"/>
      <geom name="rod" type="capsule" fromto="0 0 0 0 0 -{rig.length!r}" size="0.008" mass="0"
            rgba="0.8 0.5 0.2 1"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="motor" joint="hinge" gear="{rig.torque_constant!r}" ctrllimited="true"
           ctrlrange="-{rig.current_limit!r} {rig.current_limit!r}"/>
  </actuator>
</mujoco>
"""


class PendulumRig:
    """Batched closed-loop episodes of the MuJoCo pendulum: every policy of a population
    through one episode, step by step, actions of all policies computed together and all
    episodes advanced by one call of MuJoCo's ``rollout`` per control step (about half the time
    of stepping one MjData per episode from Python)."""

    def __init__(self, rig: RigParameters = RigParameters(), policy: Policy | None = None):
        require("mujoco")
        import mujoco

        self.rig = rig
        self.policy = policy or Policy.mlp(2 * HISTORY, HIDDEN, 1, dtype="float32")
        if self.policy.sizes[0] != 2 * HISTORY or self.policy.sizes[-1] != 1:
            raise PolicyError(f"the pendulum's policy maps {2 * HISTORY} observations to 1 current")
        self.model = mujoco.MjModel.from_xml_string(mjcf(rig))

    def body_poses(self, angles) -> dict:
        """``xpos`` (T, bodies, 3) and ``xquat`` (T, bodies, 4) of every body (the world and
        the arm) at hinge angles ``angles`` (T,), by MuJoCo's forward kinematics."""
        import mujoco

        data = mujoco.MjData(self.model)
        angles = np.asarray(angles, dtype=float)
        xpos, xquat = np.zeros((len(angles), self.model.nbody, 3)), np.zeros((len(angles), self.model.nbody, 4))
        for t, angle in enumerate(angles):
            data.qpos[0] = angle if np.isfinite(angle) else 0.0
            mujoco.mj_kinematics(self.model, data)
            xpos[t], xquat[t] = data.xpos, data.xquat
        return {"xpos": xpos, "xquat": xquat}

    def episodes(self, thetas, seeds=None, record: bool = False, worlds=None) -> dict:
        """Costs (P,) and unstable flags (P,) of P policies; with ``record``, also for viewers
        the angle (the hinge's qpos), velocity, current (the action) and reward (-(E_t)^2, the
        step's share of the cost) of every step (P, T), and the first episode's body poses
        ``xpos`` (T, bodies, 3) and ``xquat`` (T, bodies, 4) as MuJoCo places them, with ``dt``.
        Episode i draws everything random from its own seed ``seeds[i]`` (default 0 .. P - 1):
        the rig's sensor noise and, in ``worlds[i]`` (``dynamics.World``; by default every
        episode in the nominal world), the world's noise and pushes, each on a stream of its own."""
        rig, thetas = self.rig, self.policy.check(thetas)
        count = len(thetas)
        seeds = np.arange(count) if seeds is None else np.asarray(seeds, dtype=np.int64).reshape(-1)
        if len(seeds) != count:
            raise ValueError(f"{count} episodes need {count} seeds, got {len(seeds)}")
        world = WorldBatch([World()] * count if worlds is None else worlds, seeds, rig.dt, rig.steps,
                           base_delay=rig.delay)
        physics = BatchedPhysics(self.model, count, world.models(self.model))
        unpacked = self.policy.unpack(thetas)
        history = ObservedHistory(count, rig.sensor_noise, seeds)
        unstable = np.zeros(count, bool)
        # Every step's angle, velocity and current, kept (for records, and for the cost, which
        # is computed once at the end rather than step by step: small numpy calls add up).
        angles, velocities, currents = (np.zeros((rig.steps, count)) for _ in range(3))
        with np.errstate(invalid="ignore", over="ignore"):
            for t in range(rig.steps):
                command = world.delay.apply(self._currents(unpacked, world.observe(history.seen()), unstable, world))
                state = physics.step(command[:, None], world.push_forces(t))
                angles[t], velocities[t] = state[:, physics.qpos_column], state[:, physics.qvel_column]
                currents[t] = command
                history.push(angles[t], velocities[t])
        return self._outcome(angles, velocities, currents, physics.state, unstable, record)

    def _currents(self, unpacked, seen: np.ndarray, unstable: np.ndarray, world: WorldBatch) -> np.ndarray:
        """The policies' commanded currents (P,), A, with the worlds' action noise, clipped to
        the limit; a non-finite one flags its episode in ``unstable`` and commands zero."""
        command = self.policy.act(unpacked, seen)[:, 0]
        if not np.isfinite(command).all():  # rare: only then the slower path
            unstable |= ~np.isfinite(command)
            command = np.where(np.isfinite(command), command, 0.0)
        return np.clip(world.perturb_actions(command), -self.rig.current_limit, self.rig.current_limit)

    def _outcome(self, angles, velocities, currents, final_state, unstable, record: bool) -> dict:
        """``episodes``' result from the (T, P) angles (rad), velocities (rad/s) and currents (A)
        of every step and the (P, state) physics state at the end."""
        rig = self.rig
        squared_error = (0.5 * rig.inertia * velocities**2 - rig.mgl * np.cos(angles)) ** 2  # J^2
        # Each episode's sum in the same order whatever the batch size (numpy sums a lone column
        # pairwise but several columns row by row), so a batch evaluated in parts costs the same.
        cost = np.ascontiguousarray(squared_error.T).sum(axis=1)
        unstable |= ~np.isfinite(cost) | ~np.all(np.isfinite(final_state), axis=1)
        result = {"cost": np.where(unstable, -WORST_FITNESS, cost), "unstable": unstable}
        if record:
            result.update({"angle": angles.T, "velocity": velocities.T, "current": currents.T,
                           "reward": -squared_error.T, "dt": rig.dt, **self.body_poses(angles[:, 0])})
        return result


def energy_pumping_cost(rig: RigParameters = RigParameters()) -> float:
    """The cost of the textbook energy-pumping controller on the MuJoCo rig: full current along
    the velocity while the energy is below the target, against it above (u = -limit sign(E v)).
    It adds energy as fast as the motor can, so no policy can do much better: about the lowest
    cost this rig allows (1.9 J^2 for the default rig; the pump from hanging takes about 1.2 s
    of the 5). Recipes put their success threshold relative to it."""
    require("mujoco")
    import mujoco

    model = mujoco.MjModel.from_xml_string(mjcf(rig))
    data = mujoco.MjData(model)
    cost = 0.0
    for _ in range(rig.steps):
        angle, velocity = float(data.qpos[0]), float(data.qvel[0])
        energy = 0.5 * rig.inertia * velocity**2 - rig.mgl * np.cos(angle)
        data.ctrl[0] = -rig.current_limit * np.sign(energy * (velocity if velocity else 1.0))
        mujoco.mj_step(model, data)
        angle, velocity = float(data.qpos[0]), float(data.qvel[0])
        cost += (0.5 * rig.inertia * velocity**2 - rig.mgl * np.cos(angle)) ** 2
    return cost


def surrogate_cost(theta, policy: Policy, rig: RigParameters = SURROGATE_DEFAULTS):
    """The episode cost of ``theta`` in the JAX twin (semi-implicit Euler; Coulomb friction as
    a smooth tanh(v / 0.01) so the gradient exists). Differentiable in theta."""
    import jax
    import jax.numpy as jnp

    def step(carry, _):
        phi, velocity, history = carry
        current = jnp.clip(policy.act_jax(theta, history)[0], -rig.current_limit, rig.current_limit)
        torque = (rig.torque_constant * current - rig.mgl * jnp.sin(phi) - rig.viscous_friction * velocity
                  - rig.coulomb_friction * jnp.tanh(velocity / 0.01))
        velocity = velocity + rig.dt * torque / rig.inertia
        phi = phi + rig.dt * velocity
        energy = 0.5 * rig.inertia * velocity**2 - rig.mgl * jnp.cos(phi)
        history = jnp.concatenate([jnp.stack([phi + OBSERVED_OFFSET, velocity]), history[:-2]])
        return (phi, velocity, history), energy**2

    dtype = jnp.result_type(theta)
    at_rest = jnp.tile(jnp.asarray([OBSERVED_OFFSET, 0.0], dtype), HISTORY)
    start = (jnp.zeros((), dtype), jnp.zeros((), dtype), at_rest)
    _, costs = jax.lax.scan(step, start, None, length=rig.steps)
    return jnp.sum(costs)


DEFAULT_SIMULATOR_RULE = "adam 0.001"  # the steps' rule when the run's is not given


def simulator_steps(theta, policy: Policy, rig: RigParameters = SURROGATE_DEFAULTS, steps: int = 10,
                    rule=None):
    """Kurenkov & Maksudov's Algorithm 2 surrogate: theta_sim - theta after ``steps`` steps of
    ``rule`` (an optax transformation on the loss gradient, given the parameters; default Adam
    at 1e-3) on the simulator's cost from theta (a descent direction of cost: ascent of fitness)."""
    import jax
    import optax

    optimizer = rule if rule is not None else optax.adam(1e-3)
    gradient = jax.grad(surrogate_cost)

    def one(carry, _):
        point, state = carry
        updates, state = optimizer.update(gradient(point, policy, rig), state, point)
        return (optax.apply_updates(point, updates), state), None

    (moved, _), _ = jax.lax.scan(one, (theta, optimizer.init(theta)), None, length=steps)
    return moved - theta


def _surrogate_gradient(surrogate: str, policy: Policy, simulator: RigParameters, simulator_rule):
    """The landscape's surrogate gradient ``(theta, key) -> ascent direction`` from the JAX
    twin: Algorithm 1 (``"gradient"``) or Algorithm 2 (``"steps"``)."""
    import jax

    if surrogate == "gradient":
        def guide(theta, key=None):
            return -jax.grad(surrogate_cost)(theta, policy, simulator)
    elif surrogate == "steps":
        def guide(theta, key=None):
            return simulator_steps(theta, policy, simulator, rule=simulator_rule)
    else:
        raise ValueError(f"surrogate must be 'gradient' or 'steps', got {surrogate!r}")
    return guide


class _SwingUp(EpisodicSwingUp):
    """Fitness (-cost, J^2) and recorded episodes of the swing-up on one MuJoCo rig."""

    worst_fitness = WORST_FITNESS  # an unstable step's reward in its Episodic slots

    def __init__(self, task: PendulumRig):
        self.task = task

    def fitness(self, thetas, key=None):
        """-cost of ``thetas`` (..., n); with sensor noise, episode i of the batch reads it from
        seed ``episode_seeds(key, P)[i]`` (a noiseless rig is deterministic and needs no key)."""
        thetas = np.asarray(thetas, dtype=float)
        flat = thetas.reshape(-1, self.task.policy.size)
        seeds = episode_seeds(key if self.task.rig.sensor_noise else None, len(flat))
        return -self.task.episodes(flat, seeds)["cost"].reshape(thetas.shape[:-1])

    def fitness_per_key(self, thetas, keys) -> np.ndarray:
        """-cost (P,) of ``thetas`` (P, n), episode p's sensor noise from ``keys[p]`` alone
        (``KeyedPerPoint``)."""
        return -self.task.episodes(thetas, point_seeds(keys))["cost"]

    def world_returns(self, thetas, worlds, seeds) -> np.ndarray:
        """Fitness (-cost) of policy ``thetas[i]`` (P, n) in ``worlds[i]`` (``dynamics.World``),
        its sensor noise, the world's noise and pushes drawn from ``seeds[i]``: one batch of
        episodes (P,)."""
        return -self.task.episodes(thetas, seeds, worlds=worlds)["cost"]

    def replay(self, theta, seed: int = 0, world=None) -> dict:
        trace = self.task.episodes(theta[None], [seed], record=True, worlds=None if world is None else [world])
        poses = self.task.body_poses(np.concatenate([[0.0], trace["angle"][0]]))  # hanging at rest, then each step
        return bodies.rollout(self.task.model, trace["dt"], poses["xpos"], poses["xquat"], trace["reward"][0])


def _constants(rig: RigParameters, simulator: RigParameters, policy: Policy, squash: bool, surrogate: str,
               simulator_rule_name: str | None) -> dict:
    """The landscape's constants, as its run records store them."""
    return {
        "rig": dataclasses.asdict(rig),
        "simulator": dataclasses.asdict(simulator),
        "policy_sizes": list(policy.sizes),
        "squash": squash,
        "layers": policy.layers,
        "surrogate": surrogate,
        **({"simulator_rule": simulator_rule_name or DEFAULT_SIMULATOR_RULE} if surrogate == "steps" else {}),
        "worst_fitness": WORST_FITNESS,
        "initial_cost_at_rest": rig.steps * rig.mgl ** 2,
        "energy_target": 0.0,
        "cost_unit": "J^2",
    }


def make(surrogate: str = "gradient", rig: RigParameters = RigParameters(),
         simulator: RigParameters = SURROGATE_DEFAULTS, hidden: tuple[int, ...] = HIDDEN,
         squash: bool = False, simulator_rule=None, simulator_rule_name: str | None = None) -> Landscape:
    """The swing-up task over the policy's parameters, with the JAX twin as its surrogate:
    ``surrogate="gradient"`` (Algorithm 1) or ``"steps"`` (Algorithm 2), whose steps take
    ``simulator_rule`` (an optax transformation: the run's update rule and learning rate),
    named ``simulator_rule_name`` in the landscape's constants."""
    policy = Policy.mlp(2 * HISTORY, hidden, 1, dtype="float32", squash=squash)  # the episodes' arithmetic
    task = PendulumRig(rig, policy)
    guide = _surrogate_gradient(surrogate, policy, simulator, simulator_rule)
    if (simulator_rule is None) != (simulator_rule_name is None):
        raise ValueError("give simulator_rule and simulator_rule_name together")
    swing_up = _SwingUp(task)
    name = "pendulum-swingup" + ("-steps" if surrogate == "steps" else "") + ("-tanh" if squash else "")
    return Landscape(
        name=name,
        description=f"MuJoCo pendulum swing-up (Kurenkov & Maksudov 2021), MLP {'-'.join(map(str, hidden))}"
                    f"{' with tanh output' if squash else ''}, "
                    f"JAX-twin surrogate ({'Algorithm 1' if surrogate == 'gradient' else 'Algorithm 2'})",
        dimension=policy.size,
        start=tuple(policy.initial(seed=0)),
        fitness_fn=swing_up.fitness,
        deterministic=rig.sensor_noise == 0,
        pure_jax=False,
        surrogate_gradient_fn=guide,
        task=swing_up,
        constants=_constants(rig, simulator, policy, squash, surrogate, simulator_rule_name),
        # Algorithm 2 steps with the run's own rule (Kurenkov & Maksudov's code): the drivers pass it.
        with_surrogate_rule=(functools.partial(_with_rule, surrogate, rig, simulator, hidden, squash)
                             if surrogate == "steps" else None),
    )


def _with_rule(surrogate, rig, simulator, hidden, squash, rule, name: str) -> Landscape:
    """The swing-up of these arguments whose Algorithm-2 steps take ``rule`` named ``name``
    (``Landscape.with_surrogate_rule``)."""
    return make(surrogate, rig, simulator, hidden, squash, simulator_rule=rule, simulator_rule_name=name)
