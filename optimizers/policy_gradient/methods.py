"""TRPO and PPO as ``sigmascope run`` methods: their settings (``TRPOSettings``, ``PPOSettings``:
OpenAI baselines' MuJoCo defaults, declared as the evolution strategies' hyperparameters are)
plus the number of parallel environments, checked when made, and what the drivers and the run
record read of a method (``name``, ``config``, ``population_size_for``, ``for_landscape``).

They are registered beside the evolution strategies (``optimizers.registry``), so that
``sigmascope list`` and ``run --help`` show them, and ``orchestration`` routes a run of one to
the policy-gradient driver (``policy_gradient.train``) instead of the ask/tell or fused one.
Unlike an ``Optimizer`` they have no ask/tell interface: an update needs a batch of transitions
collected by the policy itself, not the fitness of candidates.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, ClassVar

from sigmascope.optimizers.base import OptimizerError, hyperparameter
from sigmascope.optimizers.policy_gradient.ppo import PPOSettings
from sigmascope.optimizers.policy_gradient.trpo import TRPOSettings

ENVIRONMENTS = 8  # parallel environments of a batch (baselines runs one per MPI worker)
# Settings that may be 0; every other number must be > 0.
MAY_BE_ZERO = ("entcoeff", "ent_coef")
AT_MOST_ONE = ("gamma", "lam")  # fractions in (0, 1]


class PolicyGradient:
    """What the drivers read of a policy-gradient method (mixed into TRPO and PPO)."""

    name: ClassVar[str]
    description: ClassVar[str]
    uses_update_rule: ClassVar[bool] = False  # no learning_rate/momentum/update flags (commands.hyperparameters)
    uses_surrogate: ClassVar[bool] = False
    jittable: ClassVar[bool] = False  # never fused: it collects its own batches
    batch_field: ClassVar[str]  # the setting that says how many transitions an update takes

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        from sigmascope.optimizers.registry import CATALOG

        if "description" not in cls.__dict__ and cls.__dict__.get("name") in CATALOG:
            cls.description = CATALOG[cls.name][2]

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            _check(field.name, getattr(self, field.name), str(field.type).replace(" ", ""))
        if self.steps_per_environment * self.environments < getattr(self, "vf_batch_size", 1):
            raise OptimizerError(f"{self.name}'s batch of {self.steps_per_environment * self.environments} "
                                 f"transitions is smaller than its value minibatch ({self.vf_batch_size})")
        if self.steps_per_environment * self.environments % getattr(self, "nminibatches", 1):
            raise OptimizerError(f"{self.name}'s batch of {self.steps_per_environment * self.environments} "
                                 f"transitions does not split into {self.nminibatches} minibatches")

    @property
    def steps_per_environment(self) -> int:
        """Steps each environment takes per update: the batch shared among the environments."""
        return max(1, getattr(self, self.batch_field) // self.environments)

    def population_size_for(self, dimension: int) -> int:
        """Transitions per update (the record's ``population_size``, as for ES: the batch)."""
        return self.steps_per_environment * self.environments

    def for_landscape(self, landscape) -> PolicyGradient:
        return self

    def check_overrides(self, overrides) -> None:
        if overrides:
            raise OptimizerError(f"{self.name} takes no per-run overrides; got {', '.join(sorted(overrides))}")

    def config(self) -> dict[str, Any]:
        """Every setting, by name, for run records (as an optimizer's hyperparameters)."""
        config = {"name": self.name, **dataclasses.asdict(self)}
        config["hidden_sizes"] = list(config["hidden_sizes"])
        config.update(sigma=None, steps_per_environment=self.steps_per_environment)
        return config


def _check(name: str, value, declared: str) -> None:
    """``value`` of the setting ``name``, declared of type ``declared`` ("int", "float", ...)."""
    if name == "hidden_sizes":
        if not isinstance(value, tuple) or not all(isinstance(v, int) and v > 0 for v in value):
            raise OptimizerError(f"hidden_sizes must be a tuple of positive widths, got {value!r}")
        return
    if declared == "bool":
        if not isinstance(value, bool):
            raise OptimizerError(f"{name} must be True or False, got {value!r}")
        return
    if value is None:
        return  # max_grad_norm None: no clipping
    if declared == "int":
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise OptimizerError(f"{name} must be an integer >= 1, got {value!r}")
        return
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise OptimizerError(f"{name} must be a number, got {value!r}") from None
    low_ok = number >= 0 if name in MAY_BE_ZERO else number > 0
    if not math.isfinite(number) or not low_ok or (name in AT_MOST_ONE and number > 1):
        bound = ">= 0" if name in MAY_BE_ZERO else "in (0, 1]" if name in AT_MOST_ONE else "> 0"
        raise OptimizerError(f"{name} must be a finite number {bound}, got {value!r}")


@dataclasses.dataclass(frozen=True)
class TRPO(PolicyGradient, TRPOSettings):
    """TRPO (Schulman et al. 2015) as OpenAI baselines' ``trpo_mpi`` runs it on MuJoCo."""

    name: ClassVar[str] = "trpo"
    batch_field: ClassVar[str] = "timesteps_per_batch"
    environments: int = hyperparameter(ENVIRONMENTS, "parallel environments sharing the batch")


@dataclasses.dataclass(frozen=True)
class PPO(PolicyGradient, PPOSettings):
    """PPO (Schulman et al. 2017), clipped objective, as OpenAI baselines' ``ppo2`` runs it."""

    name: ClassVar[str] = "ppo"
    batch_field: ClassVar[str] = "nsteps"
    environments: int = hyperparameter(ENVIRONMENTS, "parallel environments sharing the batch")


METHODS = {"trpo": TRPO, "ppo": PPO}


def method(name_or_method, settings=None, environments: int | None = None) -> PolicyGradient:
    """A method from its name ("trpo", "ppo") or as given; ``settings`` (its ``TRPOSettings`` or
    ``PPOSettings``) and ``environments`` replace the defaults."""
    if isinstance(name_or_method, PolicyGradient):
        chosen = name_or_method
    elif name_or_method in METHODS:
        chosen = METHODS[name_or_method]()
    else:
        raise OptimizerError(f"unknown policy-gradient method {name_or_method!r}; valid: {', '.join(METHODS)}")
    if settings is not None:
        wanted = type(chosen).__mro__[2]  # TRPOSettings or PPOSettings
        if not isinstance(settings, wanted):
            raise OptimizerError(f"{chosen.name} takes {wanted.__name__}, got {type(settings).__name__}")
        values = {f.name: getattr(settings, f.name) for f in dataclasses.fields(wanted)}
        chosen = dataclasses.replace(chosen, **values)
    if environments is not None:
        if not isinstance(environments, int) or isinstance(environments, bool) or environments < 1:
            raise OptimizerError(f"environments must be an integer >= 1, got {environments!r}")
        chosen = dataclasses.replace(chosen, environments=environments)
    return chosen
