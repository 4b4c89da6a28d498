"""Runners: drive an optimizer on a landscape and leave a run record.

- ``run``: the ask/tell loop, one iteration at a time (jitted ask and tell). It works for any
  landscape, pure JAX or not, and measures wall time per iteration.
- ``run_fused``: many runs as *one* compiled call: ``lax.scan`` over iterations, ``vmap``
  over runs, and ``lax.switch`` over landscapes, so a whole paper figure, or a whole paper,
  compiles once. Each run may have its own landscape, seed, start and swept hyperparameters
  (sigma, learning rate, momentum ...). Only pure-JAX landscapes can be fused.

Both draw the same random numbers for the same seed: the optimizer samples from
``jax.random.key(seed)``, and a stochastic landscape gets keys from a separate stream
(``fold_in(key(seed), 1)``), so ask/tell and fused runs of one config agree (to rounding).
"""

from __future__ import annotations

import time
from typing import Any, Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from landscapes.base import Landscape
from optimizers.base import Optimizer, OptimizerError
from optimizers.records import RunRecord

ProgressFn = Callable[[int, int], None]


def run(
    optimizer: Optimizer,
    landscape: Landscape,
    iterations: int,
    seed: int = 0,
    start=None,
    population_every: int = 0,
    progress: ProgressFn | None = None,
    **swept,
) -> RunRecord:
    """``iterations`` of ask/tell from ``start`` (default: the landscape's), as a run record.

    ``population_every`` k > 0 keeps the population of iterations 0, k, 2k, ...
    ``progress(done, total)`` is called after each iteration.
    """
    _check_iterations(iterations, population_every)
    theta0 = _start_point(landscape, start)
    state = optimizer.init(theta0, seed, **swept)
    eval_key = _evaluation_key(seed)
    surrogate_grad = _surrogate_gradient(optimizer, landscape)

    @jax.jit
    def ask(state):
        if surrogate_grad is not None:
            return optimizer.ask(state, surrogate_grad(state.mean))
        return optimizer.ask(state)

    tell = jax.jit(optimizer.tell)
    evaluate = jax.jit(landscape.fitness_fn) if landscape.pure_jax else landscape.fitness

    history: dict[str, list] = {k: [] for k in ("mean", "fitness", "expected_fitness", "sigma", "evaluations", "wall_time", "nonfinite")}
    kept: dict[str, list] = {"population": [], "population_fitness": [], "population_iterations": []}
    began = time.perf_counter()
    for t in range(iterations):
        step_key = jax.random.fold_in(eval_key, t)
        candidates, state = ask(state)
        fitness = evaluate(candidates, jax.random.fold_in(step_key, 0))
        at_mean = evaluate(state.mean[None], jax.random.fold_in(step_key, 1))[0]
        history["mean"].append(np.asarray(state.mean))
        history["sigma"].append(np.asarray(optimizer.sigma_of(state)))
        history["fitness"].append(np.asarray(at_mean))
        state, info = tell(state, candidates, fitness)
        history["expected_fitness"].append(np.asarray(info.expected_fitness))
        history["nonfinite"].append(np.asarray(info.nonfinite))
        history["evaluations"].append(np.asarray(state.evaluations))
        history["wall_time"].append(time.perf_counter() - began)
        if population_every and t % population_every == 0:
            kept["population"].append(np.asarray(candidates))
            kept["population_fitness"].append(np.asarray(fitness))
            kept["population_iterations"].append(t)
        if progress is not None:
            progress(t + 1, iterations)
    final_key = jax.random.fold_in(eval_key, iterations)
    final_fitness = float(evaluate(state.mean[None], jax.random.fold_in(final_key, 1))[0])
    arrays = {k: np.stack(v) if k == "mean" else np.asarray(v) for k, v in history.items()}
    arrays["final_mean"] = np.asarray(state.mean)
    if population_every:
        arrays.update({k: np.asarray(v) for k, v in kept.items()})
    return RunRecord(
        landscape=landscape.config(),
        optimizer=_optimizer_config(optimizer, landscape, iterations, swept),
        seed=int(seed),
        arrays=arrays,
        final_fitness=final_fitness,
        run={"runner": "ask-tell", "wall_time": "measured per iteration", **_versions()},
    )


def run_fused(
    optimizer: Optimizer,
    landscapes: Landscape | Sequence[Landscape],
    iterations: int,
    seeds: int | Sequence[int] = 0,
    starts=None,
    population_every: int = 0,
    **swept,
) -> list[RunRecord]:
    """Many runs of one optimizer as one compiled call; one run record per run.

    Every argument but ``optimizer``, ``iterations`` and ``population_every`` is either one
    value for all runs or a sequence with one entry per run: ``landscapes``, ``seeds``,
    ``starts`` (points, default each landscape's start) and each swept hyperparameter, e.g.
    ``sigma=[0.16, 0.04, 0.002]``. Wall time of a fused run is measured for the whole call
    (compilation included) and recorded spread evenly over its iterations and runs.
    """
    _check_iterations(iterations, population_every)
    per_run = {"landscapes": landscapes, "seeds": seeds, **swept}
    if starts is not None:
        per_run["starts"] = starts
    count = _run_count(per_run)
    landscape_list = _broadcast(landscapes, count, is_scalar=lambda v: isinstance(v, Landscape))
    unique = list(dict.fromkeys(landscape_list))
    for landscape in unique:
        if not landscape.pure_jax:
            raise OptimizerError(
                f"landscape {landscape.name!r} is not pure JAX and cannot be fused; use run()"
            )
    dimensions = {l.dimension for l in unique}
    if len(dimensions) != 1:
        raise OptimizerError("a fused call needs landscapes of one dimension")
    if optimizer.uses_surrogate and any(l.surrogate is None for l in unique):
        raise OptimizerError(f"{optimizer.name} needs landscapes that offer a surrogate")

    seed_list = [int(s) for s in _broadcast(seeds, count)]
    if starts is None:
        start_list = [l.start for l in landscape_list]
    else:
        start_list = _broadcast(starts, count, is_scalar=lambda v: np.ndim(v) == 1)
    dtype = jnp.result_type(float)
    theta0 = np.stack([_start_point(l, s, np) for l, s in zip(landscape_list, start_list)])
    optimizer.check_overrides(swept)
    swept_values = {}
    for name, value in swept.items():
        values = [float(v) for v in _broadcast(value, count)]
        for v in values:
            optimizer.check_hyperparameters({name: v})
        swept_values[name] = np.asarray(values, dtype=dtype)

    # Sort runs by landscape so each landscape evaluates a contiguous slice of the batch.
    order = sorted(range(count), key=lambda i: unique.index(landscape_list[i]))
    sizes = [sum(1 for l in landscape_list if l is u) for u in unique]
    bounds = np.cumsum([0] + sizes)
    groups = tuple(zip(bounds[:-1].tolist(), bounds[1:].tolist()))
    compiled = _fused_program(optimizer, tuple(unique), groups, iterations, population_every)
    began = time.perf_counter()
    outputs = compiled(
        theta0[order].astype(dtype),
        np.asarray(seed_list)[order],
        {k: v[order] for k, v in swept_values.items()},
    )
    unsorted = np.argsort(order)
    outputs = {k: np.asarray(v)[unsorted] for k, v in outputs.items()}
    elapsed = time.perf_counter() - began

    records = []
    per_iteration_time = elapsed / (count * iterations)
    for i in range(count):
        arrays = {k: v[i] for k, v in outputs.items() if k != "final_fitness"}
        arrays["wall_time"] = per_iteration_time * np.arange(1, iterations + 1)
        own = {k: float(v[i]) for k, v in swept_values.items()}
        records.append(
            RunRecord(
                landscape=landscape_list[i].config(),
                optimizer=_optimizer_config(optimizer, landscape_list[i], iterations, own),
                seed=seed_list[i],
                arrays=arrays,
                final_fitness=float(outputs["final_fitness"][i]),
                run={
                    "runner": "fused",
                    "fused_runs": count,
                    "wall_time": "prorated: one compiled call of all fused runs, compilation included",
                    "fused_seconds": elapsed,
                    **_versions(),
                },
            )
        )
    return records


# -- internals ---------------------------------------------------------------------------------


def _fused_program(optimizer, unique, groups, iterations, population_every):
    """The jitted function of (theta0, seeds, swept) for all runs, batched on axis 0.

    Runs arrive sorted by landscape; ``groups`` gives each landscape's slice of the batch, so
    each landscape is evaluated on its own runs only (a vmapped ``lax.switch`` would evaluate
    every landscape for every run).
    """
    grads = [jax.grad(l.surrogate) for l in unique] if optimizer.uses_surrogate else None

    def per_group(functions, batched, keys):
        parts = [
            jax.vmap(fn)(batched[a:b], keys[a:b]) for fn, (a, b) in zip(functions, groups)
        ]
        return parts[0] if len(parts) == 1 else jnp.concatenate(parts)

    fitness_fns = [l.fitness_fn for l in unique]
    surrogate_fns = [lambda theta, key, g=g: g(theta) for g in grads] if grads else None
    fold = jax.vmap(jax.random.fold_in, in_axes=(0, None))

    def step(states, t, keep, eval_keys):
        step_keys = fold(eval_keys, t)
        if surrogate_fns is not None:
            guide = per_group(surrogate_fns, states.mean, step_keys)
            candidates, states = jax.vmap(optimizer.ask)(states, guide)
        else:
            candidates, states = jax.vmap(optimizer.ask)(states)
        fitness = per_group(fitness_fns, candidates, fold(step_keys, 0))
        at_mean = per_group(fitness_fns, states.mean[:, None], fold(step_keys, 1))[:, 0]
        mean, sigma = states.mean, jax.vmap(optimizer.sigma_of)(states)
        states, info = jax.vmap(optimizer.tell)(states, candidates, fitness)
        out = {
            "mean": mean,
            "fitness": at_mean,
            "expected_fitness": info.expected_fitness,
            "sigma": sigma,
            "evaluations": states.evaluations,
            "nonfinite": info.nonfinite,
        }
        if keep:
            out["population"], out["population_fitness"] = candidates, fitness
        return states, out

    def scan_steps(states, first, count, eval_keys):
        return jax.lax.scan(
            lambda s, t: step(s, t, False, eval_keys), states, first + jnp.arange(count)
        )

    def program(theta0, seeds, swept):
        keys = jax.vmap(jax.random.key)(seeds)
        states = jax.vmap(optimizer.init)(theta0, keys, **swept)
        eval_keys = jax.vmap(_evaluation_key)(seeds)
        if population_every:
            chunks, remainder = divmod(iterations, population_every)

            def chunk(states, c):
                first = c * population_every
                states, kept = step(states, first, True, eval_keys)
                states, rest = scan_steps(states, first + 1, population_every - 1, eval_keys)
                merged = {k: jnp.concatenate([kept[k][None], rest[k]]) for k in rest}
                return states, (merged, kept["population"], kept["population_fitness"])

            states, (trace, population, population_fitness) = jax.lax.scan(
                chunk, states, jnp.arange(chunks)
            )
            trace = {k: v.reshape((-1,) + v.shape[2:]) for k, v in trace.items()}
            if remainder:  # a last, shorter chunk: its first population is kept too
                first = chunks * population_every
                states, kept = step(states, first, True, eval_keys)
                states, tail = scan_steps(states, first + 1, remainder - 1, eval_keys)
                trace = {k: jnp.concatenate([trace[k], kept[k][None], tail[k]]) for k in trace}
                population = jnp.concatenate([population, kept["population"][None]])
                population_fitness = jnp.concatenate(
                    [population_fitness, kept["population_fitness"][None]]
                )
            trace["population"] = population
            trace["population_fitness"] = population_fitness
        else:
            states, trace = scan_steps(states, 0, iterations, eval_keys)
        # The scan stacks time first; records want runs first.
        trace = {k: jnp.swapaxes(v, 0, 1) for k, v in trace.items()}
        if population_every:
            kept_at = jnp.arange(0, iterations, population_every)
            trace["population_iterations"] = jnp.broadcast_to(
                kept_at, (theta0.shape[0], kept_at.shape[0])
            )
        final_keys = fold(fold(eval_keys, iterations), 1)
        trace["final_mean"] = states.mean
        trace["final_fitness"] = per_group(fitness_fns, states.mean[:, None], final_keys)[:, 0]
        return trace

    return jax.jit(program)


def _surrogate_gradient(optimizer: Optimizer, landscape: Landscape):
    if not optimizer.uses_surrogate:
        return None
    if landscape.surrogate is None:
        raise OptimizerError(f"{optimizer.name} needs a surrogate; {landscape.name!r} offers none")
    return jax.jit(jax.grad(landscape.surrogate))


def _evaluation_key(seed):
    return jax.random.fold_in(jax.random.key(seed), 1)


def _start_point(landscape: Landscape, start, xp=jnp) -> Any:
    point = xp.asarray(landscape.start if start is None else start, dtype=jnp.result_type(float))
    if point.shape != (landscape.dimension,):
        raise OptimizerError(
            f"start must have {landscape.dimension} values for {landscape.name!r}, got shape {point.shape}"
        )
    return point


def _check_iterations(iterations: int, population_every: int) -> None:
    if not isinstance(iterations, int) or iterations < 1:
        raise OptimizerError(f"iterations must be an integer >= 1, got {iterations!r}")
    if not isinstance(population_every, int) or population_every < 0:
        raise OptimizerError(f"population_every must be an integer >= 0, got {population_every!r}")


def _is_sequence(value) -> bool:
    return isinstance(value, (list, tuple)) or (isinstance(value, np.ndarray) and value.ndim >= 1)


def _run_count(per_run: dict[str, Any]) -> int:
    lengths = {}
    for name, value in per_run.items():
        if name == "starts":
            if np.ndim(value) == 2:
                lengths[name] = len(value)
        elif _is_sequence(value):
            lengths[name] = len(value)
    if len(set(lengths.values())) > 1:
        detail = ", ".join(f"{k}: {v}" for k, v in lengths.items())
        raise OptimizerError(f"per-run arguments must have one length ({detail})")
    return next(iter(lengths.values()), 1)


def _broadcast(value, count, is_scalar=None):
    scalar = is_scalar(value) if is_scalar else not _is_sequence(value)
    return [value] * count if scalar else list(value)


def _optimizer_config(optimizer, landscape, iterations, swept) -> dict[str, Any]:
    config = optimizer.config()
    config.update(swept)
    config.setdefault("sigma", None)
    config["population_size"] = optimizer.population_size_for(landscape.dimension)
    config["iterations"] = iterations
    return config


def _versions() -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    try:
        own = version("sigmascope")
    except PackageNotFoundError:
        own = "unknown"
    return {"sigmascope": own, "jax": jax.__version__, "x64": bool(jax.config.read("jax_enable_x64"))}
