"""The landscape contract: anything that maps parameters to a fitness to be maximized.

A landscape is a value object. It knows its name, its dimension, a default start point, a
plotting box (2-D landscapes), whether it is deterministic, its registry tags, and how to
evaluate a *batch* of parameter vectors: ``fitness(thetas[..., n], key) -> [...]``.

Fitness is maximized everywhere in sigmascope. A cost-based task exposes ``fitness = -cost``
and says so in its description.

A landscape may offer a differentiable ``surrogate``: a JAX function theta[n] -> scalar whose
gradient is correlated with the true fitness gradient (possibly biased). Guided-ES consumes
``jax.grad`` of it; the synthetic landscapes offer their own exact formula.

The contract comes in parts: the core above, and capabilities a landscape's ``task`` object may
implement, each a small protocol: ``Stateful`` (it learns while evaluated, and says what as
JSON), ``Replayable`` (it records episodes for viewers), ``EvaluatedInParts`` (a batch can
be split over workers), ``KeyedPerPoint`` (each point of a batch can take its own key) and
``Episodic`` (its episodes can be stepped from outside, by the policy-gradient baselines;
``SteppedInJax``: as traceable functions). A plain function is a landscape with none of them.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, NamedTuple, Protocol, runtime_checkable

import numpy as np

FitnessFn = Callable[[Any, Any], Any]


class LandscapeError(ValueError):
    """Raised for a call that does not fit a landscape (wrong shape, missing key)."""


class Parts(NamedTuple):
    """How a landscape evaluates one batch in parts, possibly on other processes (Ray actors,
    Salimans et al. 2017, Algorithm 2), with exactly the numbers of the whole call.

    - ``begin(key, size) -> context`` on the driver, once per batch: what every part needs to
      know of the whole (a stochastic landscape's seeds, frozen observation statistics). Small
      and picklable: it is sent to every worker.
    - ``evaluate(context, thetas (m, n), first) -> (fitness (m,), extra)`` anywhere: positions
      ``first .. first + m - 1`` of the batch. ``extra`` is what a stateful landscape learns from
      them (observation sums), None otherwise.
    - ``finish(context, extras)`` on the driver, with every part's extra in batch order: updates
      the landscape's state.
    """

    begin: Callable[[Any, int], Any]
    evaluate: Callable[[Any, Any, int], tuple[Any, Any]]
    finish: Callable[[Any, list], None]


# What a landscape may do beyond its core (name, dimension, start, batched fitness, config), as
# protocols its ``task`` object implements: the drivers, robustness studies and viewers ask the
# landscape, which asks its task. A task is an ordinary class that holds what it needs,
# its state included, explicitly.


@runtime_checkable
class Stateful(Protocol):
    """A task that learns while it is evaluated (a policy task's observation statistics,
    Salimans et al. 2017): ``state()`` is that as JSON (the runner keeps it in the run record),
    ``load_state(state)`` goes on learning from it (a checkpoint's; a task that no longer learns
    raises ``LandscapeError``), ``frozen(state)`` is the same landscape evaluating with it and
    never changing it (robustness studies, viewers, reports of a finished run)."""

    def state(self) -> dict: ...

    def load_state(self, state: dict) -> None: ...

    def frozen(self, state: dict) -> Landscape: ...


@runtime_checkable
class Replayable(Protocol):
    """A simulated task that can record one episode of a parameter vector for viewers: see
    ``Landscape.rollout`` for what ``replay(theta[n], seed)`` returns."""

    def replay(self, theta, seed: int) -> dict: ...


@runtime_checkable
class EvaluatedInParts(Protocol):
    """A stochastic or stateful task that can evaluate a batch in parts (``Parts``)."""

    def parts(self) -> Parts: ...


@runtime_checkable
class KeyedPerPoint(Protocol):
    """A stochastic task that evaluates a batch with one key per point:
    ``fitness_per_key(thetas (P, n), keys) -> (P,)``, ``keys`` P typed JAX keys or their data
    (P, words); point p's episodes (reset seeds, noise) come from ``keys[p]`` alone, so its
    fitness is the same whatever else shares the call. Evaluating so never changes the task's
    state (it is a measurement: robustness studies)."""

    def fitness_per_key(self, thetas, keys) -> Any: ...


@runtime_checkable
class EpisodeSlots(Protocol):
    """``count`` episodes of an ``Episodic`` task, stepped together one environment step per
    call, each slot begun again when the caller says its episode ended:

    - ``observations()`` (count, d): what every slot shows now, raw (before any normalization);
    - ``restart(i, seed)``: slot i begins its next episode from reset seed ``seed`` (an int);
      returns that episode's first observation (d,);
    - ``step(actions)``: every slot takes one env step with its row of ``actions`` (the env's,
      from ``Episodic.env_actions``); returns the rewards (count,), in the task's units, which
      slots reached a terminal state (count,) and which the env truncated on its own (count,).
      A slot whose physics turns unstable (non-finite, or MuJoCo's bad-acceleration warning)
      terminates, with the task's worst fitness as the step's reward: the landscape's score of
      an unstable episode, which a policy gradient then learns to avoid.

    Slots that can be saved mid-episode also have ``snapshot()``, every slot's state as a dict
    of arrays (None when this instance cannot say it), and ``restore(arrays)``, which continues
    from a snapshot as if never stopped: a policy-gradient run checkpoints them."""

    def observations(self) -> np.ndarray: ...

    def restart(self, i: int, seed: int) -> np.ndarray: ...

    def step(self, actions) -> tuple[np.ndarray, np.ndarray, np.ndarray]: ...


@runtime_checkable
class Episodic(Protocol):
    """A task whose episodes a learner outside it can step, one environment step at a time: the
    policy-gradient baselines (TRPO, PPO) collect their batches so, on the same episodes (physics,
    observations, rewards, action map) the fitness scores.

    - ``policy``: the network whose flat parameters are the landscape's points
      (``mujoco.policy.Policy``): its outputs are a Gaussian's mean, or a category's logits;
    - ``episode_steps``: the step limit (env steps), at which the caller truncates an episode;
    - ``discrete``: whether an action is a category rather than a vector;
    - ``normalizer``: the running observation statistics the policy's inputs are normalized with
      (``mujoco.policy.ObservationNormalizer``), None when the policy sees them as they are;
    - ``env_actions(actions)``: the env's actions for a batch of the policy's ((N, a) vectors, or
      (N,) categories): the landscape's action map, clipped to the env's bounds;
    - ``episode_slots(count, seed)``: ``count`` ``EpisodeSlots``; ``seed`` (an int) draws what
      the slots draw of their own (a rig's sensor noise), reset seeds aside."""

    policy: Any
    episode_steps: int
    discrete: bool
    normalizer: Any

    def env_actions(self, actions) -> Any: ...

    def episode_slots(self, count: int, seed: int) -> EpisodeSlots: ...


@runtime_checkable
class SteppedInJax(Episodic, Protocol):
    """An ``Episodic`` task of a pure-JAX landscape, whose steps are also traceable functions of
    one episode's state, for a compiled collector to vmap and scan: ``reset(key)`` the state an
    episode begins in, from a JAX key; ``observe(state)`` what the policy sees of it;
    ``step(state, action, first) -> (state, reward, terminated)`` with the env's action (from
    ``env_actions``, which is traceable too), where ``first`` says the state is reset's."""

    def reset(self, key) -> Any: ...

    def observe(self, state) -> Any: ...

    def step(self, state, action, first) -> tuple[Any, Any, Any]: ...


@dataclass(frozen=True, eq=False)
class Landscape:
    """A fitness landscape over parameters theta of dimension ``dimension``.

    Attributes:
        name: registry name, e.g. ``"donut"``.
        description: one line for ``sigmascope list``.
        dimension: number of parameters n.
        start: default start point, length n.
        box: plotting box ``((lo, hi), ...)`` per dimension (2-D landscapes), else ``None``.
        deterministic: ``False`` when evaluation needs a random key.
        tags: registry tags such as ``synthetic`` or ``paper:lehman2018``.
        fitness_fn: ``(thetas[..., n], key) -> fitness[...]``; for ``pure_jax`` landscapes it
            must be traceable by ``jax.jit``/``vmap``/``lax.scan``.
        pure_jax: whether ``fitness_fn`` is a pure JAX function (allows fused runners).
        surrogate: optional differentiable JAX function ``theta[n] -> scalar``.
        surrogate_gradient_fn: optional ``(theta[n], key) -> gradient[n]`` of the fitness, for
            surrogates that are gradient oracles rather than functions (e.g. a biased gradient
            with fresh noise each call); by default ``jax.grad(surrogate)``.
        constants: the formula's constants, recorded in run records and shown in docs.
        task: the object behind the landscape, offering any of the capabilities ``Stateful``,
            ``Replayable``, ``EvaluatedInParts`` and ``Episodic`` (None: a plain function has none).
        rebuild: a picklable ``() -> Landscape`` that makes this landscape afresh in another
            process (the registry sets it); workers of the Ray backend build theirs with it.
        reference: how a landscape that is not a built-in one is made again
            (``landscapes.references``: a ``module:attribute``, a ``gym:`` id, an entry point or
            an importable function, with its arguments); stored in run records so that every
            command rebuilds it. None for the built-in landscapes, found by name.
        with_surrogate_rule: for a surrogate that takes steps of an update rule (Kurenkov &
            Maksudov's Algorithm 2, whose code steps with the run's own rule), ``(rule, name) ->
            Landscape``: the same landscape whose surrogate steps with ``rule`` (an optax
            transformation), named ``name`` in its constants (``simulator_rule``). The drivers
            pass the run's rule (``for_rule``; ``optimizers.run_setup.landscape_for``).
    """

    name: str
    description: str
    dimension: int
    start: tuple[float, ...]
    fitness_fn: FitnessFn
    box: tuple[tuple[float, float], ...] | None = None
    deterministic: bool = True
    tags: frozenset[str] = field(default_factory=frozenset)
    pure_jax: bool = True
    surrogate: Callable[[Any], Any] | None = None
    surrogate_gradient_fn: Callable[[Any, Any], Any] | None = None
    constants: Mapping[str, Any] = field(default_factory=dict)
    task: Any = None
    rebuild: Callable[[], Landscape] | None = None
    reference: Mapping[str, Any] | None = None
    with_surrogate_rule: Callable[[Any, str], Landscape] | None = None

    def __post_init__(self) -> None:
        if len(self.start) != self.dimension:
            raise LandscapeError(
                f"landscape {self.name!r}: start has {len(self.start)} values, "
                f"dimension is {self.dimension}"
            )
        if self.box is not None and len(self.box) != self.dimension:
            raise LandscapeError(f"landscape {self.name!r}: box must give one range per dimension")

    def for_rule(self, rule, name: str) -> Landscape:
        """This landscape with its surrogate stepping with ``rule`` named ``name``
        (``with_surrogate_rule``), its registry tags and ``rebuild`` kept; itself when its
        surrogate takes no rule or already takes that one."""
        if self.with_surrogate_rule is None or self.constants.get("simulator_rule") == name:
            return self
        made = self.with_surrogate_rule(rule, name)
        return dataclasses.replace(made, tags=self.tags | made.tags, rebuild=self.rebuild)

    def fitness(self, thetas: Any, key: Any = None) -> Any:
        """Fitness of a batch ``thetas[..., n]``, shape ``[...]``; higher is better."""
        shape = np.shape(thetas)
        if not shape or shape[-1] != self.dimension:
            raise LandscapeError(
                f"landscape {self.name!r} takes parameters of shape (..., {self.dimension}), "
                f"got {shape}"
            )
        if not self.deterministic and key is None:
            raise LandscapeError(f"landscape {self.name!r} is stochastic: pass a random key")
        return self.fitness_fn(thetas, key)

    def fitness_per_point(self, thetas: Any, keys: Any) -> np.ndarray:
        """Fitness (P,) of ``thetas`` (P, n), point p evaluated with its own key ``keys[p]`` (P
        typed JAX keys, or their data (P, words)), so that what it scores does not depend on the
        other points of the call: a robustness study keys perturbation i's evaluation r alike in
        every run and batch (common random numbers). A deterministic landscape ignores the keys;
        a pure-JAX one is vmapped over (point, key); a ``KeyedPerPoint`` task does it itself;
        any other landscape is called once per point, with that point alone."""
        thetas = np.asarray(thetas, dtype=float)
        if thetas.ndim != 2 or thetas.shape[1] != self.dimension:
            raise LandscapeError(f"landscape {self.name!r}: fitness_per_point takes (P, {self.dimension}) "
                                 f"parameters, got {thetas.shape}")
        if self.deterministic:
            return np.asarray(self.fitness(thetas, None), dtype=float).reshape(len(thetas))
        import jax

        from sigmascope.util.keys import is_prng_key

        typed = keys if is_prng_key(keys) else jax.random.wrap_key_data(np.asarray(keys, dtype=np.uint32))
        if len(typed) != len(thetas):
            raise LandscapeError(f"landscape {self.name!r}: {len(thetas)} points need {len(thetas)} keys, "
                                 f"got {len(typed)}")
        if self.pure_jax:
            return np.asarray(jax.vmap(self.fitness_fn)(thetas, typed), dtype=float)
        if isinstance(self.task, KeyedPerPoint):
            return np.asarray(self.task.fitness_per_key(thetas, typed), dtype=float)
        return np.array([float(np.asarray(self.fitness(theta[None], key)).reshape(-1)[0])
                         for theta, key in zip(thetas, typed)])

    @property
    def stateful(self) -> bool:
        return isinstance(self.task, Stateful)

    @property
    def replayable(self) -> bool:
        return isinstance(self.task, Replayable)

    def state(self) -> dict | None:
        """The landscape's evolving state (JSON), None when it has none."""
        return self.task.state() if self.stateful else None

    def load_state(self, state: dict | None) -> None:
        """Continue from ``state`` (what ``state()`` returned), e.g. when a run resumes."""
        if state is None:
            return
        if not self.stateful:
            raise LandscapeError(f"landscape {self.name!r} keeps no state to restore")
        self.task.load_state(state)

    def parts(self) -> Parts:
        """How to evaluate a batch in parts (see ``Parts``). A deterministic landscape with no
        state of its own is evaluated part by part as it is whole."""
        if isinstance(self.task, EvaluatedInParts):
            return self.task.parts()
        if not self.deterministic or self.stateful:
            raise LandscapeError(f"landscape {self.name!r} is stochastic or stateful and cannot be evaluated in parts")
        fitness = self.fitness_fn

        def evaluate(context, thetas, first):
            return np.asarray(fitness(thetas, None), dtype=float), None

        return Parts(begin=lambda key, size: None, evaluate=evaluate, finish=lambda context, extras: None)

    def frozen(self, state: dict | None) -> Landscape:
        """This landscape fixed at ``state`` (a run record's ``landscape_state``); a stateless
        landscape, or no state, returns itself."""
        if state is None or not self.stateful:
            return self
        # What made it, made it frozen too: a record of a study of it names the same reference.
        return dataclasses.replace(self.task.frozen(state), reference=self.reference)

    def rollout(self, theta, seed: int = 0, world=None) -> dict:
        """One recorded episode of ``theta`` (a MuJoCo task's), for viewers: ``model`` (the
        MjModel, whose geoms draw the bodies), ``body_names`` [B], ``dt`` (s per step),
        ``xpos`` (T, B, 3) in m and ``xquat`` (T, B, 4) as (w, x, y, z), each body's pose after
        every step (row 0: the start), and ``reward`` (T - 1,) of each step. ``world``: the
        episode in another world (``mujoco.dynamics.World``), for tasks that have one."""
        if not self.replayable:
            raise LandscapeError(f"landscape {self.name!r} has no episodes to replay")
        theta = np.asarray(theta, dtype=float)
        if theta.shape != (self.dimension,):
            raise LandscapeError(f"landscape {self.name!r} replays one parameter vector of {self.dimension} values")
        if world is None:
            return self.task.replay(theta, int(seed))
        if not hasattr(self.task, "world_returns"):
            raise LandscapeError(f"landscape {self.name!r} has no world to perturb")
        return self.task.replay(theta, int(seed), world)

    @property
    def has_surrogate(self) -> bool:
        return self.surrogate is not None or self.surrogate_gradient_fn is not None

    def surrogate_gradient(self, theta: Any, key: Any = None) -> Any:
        """A surrogate of the fitness gradient at ``theta`` (ascent direction, since fitness
        is maximized); ``key`` feeds oracles that add noise."""
        if self.surrogate_gradient_fn is not None:
            return self.surrogate_gradient_fn(theta, key)
        if self.surrogate is None:
            raise LandscapeError(f"landscape {self.name!r} offers no surrogate")
        import jax

        return jax.grad(self.surrogate)(theta)

    def grid(self, resolution: int = 400):
        """``(xs, ys, fitness[y, x])`` on a ``resolution`` x ``resolution`` grid over the
        plotting box of a 2-D landscape (stochastic ones: one fixed draw), for pictures."""
        if self.dimension != 2 or self.box is None:
            raise LandscapeError(f"{self.name!r} is not a 2-D landscape with a plotting box")
        (x0, x1), (y0, y1) = self.box
        xs, ys = np.linspace(x0, x1, resolution), np.linspace(y0, y1, resolution)
        points = np.stack(np.meshgrid(xs, ys), axis=-1)
        import jax

        key = jax.random.key(0)
        if self.pure_jax:  # one compiled call instead of many small eager ones
            return xs, ys, np.asarray(jax.jit(self.fitness_fn)(points, key))
        return xs, ys, np.asarray(self.fitness(points, key))

    def config(self) -> dict[str, Any]:
        """What a run record stores to say which landscape it ran on."""
        return {
            "name": self.name,
            "dimension": self.dimension,
            "start": list(self.start),
            "box": [list(b) for b in self.box] if self.box is not None else None,
            "deterministic": self.deterministic,
            "tags": sorted(self.tags),
            "constants": dict(self.constants),
            **({"reference": dict(self.reference)} if self.reference is not None else {}),
        }
