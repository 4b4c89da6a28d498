"""The world a policy acts in, changed for an evaluation: the dynamics perturbations that decide
sim-to-real transfer (Kurenkov & Maksudov 2021 train on one model and run on another).

A ``World`` names one setting of every factor; ``World()`` is the nominal world. The factors:

- ``mass``: every body's mass and rotational inertia scaled together (a denser material, the
  same shape), as if the model's XML had said so (MuJoCo's ``mj_setConst`` then recomputes
  what depends on them);
- ``friction``: every friction coefficient scaled: the geoms' contact friction (sliding,
  torsional, rolling) and the joints' dry friction (``frictionloss``, a bearing's);
- ``damping``: every joint's viscous damping scaled;
- ``gain``: every actuator's gear scaled (a motor's torque constant: N m per unit of action);
- ``gravity``: gravity scaled;
- ``obs_noise``: Gaussian noise on what the policy sees, std in the observation's units as the
  policy gets them (the pendulum's rad and rad/s; the humanoid's normalized observations, so in
  units of each observation's running std);
- ``action_noise``: Gaussian noise on each action before the task clips it, std in action units
  (the pendulum's A, the humanoid's actuator control);
- ``delay``: every command acts this many control steps later (an integer; 0 is none);
- ``push``: horizontal impulses on the root body (the first body of the model's tree: the
  humanoid's torso, the pendulum's arm) at its centre of mass, magnitude in N s, each in a
  random horizontal direction, applied as a force over one control step at 0.25 s, 1.25 s,
  2.25 s, ... of every episode.

The first five edit fields of a copy of the ``MjModel`` (no XML is rebuilt); the rest change
the loop around the physics. The return is always the nominal task's reward of what happened:
a heavier humanoid is scored by the same reward, not a reweighted one.

Everything random (the noises, the pushes' directions) comes from one generator per episode
seeded by the episode's seed, so an episode is the same whatever batch it shares.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from sigmascope.landscapes.mujoco.batch import ActuationDelay


@dataclass(frozen=True)
class Factor:
    """One dynamics factor: its nominal value, the range a sweep takes by default, its unit."""

    name: str
    nominal: float
    default_range: tuple[float, float]
    unit: str
    meaning: str
    integer: bool = False


FACTORS = {factor.name: factor for factor in (
    Factor("mass", 1.0, (0.5, 1.5), "scale", "every body's mass and inertia"),
    Factor("friction", 1.0, (0.5, 1.5), "scale", "contact friction and joints' dry friction"),
    Factor("damping", 1.0, (0.5, 1.5), "scale", "joints' viscous damping"),
    Factor("gain", 1.0, (0.5, 1.5), "scale", "actuators' gear (a motor's torque constant)"),
    Factor("gravity", 1.0, (0.8, 1.2), "scale", "gravity"),
    Factor("obs_noise", 0.0, (0.0, 0.1), "std, observation units", "Gaussian noise on what the policy sees"),
    Factor("action_noise", 0.0, (0.0, 0.1), "std, action units", "Gaussian noise on each action"),
    Factor("delay", 0, (0, 3), "control steps", "actuation delay", integer=True),
    Factor("push", 0.0, (0.0, 50.0), "N s", "horizontal impulses on the root body, one per second"),
)}
MODEL_FACTORS = ("mass", "friction", "damping", "gain", "gravity")
RANDOM_FACTORS = ("obs_noise", "action_noise", "push")  # what makes an episode depend on its seed
# s of episode time: the first push (early: a weak walker falls within 0.5 s), then one every interval
PUSH_FIRST, PUSH_INTERVAL = 0.25, 1.0
WORLD_STREAM = 1  # the episode generators' stream, apart from any reset noise drawn from the same seed


@dataclass(frozen=True)
class World:
    """One setting of every factor (``FACTORS``); the defaults are the nominal world."""

    mass: float = 1.0
    friction: float = 1.0
    damping: float = 1.0
    gain: float = 1.0
    gravity: float = 1.0
    obs_noise: float = 0.0
    action_noise: float = 0.0
    delay: int = 0
    push: float = 0.0

    def __post_init__(self) -> None:
        for name in MODEL_FACTORS:
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise ValueError(f"{name} is a scale and must be finite and >= 0, got {getattr(self, name)}")
        for name in ("obs_noise", "action_noise", "push"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {getattr(self, name)}")
        if int(self.delay) != self.delay or self.delay < 0:
            raise ValueError(f"delay counts control steps: an integer >= 0, got {self.delay}")

    def changes_model(self) -> bool:
        return any(getattr(self, name) != 1.0 for name in MODEL_FACTORS)

    def is_random(self) -> bool:
        """Whether an episode in this world draws from its seed (noise, pushes)."""
        return any(getattr(self, name) for name in RANDOM_FACTORS)


def check_factors(model, names) -> None:
    """Refuse a factor that cannot change this model (a sweep of it would be flat and say
    nothing): friction where no contact or joint friction exists, damping without damped
    joints, gain without actuators. ``ValueError`` naming the factor."""
    unknown = [name for name in names if name not in FACTORS]
    if unknown:
        raise ValueError(f"unknown dynamics factor {unknown[0]!r}; the factors are {', '.join(FACTORS)}")
    has = {
        "friction": (can_collide(model) and np.any(model.geom_friction)) or np.any(model.dof_frictionloss),
        "damping": np.any(model.dof_damping),
        "gain": model.nu > 0 and np.any(model.actuator_gear),
        "action_noise": model.nu > 0,
        "delay": model.nu > 0,
    }
    for name in names:
        if not has.get(name, True):
            why = ("no two of its geoms can collide (contacts off, or every geom's contype/conaffinity excludes "
                   "every other's) and no joint has dry friction") if name == "friction" else \
                f"{FACTORS[name].meaning}: there is none"
            raise ValueError(f"the factor {name!r} changes nothing in this task's model ({why})")


def can_collide(model) -> bool:
    """Whether any two geoms of ``model`` can touch, so that contact friction matters: MuJoCo's
    contact flag on, and an explicit ``<pair>`` or two geoms of different (welded) bodies passing
    its bitmask test (contype_i & conaffinity_j or contype_j & conaffinity_i nonzero; MuJoCo
    documentation, "Collision detection"). The parent-child filter is not modelled: a model it
    alone keeps apart counts as colliding, so a factor is never refused that might matter."""
    if model.opt.disableflags & 16 or model.ngeom < 2:  # mjDSBL_CONTACT
        return False
    if model.npair > 0:
        return True
    weld = model.body_weldid[model.geom_bodyid]
    contype, conaffinity = np.asarray(model.geom_contype, np.int64), np.asarray(model.geom_conaffinity, np.int64)
    for bit in range(32):  # a pair needs one bit set in one's contype and the other's conaffinity
        left, right = set(weld[(contype >> bit) & 1 == 1].tolist()), set(weld[(conaffinity >> bit) & 1 == 1].tolist())
        if left and right and not (len(left | right) == 1):
            return True
    return False


def changed_factors(worlds) -> list[str]:
    """The factors that some of ``worlds`` set away from their nominal value."""
    return [name for name, factor in FACTORS.items() if any(getattr(w, name) != factor.nominal for w in worlds)]


def apply(model, world: World):
    """A copy of ``model`` in ``world`` (its model factors); ``model`` itself when the world
    changes nothing there."""
    if not world.changes_model():
        return model
    import mujoco

    changed = copy.copy(model)  # MjModel's copy is deep: the original is untouched
    changed.body_mass[:] *= world.mass
    changed.body_inertia[:] *= world.mass
    changed.geom_friction[:] *= world.friction
    changed.dof_frictionloss[:] *= world.friction
    changed.dof_damping[:] *= world.damping
    changed.actuator_gear[:] *= world.gain
    changed.opt.gravity[:] *= world.gravity
    if world.mass != 1.0:
        mujoco.mj_setConst(changed, mujoco.MjData(changed))  # what the compiler derives from masses
    return changed


def push_steps(control_step: float, steps: int) -> np.ndarray:
    """The control steps (0-based) at which an episode of ``steps`` steps of ``control_step``
    seconds is pushed: the step holding PUSH_FIRST s, then one every PUSH_INTERVAL s."""
    times = np.arange(PUSH_FIRST, steps * control_step, PUSH_INTERVAL)
    return np.floor(times / control_step + 1e-9).astype(np.int64)


class WorldBatch:
    """The loop-side factors of a batch of episodes, one ``World`` and one seed per episode:
    noise on observations and actions, the actuation delay, the pushes. Each episode draws
    from its own generator, in the same order every step (observation, action, push)."""

    def __init__(self, worlds, seeds, control_step: float, steps: int, base_delay: int = 0,
                 actions: int | None = None):
        """``control_step`` s and ``steps`` per episode; ``base_delay`` control steps of the
        task's own actuation delay, to which each world's adds; ``actions`` per command (None:
        one, as a (P,) array)."""
        self.worlds = list(worlds)
        count = len(self.worlds)
        self.obs_noise = np.array([w.obs_noise for w in self.worlds])
        self.action_noise = np.array([w.action_noise for w in self.worlds])
        self.delays = np.array([int(w.delay) for w in self.worlds], dtype=np.int64)
        self.push = np.array([w.push for w in self.worlds])
        self.delay = ActuationDelay(base_delay + self.delays, count, actions)
        self.rngs = [np.random.default_rng((WORLD_STREAM, int(seed))) for seed in seeds]
        self.control_step = control_step
        self.steps_taken = 0  # for loops that step the episodes together (gym_env's) and count here
        self.pushed_at = set(push_steps(control_step, steps).tolist()) if self.push.any() else set()
        if len(self.rngs) != count:
            raise ValueError(f"{count} worlds need {count} seeds, got {len(self.rngs)}")

    def models(self, model) -> list:
        """Each episode's model: ``model`` in its world, one copy per distinct world (a sweep's
        episodes at one value share theirs); refuses a factor that changes nothing in ``model``
        (``check_factors``)."""
        check_factors(model, changed_factors(self.worlds))
        copies = {world: apply(model, world) for world in dict.fromkeys(self.worlds)}
        return [copies[world] for world in self.worlds]

    def observe(self, seen: np.ndarray) -> np.ndarray:
        """What the policies see (P, d): ``seen`` with each episode's observation noise."""
        return self._noisy(seen, self.obs_noise)

    def perturb_actions(self, actions: np.ndarray) -> np.ndarray:
        """The actions (P, ...) with each episode's action noise (before the task clips them)."""
        return self._noisy(actions, self.action_noise)

    def push_forces(self, step: int) -> np.ndarray | None:
        """The forces (P, 3), N, on each episode's root body during control step ``step``
        (impulse / step duration, horizontal, a random direction each), or None: no push."""
        if step not in self.pushed_at:
            return None
        forces = np.zeros((len(self.worlds), 3))
        for i, (rng, impulse) in enumerate(zip(self.rngs, self.push)):
            if impulse:
                angle = rng.uniform(0.0, 2 * np.pi)
                forces[i, :2] = impulse / self.control_step * np.cos(angle), impulse / self.control_step * np.sin(angle)
        return forces

    def push_bodies(self, datas, step: int) -> None:
        """Set each episode's push of control step ``step`` on its root body (body 1) in its
        MjData, where physics steps one MjData per episode; the last step's push is taken off."""
        forces = self.push_forces(step)
        if forces is None and step - 1 not in self.pushed_at:
            return
        for data, force in zip(datas, forces if forces is not None else np.zeros((len(datas), 3))):
            data.xfrc_applied[1, :3] = force

    def _noisy(self, values: np.ndarray, stds: np.ndarray) -> np.ndarray:
        if not stds.any():
            return values
        values = np.array(values, dtype=float)
        for i in np.flatnonzero(stds):
            values[i] += stds[i] * self.rngs[i].standard_normal(values.shape[1:])
        return values


def with_factor(world: World, name: str, value: float) -> World:
    """``world`` with one factor set (the delay rounded to whole control steps)."""
    return dataclasses.replace(world, **{name: int(round(value)) if FACTORS[name].integer else float(value)})
