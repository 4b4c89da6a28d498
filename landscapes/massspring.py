"""A mass-spring robot that walks right, in JAX: the task of Kurenkov & Maksudov (2021), section
3.2 ("When DRS gradients are misleading"), after DiffTaichi's mass-spring example (Hu et al.
2020, robot B).

**The robot** (``robot_b``): 14 point masses of unit mass and 30 springs, built from two
triangles and five squares on a grid of pitch 0.05 whose origin is (0.1, 0.1) (simulation
units: lengths in grid units of DiffTaichi's unit box, time in seconds). Every spring has
stiffness 3e4 and its rest length is the distance of its ends at the start; 4 of them (the
vertical sides of the two squares above the feet) are actuated with strength 0.15: spring i's
target length is L_i (1 + 0.15 a_i) for the controller's output a_i in (-1, 1). Mass 0, the
"head", is the top of the front foot, at (0.225, 0.125).

**The physics** (``Constants``), semi-implicit Euler with dt = 0.004 s for 681 steps (2.7 s):
a spring between masses a and b, d = x_a - x_b, l = |d| + 1e-4, adds the impulse
dt k (l - target) d / l to b and takes it from a; then every velocity decays by
exp(-dt 15) (damping), gravity adds dt (0, -4.8), and positions move by dt v.

**Contact with the ground** (y = 0.1), the point of the paper, in two treatments:

- ``"naive"``: a mass that is below the ground and moving down has its velocity zeroed (both
  components: sticking friction), after which it moves by dt v. The contact is decided on the
  *current* position, so a mass sinks for up to a step, and the jump in velocity makes the
  gradient of the final position with respect to the controller misleading (DiffTaichi's
  section on the time-of-impact fix: gradient descent on it does not get anywhere).
- ``"toi"``: the time-of-impact fix. A mass whose next position would be below the ground and
  that moves down faster than 1e-4 moves for the time toi = (y - 0.1) / -v_y to the ground and
  then stops, x <- x + toi v; its velocity becomes zero.

**The controller** (Kurenkov & Maksudov's layout, DiffTaichi's network): inputs at step t are 10
sines sin(10 t dt + 2 pi j / 10), then per mass its offset from the centre of the masses and
its velocity, each times 0.05 (x, y, v_x, v_y for mass 0, then mass 1, ...), then the goal
(0.9, 0.2) minus the centre: 10 + 4 x 14 + 2 = 68 inputs -> 32 tanh -> 30 tanh outputs, one
per spring (only the 4 actuated ones move anything: the other 26 outputs' weights are dead
parameters, with zero gradient). The parameter vector is W1 (32 rows of 68), b1 (32), W2 (30
rows of 32), b2 (30), row-major: 3198 parameters.

**Fitness**: how far the head moved right, x_head(final) - x_head(start), in grid units. The
reference code's loss is -x_head(final); the paper's plots show "total reward" = 100 x_head,
which starts near 23 and counts as solved near 38.5. Fitness differs from their -loss only by
the constant 0.225, so gradients are the same.

The landscape ``massspring`` evaluates by the naive simulator, as the paper's ES runs do, and
its surrogate is ``jax.grad`` through the same naive simulator; ``massspring-toi`` evaluates and
differentiates the time-of-impact one. ``simulate_numpy`` is the same simulator in plain numpy
(a loop over steps, vectorized over the population), the throughput benchmark's peer and the
tests' cross-check of the JAX program.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from sigmascope.landscapes.base import Landscape, LandscapeError

COLLISIONS = ("naive", "toi")
GRID_PITCH = 0.05
GRID_ORIGIN = (0.1, 0.1)
HEAD = 0  # the mass whose x position is the fitness
BATCH_CHUNK = 25  # controllers simulated side by side (benchmarks/massspring_throughput.py)


@dataclass(frozen=True)
class Robot:
    """Point masses and springs. positions (M, 2) at the start; springs (S, 2) index pairs
    (a, b); rest_lengths, stiffness (per unit stretch) and actuation strength per spring."""

    positions: np.ndarray
    springs: np.ndarray
    rest_lengths: np.ndarray
    stiffness: np.ndarray
    actuation: np.ndarray

    @property
    def masses(self) -> int:
        return len(self.positions)

    @property
    def spring_count(self) -> int:
        return len(self.springs)

    def lifted(self, height: float) -> Robot:
        """The same robot ``height`` higher (for tests of flight before any contact)."""
        return dataclasses.replace(self, positions=self.positions + np.array([0.0, height]))

    def incidence(self) -> np.ndarray:
        """(M, S) matrix with +1 at (a, s) and -1 at (b, s): a spring's impulse on every mass
        as one matrix product (cheaper than scattered adds under vmap)."""
        matrix = np.zeros((self.masses, self.spring_count))
        matrix[self.springs[:, 0], np.arange(self.spring_count)] = 1.0
        matrix[self.springs[:, 1], np.arange(self.spring_count)] = -1.0
        return matrix


def robot_b(stiffness: float = 3e4, actuation: float = 0.15) -> Robot:
    """DiffTaichi's robot B: two triangular feet under a body of five squares.

    Pieces in build order, on grid cells (i, j): triangles at (2, 0) and (0, 0), squares at
    (0, 1) (actuated), (0, 2), (1, 2), (2, 1) (actuated), (2, 2). A triangle joins the centre
    of its cell's lower half, (i + 1/2, j + 1/2), to the cell's top corners; a square joins its
    four corners pairwise, its two vertical sides first. Springs shared by two pieces are made
    once, and masses and springs are numbered in the order they are first made (the order the
    controller's outputs follow).
    """
    points: dict[tuple[float, float], int] = {}
    springs: list[tuple[int, int, float]] = []  # (a, b, actuation)
    made: set[frozenset[int]] = set()

    def point(i: float, j: float) -> int:
        return points.setdefault((i, j), len(points))

    def spring(a: int, b: int, strength: float) -> None:
        if frozenset((a, b)) not in made:
            made.add(frozenset((a, b)))
            springs.append((a, b, strength))

    def all_pairs(corners: list[int]) -> None:
        for a in corners:
            for b in corners:
                if a != b:
                    spring(a, b, 0.0)

    def triangle(i: int, j: int) -> None:
        all_pairs([point(i + 0.5, j + 0.5), point(i, j + 1), point(i + 1, j + 1)])

    def square(i: int, j: int, strength: float = 0.0) -> None:
        a, b, c, d = point(i, j), point(i, j + 1), point(i + 1, j), point(i + 1, j + 1)
        spring(a, b, strength)  # the vertical sides are the muscles
        spring(c, d, strength)
        all_pairs([a, b, c, d])

    triangle(2, 0)
    triangle(0, 0)
    square(0, 1, actuation)
    square(0, 2)
    square(1, 2)
    square(2, 1, actuation)
    square(2, 2)

    grid = np.array(sorted(points, key=points.get), dtype=float)
    positions = grid * GRID_PITCH + np.array(GRID_ORIGIN)
    pairs = np.array([(a, b) for a, b, _ in springs], dtype=int)
    rest = np.linalg.norm(positions[pairs[:, 0]] - positions[pairs[:, 1]], axis=1)
    return Robot(
        positions=positions,
        springs=pairs,
        rest_lengths=rest,
        stiffness=np.full(len(springs), float(stiffness)),
        actuation=np.array([s for _, _, s in springs], dtype=float),
    )


@dataclass(frozen=True)
class Constants:
    """The simulation's constants (DiffTaichi's mass_spring.py, as Kurenkov & Maksudov run it)."""

    dt: float = 0.004  # s
    steps: int = 681  # the reference's 2048 // 3 = 682 states
    gravity: float = -4.8  # grid units / s^2
    ground: float = 0.1  # height of the ground
    damping: float = 15.0  # 1/s: velocities shrink by exp(-dt damping) each step
    sine_waves: int = 10
    sine_frequency: float = 10.0  # rad/s
    hidden: int = 32
    input_scale: float = 0.05  # DiffTaichi scales the 56 per-mass inputs down ("too many")
    goal: tuple[float, float] = (0.9, 0.2)
    length_epsilon: float = 1e-4  # added to a spring's length: no division by zero
    toi_speed: float = 1e-4  # the fix ignores masses sinking slower than this


@dataclass(frozen=True)
class Controller:
    """The layout of the 3198 parameters: W1 (hidden, inputs), b1, W2 (springs, hidden), b2."""

    inputs: int
    hidden: int
    outputs: int

    @classmethod
    def for_robot(cls, robot: Robot, constants: Constants = Constants()) -> Controller:
        return cls(constants.sine_waves + 4 * robot.masses + 2, constants.hidden, robot.spring_count)

    @property
    def layers(self) -> list[int]:
        """Parameters per layer, weights and bias together (for per-layer robustness studies)."""
        return [self.hidden * self.inputs + self.hidden, self.outputs * self.hidden + self.outputs]

    @property
    def size(self) -> int:
        return sum(self.layers)

    def unpack(self, theta, xp=np):
        """(W1, b1, W2, b2) of one parameter vector (or a batch, leading axes kept)."""
        batch = theta.shape[:-1]
        cuts = np.cumsum([self.hidden * self.inputs, self.hidden, self.outputs * self.hidden])
        w1, b1, w2, b2 = (theta[..., a:b] for a, b in zip([0, *cuts], [*cuts, self.size]))
        return (xp.reshape(w1, (*batch, self.hidden, self.inputs)), b1,
                xp.reshape(w2, (*batch, self.outputs, self.hidden)), b2)

    def initial(self, seed: int = 0) -> np.ndarray:
        """DiffTaichi's initialization: W1 ~ N(0, 1) x 2 sqrt(2 / (hidden + inputs)), W2 ~ N(0, 1)
        x 3 sqrt(2 / (hidden + springs)), biases zero."""
        rng = np.random.default_rng(seed)
        w1 = rng.standard_normal((self.hidden, self.inputs)) * 2 * math.sqrt(2 / (self.hidden + self.inputs))
        w2 = rng.standard_normal((self.outputs, self.hidden)) * 3 * math.sqrt(2 / (self.hidden + self.outputs))
        return np.concatenate([w1.ravel(), np.zeros(self.hidden), w2.ravel(), np.zeros(self.outputs)])


def _check_collision(collision: str) -> None:
    if collision not in COLLISIONS:
        raise LandscapeError(f"collision must be one of {', '.join(COLLISIONS)}, got {collision!r}")


def simulate(theta, collision: str = "naive", robot: Robot | None = None, constants: Constants = Constants(),
             record: bool = False):
    """One episode of one controller theta[3198] in JAX (traceable: jit, vmap and grad apply).

    Returns the final positions (M, 2), or with ``record`` a dict of ``positions``
    (steps + 1, M, 2), ``velocities`` (steps + 1, M, 2) and ``actuation`` (steps, S).
    """
    import jax
    import jax.numpy as jnp

    _check_collision(collision)
    robot = robot if robot is not None else robot_b()
    c = constants
    controller = Controller.for_robot(robot, c)
    dtype = jnp.result_type(theta)
    w1, b1, w2, b2 = controller.unpack(theta, jnp)

    def as_array(values):
        return jnp.asarray(values, dtype=dtype)

    incidence, rest = as_array(robot.incidence()), as_array(robot.rest_lengths)
    stiffness, strength = as_array(robot.stiffness), as_array(robot.actuation)
    ends_a, ends_b = robot.springs[:, 0], robot.springs[:, 1]
    phases = as_array(2 * np.pi * np.arange(c.sine_waves) / c.sine_waves)
    goal, up = as_array(c.goal), as_array([0.0, 1.0])
    decay = math.exp(-c.dt * c.damping)

    def step(carry, t):
        x, v = carry
        centre = jnp.mean(x, axis=0)
        per_mass = jnp.concatenate([x - centre, v], axis=1) * c.input_scale  # (M, 4): x, y, vx, vy
        inputs = jnp.concatenate([jnp.sin(c.sine_frequency * t * c.dt + phases), per_mass.ravel(), goal - centre])
        act = jnp.tanh(w2 @ jnp.tanh(w1 @ inputs + b1) + b2)
        d = x[ends_a] - x[ends_b]
        length = jnp.linalg.norm(d, axis=1) + c.length_epsilon
        target = rest * (1.0 + strength * act)
        impulse = (c.dt * (length - target) * stiffness / length)[:, None] * d
        v_old = decay * v + c.dt * c.gravity * up - incidence @ impulse
        falling = v_old[:, 1] < 0
        if collision == "naive":
            contact = (x[:, 1] < c.ground) & falling
            v_new = jnp.where(contact[:, None], 0.0, v_old)
            x_new = x + c.dt * v_new
        else:
            contact = (x[:, 1] + c.dt * v_old[:, 1] < c.ground) & (v_old[:, 1] < -c.toi_speed)
            sinking = jnp.where(contact, v_old[:, 1], -1.0)  # no 0 / 0 in the branch not taken
            toi = jnp.where(contact, -(x[:, 1] - c.ground) / sinking, 0.0)
            v_new = jnp.where(contact[:, None], 0.0, v_old)
            x_new = x + toi[:, None] * v_old + (c.dt - toi)[:, None] * v_new
        return (x_new, v_new), ((x_new, v_new, act) if record else None)

    x0 = as_array(robot.positions)
    (x, _), trace = jax.lax.scan(step, (x0, jnp.zeros_like(x0)), jnp.arange(c.steps, dtype=dtype))
    if not record:
        return x
    return {
        "positions": jnp.concatenate([x0[None], trace[0]]),
        "velocities": jnp.concatenate([jnp.zeros_like(x0)[None], trace[1]]),
        "actuation": trace[2],
    }


def distance(theta, collision: str = "naive", robot: Robot | None = None, constants: Constants = Constants()):
    """How far the head moved right in one episode (grid units): the fitness of one controller."""
    robot = robot if robot is not None else robot_b()
    return simulate(theta, collision, robot, constants)[HEAD, 0] - robot.positions[HEAD, 0]


def simulate_numpy(thetas, collision: str = "naive", robot: Robot | None = None,
                   constants: Constants = Constants()) -> np.ndarray:
    """The same simulator in plain numpy for a population thetas (P, 3198): final positions
    (P, M, 2). A Python loop over steps, numpy over the population, masses and springs."""
    _check_collision(collision)
    robot = robot if robot is not None else robot_b()
    c = constants
    thetas = np.atleast_2d(np.asarray(thetas, dtype=float))
    w1, b1, w2, b2 = Controller.for_robot(robot, c).unpack(thetas)
    incidence = robot.incidence()
    ends_a, ends_b = robot.springs[:, 0], robot.springs[:, 1]
    phases = 2 * np.pi * np.arange(c.sine_waves) / c.sine_waves
    decay = math.exp(-c.dt * c.damping)
    population = len(thetas)
    x = np.repeat(robot.positions[None], population, axis=0)
    v = np.zeros_like(x)
    for t in range(c.steps):
        centre = x.mean(axis=1, keepdims=True)
        per_mass = np.concatenate([x - centre, v], axis=2).reshape(population, -1) * c.input_scale
        sines = np.broadcast_to(np.sin(c.sine_frequency * t * c.dt + phases), (population, c.sine_waves))
        inputs = np.concatenate([sines, per_mass, np.asarray(c.goal) - centre[:, 0]], axis=1)
        hidden = np.tanh(np.einsum("phi,pi->ph", w1, inputs) + b1)
        act = np.tanh(np.einsum("psh,ph->ps", w2, hidden) + b2)
        d = x[:, ends_a] - x[:, ends_b]
        length = np.linalg.norm(d, axis=2) + c.length_epsilon
        target = robot.rest_lengths * (1.0 + robot.actuation * act)
        impulse = (c.dt * (length - target) * robot.stiffness / length)[..., None] * d
        v_old = decay * v - np.einsum("ms,psk->pmk", incidence, impulse)
        v_old[..., 1] += c.dt * c.gravity
        if collision == "naive":
            contact = (x[..., 1] < c.ground) & (v_old[..., 1] < 0)
            v = np.where(contact[..., None], 0.0, v_old)
            x = x + c.dt * v
        else:
            contact = (x[..., 1] + c.dt * v_old[..., 1] < c.ground) & (v_old[..., 1] < -c.toi_speed)
            toi = np.where(contact, -(x[..., 1] - c.ground) / np.where(contact, v_old[..., 1], -1.0), 0.0)
            v = np.where(contact[..., None], 0.0, v_old)
            x = x + toi[..., None] * v_old + (c.dt - toi)[..., None] * v
    return x


def make(collision: str = "naive", robot: Robot | None = None, constants: Constants = Constants()) -> Landscape:
    """The walking task over the controller's parameters; surrogate: jax.grad through the same
    simulator (with ``"naive"``, the paper's misleading gradient)."""
    import jax
    import jax.numpy as jnp

    _check_collision(collision)
    robot = robot if robot is not None else robot_b()
    controller = Controller.for_robot(robot, constants)

    def one(theta):
        return distance(theta, collision, robot, constants)

    batched = jax.vmap(one)

    def fitness(thetas, key=None):
        thetas = jnp.asarray(thetas)
        flat = thetas.reshape(-1, controller.size)
        count = flat.shape[0]
        if count <= BATCH_CHUNK:
            return batched(flat).reshape(thetas.shape[:-1])
        # A large population in chunks, one after another: a chunk's 25 controllers (0.4 MB of
        # weights, read at every step) stay in the CPU's cache; 200 at once run at half the speed.
        padded = -(-count // BATCH_CHUNK) * BATCH_CHUNK
        flat = jnp.concatenate([flat, jnp.broadcast_to(flat[:1], (padded - count, controller.size))])
        values = jax.lax.map(batched, flat.reshape(-1, BATCH_CHUNK, controller.size)).reshape(-1)
        return values[:count].reshape(thetas.shape[:-1])

    name = "massspring" if collision == "naive" else "massspring-toi"
    return Landscape(
        name=name,
        description=f"DiffTaichi's mass-spring robot B walking right (Kurenkov & Maksudov 2021, section 3.2), "
                    f"{'naive' if collision == 'naive' else 'time-of-impact'} contact; fitness = distance, "
                    "surrogate: jax.grad through the same simulator",
        dimension=controller.size,
        start=tuple(controller.initial(seed=0)),
        fitness_fn=fitness,
        deterministic=True,
        pure_jax=True,
        surrogate=one,
        constants={
            "collision": collision,
            "simulation": dataclasses.asdict(constants),
            "masses": robot.masses,
            "springs": robot.spring_count,
            "actuated_springs": int(np.count_nonzero(robot.actuation)),
            "controller": dataclasses.asdict(controller),
            "layers": controller.layers,
            "head_start": robot.positions[HEAD].tolist(),
            "fitness_unit": "grid units moved right by the head",
        },
    )
