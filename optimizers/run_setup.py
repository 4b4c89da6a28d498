"""What the drivers check and derive before a run: the budget, the seeds and their keys, the
parameters' precision, the start point, per-run arguments of a fused call; and the record they
end with (``run_record``: what it says about the optimizer and the versions that ran it).

Randomness: seed s gives three independent keys, ``split(key(s), 3)``: the optimizer samples
from the first, a stochastic landscape's evaluations use the second (iteration t evaluates its
batch with ``fold_in(eval_key, t)``) and a surrogate's gradient the third. Both drivers derive
them here, so ask/tell and fused runs of one seed draw the same numbers.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from sigmascope.landscapes.base import Landscape
from sigmascope.optimizers.base import Optimizer, OptimizerError
from sigmascope.optimizers.records import RunRecord


@jax.jit
def run_keys(seed):
    """Independent keys: the optimizer's sampling, the landscape's evaluations, its surrogate
    (compiled: as eager ops they cost a quarter of a second per process)."""
    keys = jax.random.split(jax.random.key(seed), 3)
    return keys[0], keys[1], keys[2]


def check_budget(iterations: int, population_every: int, mean_every: int = 1) -> None:
    if not isinstance(mean_every, int) or mean_every < 1:
        raise OptimizerError(f"mean_every must be an integer >= 1, got {mean_every!r}")
    if not isinstance(iterations, int) or iterations < 1:
        raise OptimizerError(f"iterations must be an integer >= 1, got {iterations!r}")
    if not isinstance(population_every, int) or population_every < 0:
        raise OptimizerError(f"population_every must be an integer >= 0, got {population_every!r}")


def check_seed(seed) -> None:
    if not isinstance(seed, (int, np.integer)) or not 0 <= int(seed) < 2**32:
        raise OptimizerError(f"seeds must be integers in [0, 2^32), got {seed!r}")


def check_surrogates(optimizer: Optimizer, landscapes: Sequence[Landscape]) -> None:
    if optimizer.uses_surrogate:
        for landscape in landscapes:
            if not landscape.has_surrogate:
                raise OptimizerError(f"{optimizer.name} needs a surrogate gradient; {landscape.name!r} offers none")


def epsilons(swept) -> list[float]:
    """The finite-difference step(s) among the swept values (they decide the precision)."""
    value = swept.get("epsilon")
    if value is None:
        return []
    return [float(v) for v in (value if is_sequence(value) else [value])]


def parameter_dtype(dtype):
    """float32 or float64 as asked, by default float64 when JAX's x64 mode is on."""
    if dtype is None:
        return jnp.result_type(float)
    dtype = np.dtype(dtype)
    if dtype not in (np.float32, np.float64):
        raise OptimizerError(f"dtype must be float32 or float64, got {dtype}")
    if dtype == np.float64 and not jax.config.read("jax_enable_x64"):
        raise OptimizerError("float64 needs jax.config.update('jax_enable_x64', True)")
    return dtype


def start_point(landscape: Landscape, start, xp=jnp, dtype=None) -> Any:
    """``start`` (default: the landscape's) as a vector of the landscape's dimension."""
    point = xp.asarray(landscape.start if start is None else start, dtype=parameter_dtype(dtype))
    if point.shape != (landscape.dimension,):
        raise OptimizerError(
            f"start must have {landscape.dimension} values for {landscape.name!r}, got shape {point.shape}"
        )
    return point


def is_sequence(value) -> bool:
    """Lists, tuples, ranges and arrays of one entry per run (not strings)."""
    if isinstance(value, (list, tuple, range)):
        return True
    return not isinstance(value, (str, bytes, Landscape)) and np.ndim(value) >= 1


def run_count(per_run: dict[str, Any]) -> int:
    """How many runs a fused call's per-run arguments describe (all sequences of one length)."""
    lengths = {}
    for name, value in per_run.items():
        if name == "starts":
            if np.ndim(value) == 2:
                lengths[name] = len(value)
        elif is_sequence(value):
            lengths[name] = len(value)
    if len(set(lengths.values())) > 1:
        detail = ", ".join(f"{k}: {v}" for k, v in lengths.items())
        raise OptimizerError(f"per-run arguments must have one length ({detail})")
    return next(iter(lengths.values()), 1)


def broadcast(value, count, is_scalar=None) -> list:
    scalar = is_scalar(value) if is_scalar else not is_sequence(value)
    return [value] * count if scalar else list(value)


def landscape_for(optimizer: Optimizer, landscape: Landscape, swept=None) -> Landscape:
    """``landscape`` as ``optimizer`` runs on it: a surrogate that steps with an update rule
    (Kurenkov & Maksudov's Algorithm 2, ``Landscape.with_surrogate_rule``) steps with the run's
    own rule and learning rate (``swept``'s, where the run overrides it), as their code does;
    named "<update> <learning rate>" in the landscape's constants."""
    if landscape.with_surrogate_rule is None or not optimizer.uses_surrogate or not optimizer.uses_update_rule:
        return landscape
    from sigmascope.optimizers import updates

    swept = swept or {}
    learning_rate = float(swept.get("learning_rate", optimizer.learning_rate))
    momentum = float(swept.get("momentum", optimizer.momentum))
    rule = updates.make_rule(optimizer.update, optimizer.layers, learning_rate, momentum)
    name = f"{optimizer.update} {learning_rate:g}" + (f" momentum {momentum:g}" if momentum else "")
    return landscape.for_rule(rule, name)


def optimizer_config(optimizer: Optimizer, landscape: Landscape, iterations: int, swept) -> dict[str, Any]:
    """The record's optimizer section: every hyperparameter, this run's swept values, the budget."""
    config = optimizer.config()
    config.update(swept)
    config.setdefault("sigma", None)
    config["population_size"] = optimizer.population_size_for(landscape.dimension)
    config["iterations"] = iterations
    return config


def run_record(landscape: Landscape, optimizer: dict[str, Any], seed: int, arrays: dict, final_fitness: float,
               final_expected_fitness: float, runner: str, wall_time: str | None, landscape_state: dict | None = None,
               **run) -> RunRecord:
    """A finished run's record, as every driver (ask/tell, fused, policy-gradient, a point found
    elsewhere) builds it: ``optimizer`` its section (``optimizer_config``), ``runner`` the driver,
    ``wall_time`` how the wall times were measured (None: none were), ``run`` what the driver adds
    to the run section after the versions that ran it."""
    section = {"runner": runner, **({"wall_time": wall_time} if wall_time is not None else {}), **versions(), **run}
    return RunRecord(landscape=landscape.config(), optimizer=optimizer, seed=int(seed), arrays=arrays,
                     final_fitness=float(final_fitness), final_expected_fitness=float(final_expected_fitness),
                     run=section, landscape_state=landscape_state)


def versions() -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    try:
        own = version("sigmascope")
    except PackageNotFoundError:
        own = "unknown"
    return {"sigmascope": own, "jax": jax.__version__, "x64": bool(jax.config.read("jax_enable_x64"))}
