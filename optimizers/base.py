"""The optimizer contract, and the template every algorithm fills in.

An optimizer is a frozen description (its hyperparameters) plus an explicit ``State``:

    state = opt.init(theta0, seed)
    candidates, state = opt.ask(state)            # (P, n) parameters to evaluate
    state, info = opt.tell(state, candidates, fitness)   # fitness (P,), to be MAXIMIZED

All three are pure JAX functions of their arguments, so the same code runs one evaluation at
a time (a robot, a notebook) or fused under ``jax.jit`` + ``lax.scan`` + ``vmap``.

The template, in the spirit of evosax's ``_init``/``_ask``/``_tell``: an algorithm declares its
hyperparameters (``hyperparameter(default, help, swept=..., check=...)``: declarations.py) and
writes at most four methods, each a pure function of the state's pieces:

- ``population_size_for(dimension)``: candidates per ask; by default its ``population_size``;
- ``start(theta, values)``: its initial memory, what it keeps across iterations (default none);
- ``sample(state, key, guide)``: ``(candidates, pending)``, pending being what tell needs of
  this ask, and the new memory as a third element where asking changes it (Guided-ES's buffer);
- ``direction(state, candidates, fitness, finite)``: the ascent direction the base's update rule
  follows, and the new memory as a second element where telling changes it; or, for an
  algorithm that follows no gradient (``uses_update_rule = False``: the GA),
  ``evolve(state, candidates, fitness, finite)``: ``(mean, memory)``.

The base does the rest once: ``init`` (the state; its pending is zeros of the shapes ``sample``
returns, so a fused run's state has one structure from the first iteration), ``ask`` (the
guide's checks, counter-based keys), ``tell`` (validation, the non-finite policy below, the
optax update, counters, best tracking and ``Info``: ``tallied``), the declared checks, and
``sigma_of`` (a swept ``sigma``, else 0). ``fitness`` reaches ``direction`` and ``evolve``
cleaned; ``finite`` says which values were finite.

An optimizer with termination criteria of its own (CMA-ES: pycma's ``es.stop()``) also says when
a run is over: ``opt.stopped(state)`` is None to go on, or the criteria that fired. The ask/tell
driver asks after every tell and ends the run there, with its record (``Optimizer.stopped``).

Non-finite fitness policy (documented in docs/optimizers.md): a NaN or infinite fitness (+inf
included: it nearly always signals an overflow, not a miracle) is replaced by the worst finite
fitness of the same population, so it ranks last and pulls nothing towards itself; the count
is reported in ``Info.nonfinite``. When no fitness in a population is finite the mean, the
update rule's state and the best are left unchanged and ``Info.skipped`` is true. NaN never
reaches the mean. The memory an algorithm returns is kept as it returns it: with ``finite`` all
false it says what such a population means for it (ASEBO keeps its buffer; DGS-ES, whose points
would be asked again, redraws its directions as for any stalled gradient). An algorithm that
asks for no candidates (a step on the guide alone) moves when its direction is usable: finite
and not zero.

Hyperparameters declared ``swept=True`` live in the state, not in the description, so a fused
run can vmap over them: ``opt.init(theta0, seed, sigma=s)`` overrides the description's value.
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar

import jax
import jax.numpy as jnp

from sigmascope.optimizers import declarations, updates
from sigmascope.optimizers.declarations import (
    OptimizerError,
    check_nonnegative,
    check_positive,
    hyperparameter,
    integer,
    is_traced,
    population,
    within,
)
from sigmascope.optimizers.state import Info, NoParams, State, cleaned, tallied, usable, where_tree
from sigmascope.util.keys import is_prng_key

# What an algorithm's module imports: the base, its declarations and the state's helpers.
__all__ = ["Info", "Optimizer", "OptimizerError", "State", "check_nonnegative", "check_positive", "cleaned",
           "hyperparameter", "integer", "is_traced", "population", "tallied", "usable", "where_tree", "within"]

UPDATE_RULE_SWEPT = ("learning_rate", "momentum")  # swept values that live in the optax state
UPDATE_RULE_FIELDS = (*UPDATE_RULE_SWEPT, "update")  # meaningless where uses_update_rule is False


@dataclasses.dataclass(frozen=True)
class Optimizer:
    """Shared base: subclasses are frozen dataclasses of hyperparameters."""

    name: ClassVar[str]
    description: ClassVar[str]
    # Hyperparameters that live in the state (and can be vmapped by a fused run): the update
    # rule's (in its optax state) and the algorithm's own, its ``Params``. Both are made from the
    # declarations (``swept=True``) when the subclass is; Params' fields are in alphabetical order.
    swept: ClassVar[tuple[str, ...]] = UPDATE_RULE_SWEPT
    Params: ClassVar[type] = NoParams
    # Whether ask consumes a surrogate gradient (Guided-ES does).
    uses_surrogate: ClassVar[bool] = False
    # Whether learning_rate, momentum and update mean anything (not for the GA): direction or evolve.
    uses_update_rule: ClassVar[bool] = True
    # Whether ask and tell are pure JAX (CMA-ES wraps pycma and is not): fused runs need it.
    jittable: ClassVar[bool] = True

    learning_rate: float = hyperparameter(0.01, "step size of the update rule", swept=True, check=check_positive)
    momentum: float = hyperparameter(0.0, "heavy-ball momentum of the sgd rule, in [0, 1)", swept=True,
                                     check=within(0.0, 1.0, high_open=True))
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
        if "swept" not in cls.__dict__:  # from the declarations (a class may still list them itself)
            cls.swept = declarations.swept_names(cls, declarations.declared(cls), UPDATE_RULE_SWEPT)
        own = [name for name in cls.swept if name not in UPDATE_RULE_SWEPT]
        if "Params" not in cls.__dict__:
            cls.Params = declarations.params_type(cls, tuple(own))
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
        unused = () if self.uses_update_rule else UPDATE_RULE_FIELDS
        for name, (choices, check) in declarations.checks(type(self)).items():
            if name in unused or name in self.swept:
                continue
            value = getattr(self, name)
            if choices and value not in choices:
                raise OptimizerError(f"unknown {name} {value!r}; valid: {', '.join(choices)}")
            if check is not None:
                check(name, value)
        self.check_hyperparameters({k: getattr(self, k) for k in self.swept})

    # -- what an algorithm writes (at most four) -----------------------------------------------

    def population_size_for(self, dimension: int) -> int:
        """Candidates per ask for parameters of this dimension: the ``population_size`` an
        algorithm declares (``declarations.population``), unless it says otherwise."""
        size = getattr(self, "population_size", None)
        if size is None:
            raise NotImplementedError(f"{type(self).__name__} declares no population_size: "
                                      "write population_size_for(dimension)")
        return size

    def start(self, theta, values: dict[str, Any]):
        """The initial memory, what the algorithm keeps across iterations; ``values`` are this
        run's swept hyperparameters (e.g. DGS-ES's radii start at its swept ``radius``)."""
        return ()

    def sample(self, state: State, key, guide):
        """``(candidates (P, n), pending)``, or ``(candidates, pending, memory)`` where asking
        changes the memory. ``key`` is this iteration's (``fold_in(state.key, iteration)``);
        ``guide`` the surrogate gradient (n,) for an algorithm that ``uses_surrogate``, else None."""
        raise NotImplementedError

    def direction(self, state: State, candidates, fitness, finite):
        """Estimate of the fitness gradient (n,) from the cleaned ``fitness`` (P,), or
        ``(direction, memory)`` where telling changes the memory. The update rule follows it."""
        raise NotImplementedError

    def evolve(self, state: State, candidates, fitness, finite):
        """``(mean, memory)`` after this population, for an algorithm that follows no gradient
        (``uses_update_rule = False``); the base keeps the mean when no fitness is finite."""
        raise NotImplementedError

    # -- what some algorithms refine -------------------------------------------------------------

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
        """The search distribution's spread, for run records: a swept ``sigma`` (parameter
        units), 0 where there is none."""
        if "sigma" in self.Params._fields:
            return state.params.sigma
        return jnp.zeros((), state.mean.dtype)

    @classmethod
    def coordinate_sigma(cls, sigma, dimension: int):
        """The per-coordinate standard deviation of the isotropic Gaussian that stands for the
        search distribution of recorded spread ``sigma``: OpenAI-ES's own distribution, and
        an isotropic stand-in for the others (robustness studies sample it afresh)."""
        return sigma

    def check_hyperparameters(self, values: dict[str, Any]) -> None:
        """Raise ``OptimizerError`` for swept values that cannot work, by their declared checks
        (which skip traced values); an algorithm adds checks across values here."""
        declared = declarations.checks(type(self))
        for name, value in values.items():
            check = declared[name][1] if name in declared else None
            if check is not None:
                check(name, value)
        momentum = values.get("momentum")
        if momentum is not None and not is_traced(momentum):
            if self.update not in updates.WITH_MOMENTUM and float(momentum):
                raise OptimizerError("momentum applies to the sgd and momentum update rules only")
            if self.update == "momentum" and not float(momentum):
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
        state = State(
            mean=theta,
            key=key,
            params=params,
            update_state=update_state,
            pending=(),
            memory=self.start(theta, values),
            iteration=jnp.zeros((), jnp.int32),
            evaluations=jnp.zeros((), jnp.int32),
            best_theta=theta,
            best_fitness=jnp.array(-jnp.inf, dtype=theta.dtype),
        )
        # Zeros of the shapes an ask leaves: the state has one structure before and after asks,
        # as lax.scan's carry must. eval_shape only traces sample; it computes nothing.
        guide = jnp.zeros_like(theta) if self.uses_surrogate else None
        shapes = jax.eval_shape(lambda s: self._sampled(s, guide)[1], state)
        return state._replace(pending=jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype), shapes))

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
        candidates, pending, memory = self._sampled(state, surrogate_grad)
        return candidates, state._replace(pending=pending, memory=memory)

    def _sampled(self, state: State, guide):
        """``sample``'s candidates, pending and memory (the state's, when it returns none)."""
        # Counter-based randomness: iteration t draws from fold_in(key, t) (or, for the
        # noise-table ES, from a hash of the key and t), so a run can be replayed or resumed
        # from any iteration. Where it goes unused, XLA drops the fold_in.
        sampled = self.sample(state, jax.random.fold_in(state.key, state.iteration), guide)
        return sampled if len(sampled) == 3 else (*sampled, state.memory)

    def tell(self, state: State, candidates, fitness) -> tuple[State, Info]:
        """Update from the fitness (to be maximized) of the candidates of the last ask."""
        candidates, fitness = self._validated(state, candidates, fitness)
        finite = jnp.isfinite(fitness)
        clean = cleaned(fitness, finite)
        if not self.uses_update_rule:
            mean, memory = self.evolve(state, candidates, clean, finite)
            moved = jnp.any(finite)
            state, info = tallied(state, candidates, fitness, jnp.zeros((), state.mean.dtype), moved)
            return state._replace(mean=jnp.where(moved, mean, state.mean), memory=memory), info
        told = self.direction(state, candidates, clean, finite)
        direction, memory = told if isinstance(told, tuple) else (told, state.memory)
        # Without candidates nothing is ranked: a step on the guide alone moves when it is usable.
        moved = jnp.any(finite) if fitness.shape[0] else usable(direction)
        direction = jnp.where(moved, direction, 0.0)
        rule = updates.make_rule(self.update, self.layers)
        step, update_state = rule.update(-direction, state.update_state, state.mean)
        mean, update_state = where_tree(moved, (state.mean + step, update_state), (state.mean, state.update_state))
        state, info = tallied(state, candidates, fitness, jnp.linalg.norm(direction), moved)
        return state._replace(mean=mean, update_state=update_state, memory=memory), info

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

    def _as_parameters(self, theta0, values):
        """``theta0`` as a float vector; ``values`` are this run's swept hyperparameters."""
        theta = jnp.asarray(theta0)
        if not jnp.issubdtype(theta.dtype, jnp.floating):
            theta = theta.astype(jnp.result_type(float))
        if theta.ndim != 1 or theta.shape[0] == 0:
            raise OptimizerError(f"theta0 must be a non-empty vector, got shape {theta.shape}")
        return theta
