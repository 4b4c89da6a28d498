"""The optimizer contract, and the work every algorithm shares.

An optimizer is a frozen description (its hyperparameters) plus an explicit ``State``:

    state = opt.init(theta0, seed)
    candidates, state = opt.ask(state)            # (P, n) parameters to evaluate
    state, info = opt.tell(state, candidates, fitness)   # fitness (P,), to be MAXIMIZED

All three are pure JAX functions of their arguments, so the same code runs one evaluation at
a time (a robot, a notebook) or fused under ``jax.jit`` + ``lax.scan`` + ``vmap``.

The base class does what every algorithm needs and writes it once: hyperparameter checks,
the non-finite-fitness policy, the optax update, evaluation counters and best
tracking. An algorithm writes only ``_ask`` and ``_ascent_direction``.

An optimizer with termination criteria of its own (CMA-ES: pycma's ``es.stop()``) also says when
a run is over: ``opt.stopped(state)`` is None to go on, or the criteria that fired. The ask/tell
driver asks after every tell and ends the run there, with its record (``Optimizer.stopped``).

Non-finite fitness policy (documented in docs/optimizers.md): a NaN or infinite fitness (+inf
included: it nearly always signals an overflow, not a miracle) is replaced by the worst finite
fitness of the same population, so it ranks last and pulls nothing towards itself; the count
is reported in ``Info.nonfinite``. When no fitness in a population is finite the mean, the
update rule's state and the best are left unchanged and ``Info.skipped`` is true. NaN never
reaches the mean.

Hyperparameters named in ``swept`` live in the state, not in the description, so a fused run
can vmap over them: ``opt.init(theta0, seed, sigma=s)`` overrides the description's value.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, ClassVar, NamedTuple

import jax
import jax.numpy as jnp

from sigmascope.optimizers import updates
from sigmascope.optimizers.shaping import tree_sum
from sigmascope.util.keys import is_prng_key

UPDATE_RULE_SWEPT = ("learning_rate", "momentum")  # swept values that live in the optax state


class OptimizerError(ValueError):
    """A hyperparameter or call that cannot work; the message says what would."""


class NoParams(NamedTuple):
    """An algorithm without swept hyperparameters beyond the update rule's."""


class State(NamedTuple):
    """One state type for every algorithm; what differs is typed by the algorithm that owns it:
    ``params`` is an instance of its ``Params`` (a NamedTuple), ``pending`` and ``memory`` of
    the types its ``_ask`` and ``_initial_memory`` return (e.g. ``ga.Parents``,
    ``dgs_es.DirectionalMemory``). Everything is a pytree of arrays, so a fused run vmaps it."""

    mean: Any  # (n,) the current parameters: the search distribution's mean
    key: Any  # the run's PRNG key: iteration t draws from fold_in(key, t), or hashes (key, t)
    params: Any  # the algorithm's Params: swept hyperparameters other than the update rule's
    update_state: Any  # optax state; holds learning_rate (and momentum) as injected values
    pending: Any  # what ask leaves for tell (e.g. the noise of the candidates)
    memory: Any  # what an algorithm keeps across iterations (e.g. Guided-ES's gradients)
    iteration: Any  # completed tells
    evaluations: Any  # fitness evaluations consumed so far
    best_theta: Any  # best candidate seen (finite fitness only)
    best_fitness: Any


class Info(NamedTuple):
    expected_fitness: Any  # mean of the population's finite fitness values
    best_fitness: Any  # best finite fitness of this population (-inf if none)
    nonfinite: Any  # how many fitness values were NaN or infinite
    gradient_norm: Any  # norm of the ascent direction used
    skipped: Any  # True when no fitness was finite and nothing moved


def is_traced(value: Any) -> bool:
    return isinstance(value, jax.core.Tracer)


def check_positive(name: str, value: Any) -> None:
    if is_traced(value):
        return
    v = float(value)
    if not math.isfinite(v) or v <= 0:
        raise OptimizerError(f"{name} must be a finite number > 0, got {value!r}")


def check_nonnegative(name: str, value: Any) -> None:
    if is_traced(value):
        return
    v = float(value)
    if not math.isfinite(v) or v < 0:
        raise OptimizerError(f"{name} must be a finite number >= 0, got {value!r}")


def check_momentum(value: Any) -> None:
    if is_traced(value):
        return
    v = float(value)
    if not math.isfinite(v) or not 0 <= v < 1:
        raise OptimizerError(f"momentum must lie in [0, 1), got {value!r}")


def hyperparameter(default, help: str, flag: str | None = None, choices: tuple[str, ...] | None = None,
                   command_line: bool = True):
    """A hyperparameter of an optimizer: its default, what it means (with its units), and how the
    command line sets it: ``--name-with-dashes`` unless ``flag``, a choice among ``choices`` for
    a string, a switch for a bool; ``command_line=False`` keeps it to the Python API. The
    ``sigmascope run`` flags are generated from these declarations (``commands.run``), so a new
    algorithm's hyperparameters need no hand-written flag."""
    return dataclasses.field(default=default, metadata={"help": help, "flag": flag, "choices": choices,
                                                        "command_line": command_line})


@dataclasses.dataclass(frozen=True)
class Optimizer:
    """Shared base: subclasses are frozen dataclasses of hyperparameters."""

    name: ClassVar[str]
    description: ClassVar[str]
    # Hyperparameters that live in the state (and can be vmapped by a fused run): the update
    # rule's (in its optax state) and the algorithm's own, its ``Params``. Params' fields are in
    # alphabetical order: the order a dict of them flattened in, which checkpoints keep.
    swept: ClassVar[tuple[str, ...]] = ("learning_rate", "momentum")
    Params: ClassVar[type] = NoParams
    # Whether ask consumes a surrogate gradient (Guided-ES does).
    uses_surrogate: ClassVar[bool] = False
    # Whether learning_rate, momentum and update mean anything (not for the GA).
    uses_update_rule: ClassVar[bool] = True
    # Whether ask and tell are pure JAX (CMA-ES wraps pycma and is not): fused runs need it.
    jittable: ClassVar[bool] = True

    learning_rate: float = hyperparameter(0.01, "step size of the update rule")
    momentum: float = hyperparameter(0.0, "heavy-ball momentum of the sgd rule, in [0, 1)")
    update: str = hyperparameter("sgd", "update rule", choices=updates.UPDATE_RULES)
    # Parameters per layer, in vector order, for the per-layer rule (Fromage, Bernstein et al.
    # 2020); None: one layer. The runners fill it from the landscape's ``constants["layers"]``.
    layers: tuple[int, ...] | None = hyperparameter(None, "parameters per layer", command_line=False)

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        # A built-in optimizer's description lives in the registry's catalog, which the command
        # line reads without importing JAX; a user's own subclass sets its own.
        from sigmascope.optimizers.registry import CATALOG

        if "description" not in cls.__dict__ and cls.__dict__.get("name") in CATALOG:
            cls.description = CATALOG[cls.name][2]
        own = [name for name in cls.swept if name not in UPDATE_RULE_SWEPT]
        if list(cls.Params._fields) != sorted(own):
            raise TypeError(f"{cls.__name__}.Params must have the fields {sorted(own)} in this order")

    def __post_init__(self) -> None:
        if self.update not in updates.UPDATE_RULES:
            raise OptimizerError(
                f"unknown update rule {self.update!r}; valid: {', '.join(updates.UPDATE_RULES)}"
            )
        if self.layers is not None:
            if self.update != "fromage":
                raise OptimizerError("layers apply to the fromage update rule only")
            if not all(isinstance(size, int) and size > 0 for size in self.layers):
                raise OptimizerError(f"layers must be positive parameter counts, got {self.layers!r}")
            object.__setattr__(self, "layers", tuple(self.layers))
        self.check_hyperparameters({k: getattr(self, k) for k in self.swept})

    # -- what subclasses provide -------------------------------------------------------------

    def population_size_for(self, dimension: int) -> int:
        """Candidates per ask for parameters of this dimension."""
        raise NotImplementedError

    def _ask(self, state: State, key, surrogate_grad) -> tuple[Any, Any]:
        """(candidates (P, n), pending) for this iteration."""
        raise NotImplementedError

    def _ascent_direction(self, state: State, candidates, fitness, finite):
        """Estimate of the fitness gradient (n,) from finite-cleaned ``fitness`` (P,)."""
        raise NotImplementedError

    def _initial_pending(self, theta, dimension: int):
        raise NotImplementedError

    def _initial_memory(self, theta, values: dict[str, Any]):
        """What the algorithm keeps across iterations; ``values`` are this run's swept ones."""
        return ()

    def _remember(self, state: State, surrogate_grad):
        """The memory for this iteration, before sampling (Guided-ES stores the gradient)."""
        return state.memory

    def noise_draws(self, state: State):
        """For candidates that are slices of the shared noise table (OpenES): (starts, signs) of
        the last ask's, which a Ray worker turns back into them. None: send the candidates."""
        return None

    def stopped(self, state: State) -> dict[str, Any] | None:
        """Whether the algorithm's own termination criteria end the run after the tells ``state``
        has seen: None to go on, or the criteria that fired, by name, with their thresholds as
        plain JSON values (CMA-ES: pycma's ``es.stop()``, e.g. ``{"tolfun": 1e-11}``).

        The ask/tell driver (``optimizers.loop.run``) asks after every tell but the last one of
        the budget. When it is not None the run ends as at its budget: the next step only
        measures the final mean, the record holds the iterations run (the optimizer section's
        ``iterations`` stays the budget asked for), and its ``run["stopped"]`` is this dict.
        The fused driver never asks (it traces a fixed number of iterations), so only an
        optimizer that is not ``jittable`` may stop this way; the default never stops."""
        return None

    def sigma_of(self, state: State):
        """The search distribution's spread, for run records (0 where there is none)."""
        return jnp.zeros((), state.mean.dtype)

    @classmethod
    def coordinate_sigma(cls, sigma, dimension: int):
        """The per-coordinate standard deviation of the isotropic Gaussian that stands for the
        search distribution of recorded spread ``sigma``: OpenAI-ES's own distribution, and
        an isotropic stand-in for the others (robustness studies sample it afresh)."""
        return sigma

    def check_hyperparameters(self, values: dict[str, Any]) -> None:
        """Raise ``OptimizerError`` for values that cannot work (skips traced values)."""
        if "learning_rate" in values:
            check_positive("learning_rate", values["learning_rate"])
        if "momentum" in values:
            check_momentum(values["momentum"])
            if not is_traced(values["momentum"]):
                if self.update not in updates.WITH_MOMENTUM and float(values["momentum"]):
                    raise OptimizerError("momentum applies to the sgd and momentum update rules only")
                if self.update == "momentum" and not float(values["momentum"]):
                    raise OptimizerError("the momentum update rule needs a momentum > 0 (e.g. 0.9)")

    def parameter_dtype(self, dtype, epsilons=()):
        """The precision runs of this optimizer need, given the one asked for."""
        return dtype

    # -- the contract ------------------------------------------------------------------------

    def config(self) -> dict[str, Any]:
        """All hyperparameters, by name, for run records (None where one does not apply)."""
        config = {"name": self.name, **dataclasses.asdict(self)}
        if config["layers"] is not None:
            config["layers"] = list(config["layers"])
        if not self.uses_update_rule:
            config.update(learning_rate=None, momentum=None, update=None)
        return config

    def for_landscape(self, landscape) -> Optimizer:
        """This optimizer as it runs on ``landscape``: a per-layer rule (Fromage) without layers
        of its own takes the ones the landscape names (``constants["layers"]``)."""
        layers = landscape.constants.get("layers")
        if self.uses_update_rule and self.update == "fromage" and self.layers is None and layers:
            return dataclasses.replace(self, layers=tuple(int(size) for size in layers))
        return self

    def check_overrides(self, overrides) -> None:
        """Raise unless every name in ``overrides`` is a swept hyperparameter."""
        unknown = sorted(set(overrides) - set(self.swept))
        if unknown:
            raise OptimizerError(
                f"{self.name} cannot override {', '.join(unknown)} per run; "
                f"it can: {', '.join(self.swept)}"
            )

    def init(self, theta0, seed, **overrides) -> State:
        """Fresh state at ``theta0`` with PRNG ``seed`` (an int or a JAX key)."""
        self.check_overrides(overrides)
        values = {k: overrides.get(k, getattr(self, k)) for k in self.swept}
        self.check_hyperparameters(values)
        theta = self._as_parameters(theta0, values)
        key = seed if is_prng_key(seed) else jax.random.key(seed)
        rule = updates.make_rule(self.update, self.layers)
        update_state = updates.init(rule, theta, **{k: v for k, v in values.items() if k in UPDATE_RULE_SWEPT})
        params = self.Params(**{k: jnp.asarray(v, dtype=theta.dtype) for k, v in values.items()
                                if k not in UPDATE_RULE_SWEPT})
        return State(
            mean=theta,
            key=key,
            params=params,
            update_state=update_state,
            pending=self._initial_pending(theta, theta.shape[0]),
            memory=self._initial_memory(theta, values),
            iteration=jnp.zeros((), jnp.int32),
            evaluations=jnp.zeros((), jnp.int32),
            best_theta=theta,
            best_fitness=jnp.array(-jnp.inf, dtype=theta.dtype),
        )

    def ask(self, state: State, surrogate_grad=None) -> tuple[Any, State]:
        """Candidates (P, n) to evaluate next, and the state that remembers them."""
        if surrogate_grad is not None and not self.uses_surrogate:
            raise OptimizerError(f"{self.name} does not use a surrogate gradient")
        if surrogate_grad is None and self.uses_surrogate:
            raise OptimizerError(f"{self.name} needs a surrogate gradient: ask(state, surrogate_grad)")
        if surrogate_grad is not None:
            surrogate_grad = jnp.asarray(surrogate_grad, state.mean.dtype)
            if surrogate_grad.shape != state.mean.shape:
                raise OptimizerError(
                    f"the surrogate gradient must have shape {state.mean.shape}, got {surrogate_grad.shape}"
                )
        state = state._replace(memory=self._remember(state, surrogate_grad))
        # Counter-based randomness: iteration t draws from fold_in(key, t) (or, for the
        # noise-table ES, from a hash of the key and t), so a run can be replayed or resumed
        # from any iteration. Where it goes unused, XLA drops the fold_in.
        sample_key = jax.random.fold_in(state.key, state.iteration)
        candidates, pending = self._ask(state, sample_key, surrogate_grad)
        return candidates, state._replace(pending=pending)

    def tell(self, state: State, candidates, fitness) -> tuple[State, Info]:
        """Update from the fitness (to be maximized) of the candidates of the last ask."""
        candidates, fitness = self._validated(state, candidates, fitness)
        finite = jnp.isfinite(fitness)
        any_finite = jnp.any(finite)
        worst = jnp.min(jnp.where(finite, fitness, jnp.inf))
        clean = jnp.where(finite, fitness, worst)

        direction = self._ascent_direction(state, candidates, clean, finite)
        direction = jnp.where(any_finite, direction, 0.0)

        rule = updates.make_rule(self.update, self.layers)
        step, update_state = rule.update(-direction, state.update_state, state.mean)
        mean, update_state = where_tree(any_finite, (state.mean + step, update_state), (state.mean, state.update_state))
        state, info = tallied(state, candidates, fitness, jnp.linalg.norm(direction))
        return state._replace(mean=mean, update_state=update_state), info

    def _validated(self, state: State, candidates, fitness):
        """Candidates and fitness as arrays of the state's dtype, of the shapes ask promised."""
        candidates = jnp.asarray(candidates, state.mean.dtype)
        fitness = jnp.asarray(fitness, state.mean.dtype)
        size = self.population_size_for(state.mean.shape[0])
        if candidates.shape != (size, state.mean.shape[0]) or fitness.shape != (size,):
            raise OptimizerError(
                f"{self.name} expects candidates of shape {(size, state.mean.shape[0])} and "
                f"fitness of shape {(size,)}, got {candidates.shape} and {fitness.shape}"
            )
        return candidates, fitness

    # -- helpers -----------------------------------------------------------------------------

    def _as_parameters(self, theta0, values):
        """``theta0`` as a float vector; ``values`` are this run's swept hyperparameters."""
        theta = jnp.asarray(theta0)
        if not jnp.issubdtype(theta.dtype, jnp.floating):
            theta = theta.astype(jnp.result_type(float))
        if theta.ndim != 1 or theta.shape[0] == 0:
            raise OptimizerError(f"theta0 must be a non-empty vector, got shape {theta.shape}")
        return theta


def where_tree(condition, new, old):
    """``new`` where ``condition`` holds, else ``old``, leaf by leaf of two pytrees of one shape:
    how a tell that must not move (no finite fitness, an unusable direction) keeps its state."""
    return jax.tree_util.tree_map(lambda a, b: jnp.where(condition, a, b), new, old)


def tallied(state: State, candidates, fitness, gradient_norm) -> tuple[State, Info]:
    """What every tell records, whatever its update: counters, the best finite candidate seen,
    and the population's Info (its expected fitness is the mean of the finite values)."""
    finite = jnp.isfinite(fitness)
    any_finite = jnp.any(finite)
    ranked = jnp.where(finite, fitness, -jnp.inf)
    best_index = jnp.argmax(ranked)  # the first of equals
    improved = ranked[best_index] > state.best_fitness
    count = jnp.sum(finite)
    info = Info(
        expected_fitness=tree_sum(jnp.where(finite, fitness, 0.0)) / jnp.maximum(count, 1)
        + jnp.where(any_finite, 0.0, jnp.nan),
        best_fitness=ranked[best_index],
        nonfinite=fitness.shape[0] - count,
        gradient_norm=gradient_norm,
        skipped=~any_finite,
    )
    state = state._replace(
        iteration=state.iteration + 1,
        evaluations=state.evaluations + fitness.shape[0],
        best_theta=jnp.where(improved, candidates[best_index], state.best_theta),
        best_fitness=jnp.where(improved, ranked[best_index], state.best_fitness),
    )
    return state, info
