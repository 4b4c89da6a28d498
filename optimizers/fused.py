"""The fused driver: many runs as *one* compiled call. ``lax.scan`` takes the shared step
(``optimizers.step``) over iterations, ``vmap`` its ask and tell over runs, and each landscape
evaluates its own runs' slice of the batch, so a whole paper figure, or a whole paper, compiles
once. Each run may have its own landscape, seed, start and swept hyperparameters (sigma,
learning rate, momentum ...). Only pure-JAX landscapes and optimizers can be fused.

Runs draw what the ask/tell driver (``optimizers.loop.run``) draws for the same seed, and take
the same extra step at t = T, so the two agree to rounding.
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from sigmascope.landscapes.base import Landscape
from sigmascope.optimizers import warm_start
from sigmascope.optimizers.base import Optimizer, OptimizerError
from sigmascope.optimizers.records import RunRecord
from sigmascope.optimizers.run_setup import (
    broadcast,
    check_budget,
    check_seed,
    check_surrogates,
    epsilons,
    optimizer_config,
    parameter_dtype,
    run_count,
    run_keys,
    run_record,
    start_point,
)
from sigmascope.optimizers.step import Step


def run_fused(
    optimizer: Optimizer,
    landscapes: Landscape | Sequence[Landscape],
    iterations: int,
    seeds: int | Sequence[int] = 0,
    starts=None,
    population_every: int = 0,
    dtype=None,
    mean_every: int = 1,
    progress=None,
    **swept,
) -> list[RunRecord]:
    """Many runs of one optimizer as one compiled call; one run record per run.

    Every argument but ``optimizer``, ``iterations`` and ``population_every`` is either one
    value for all runs or a sequence with one entry per run: ``landscapes``, ``seeds``,
    ``starts`` (points, default each landscape's start; a file or a ``warm_start.WarmStart``
    starts every run from it, a warm start the records describe) and each swept hyperparameter, e.g.
    ``sigma=[0.16, 0.04, 0.002]``. ``dtype`` and ``mean_every`` are as for ``run``. Wall time
    of a fused run is measured for the whole call (compilation included) and recorded spread
    evenly over its iterations and runs. ``progress(done, total)``, if given, is called after
    each chunk of iterations (at most ``PROGRESS_UPDATES``, as ask/tell runs call theirs each
    iteration); the records are the same with or without it.
    """
    check_budget(iterations, population_every, mean_every)
    if not optimizer.jittable:
        raise OptimizerError(f"{optimizer.name} is not pure JAX and cannot be fused; use run()")
    warm = None
    if isinstance(starts, (str, os.PathLike, warm_start.WarmStart)):  # one vector for every run
        starts, warm = warm_start.resolved(starts, _landscape_list(landscapes)[0].dimension)
    per_run = {"landscapes": landscapes, "seeds": seeds, **swept}
    if starts is not None:
        per_run["starts"] = starts
    count = run_count(per_run)
    landscape_list = broadcast(landscapes, count, is_scalar=lambda v: isinstance(v, Landscape))
    unique = list(dict.fromkeys(landscape_list))
    optimizer = _fusable(optimizer, unique)
    seed_list = _seeds(seeds, count)
    start_list = (
        [landscape.start for landscape in landscape_list] if starts is None
        else broadcast(starts, count, is_scalar=lambda v: np.ndim(v) == 1)
    )
    optimizer.check_overrides(swept)
    dtype = optimizer.parameter_dtype(parameter_dtype(dtype), epsilons(swept))
    theta0 = np.stack([start_point(landscape, s, np, dtype) for landscape, s in zip(landscape_list, start_list)])
    swept_lists = {name: [float(v) for v in broadcast(value, count)] for name, value in swept.items()}
    for name, values in swept_lists.items():
        for v in values:
            optimizer.check_hyperparameters({name: v})
    swept_values = {name: np.asarray(values, dtype=dtype) for name, values in swept_lists.items()}

    # Sort runs by landscape so each landscape evaluates a contiguous slice of the batch.
    order = sorted(range(count), key=lambda i: unique.index(landscape_list[i]))
    sizes = [sum(1 for landscape in landscape_list if landscape is u) for u in unique]
    bounds = np.cumsum([0] + sizes)
    groups = tuple(zip(bounds[:-1].tolist(), bounds[1:].tolist()))
    compiled = _fused_program(optimizer, tuple(unique), groups, iterations, population_every, mean_every, progress)
    began = time.perf_counter()
    outputs = compiled(theta0[order].astype(dtype), np.asarray(seed_list)[order],
                       {k: v[order] for k, v in swept_values.items()})
    unsorted = np.argsort(order)
    outputs = {k: np.asarray(v)[unsorted] for k, v in outputs.items()}
    elapsed = time.perf_counter() - began
    own_values = [{k: values[i] for k, values in swept_lists.items()} for i in range(count)]  # as given, not rounded
    return [_record(optimizer, landscape_list[i], seed_list[i], own_values[i], iterations, outputs, i, elapsed, count,
                    warm) for i in range(count)]


def _landscape_list(landscapes) -> list[Landscape]:
    return [landscapes] if isinstance(landscapes, Landscape) else list(landscapes)


def _fusable(optimizer: Optimizer, unique: list[Landscape]) -> Optimizer:
    """The one optimizer all these landscapes can share in a compiled call, or a clear error."""
    for landscape in unique:
        if not landscape.pure_jax:
            raise OptimizerError(f"landscape {landscape.name!r} is not pure JAX and cannot be fused; use run()")
    if len({landscape.dimension for landscape in unique}) != 1:
        raise OptimizerError("a fused call needs landscapes of one dimension")
    adapted = {optimizer.for_landscape(landscape) for landscape in unique}
    if len(adapted) != 1:
        raise OptimizerError("a fused call of a per-layer rule needs landscapes of the same layers")
    optimizer = adapted.pop()
    check_surrogates(optimizer, unique)
    return optimizer


def _seeds(seeds, count: int) -> list[int]:
    seed_list = list(broadcast(seeds, count))
    for seed in seed_list:
        check_seed(seed)
    return [int(seed) for seed in seed_list]


def _record(optimizer, landscape, seed, swept, iterations, outputs, i, elapsed, count, warm=None) -> RunRecord:
    """Run i's record, from the fused call's outputs (runs first)."""
    arrays = {k: v[i] for k, v in outputs.items() if not k.startswith("final_") or k == "final_mean"}
    arrays.update(warm_start.record_arrays(warm))
    arrays["wall_time"] = elapsed / (count * iterations) * np.arange(1, iterations + 1)
    return run_record(
        landscape, optimizer_config(optimizer, landscape, iterations, swept), seed, arrays,
        outputs["final_fitness"][i], outputs["final_expected_fitness"][i], runner="fused",
        wall_time="prorated: one compiled call of all fused runs, compilation included",
        fused_runs=count, fused_seconds=elapsed, **warm_start.record_run(warm),
    )


def _fused_program(optimizer, unique, groups, iterations, population_every, mean_every, progress=None):
    """The jitted function of (theta0, seeds, swept) for all runs, batched on axis 0.

    Runs arrive sorted by landscape; ``groups`` gives each landscape's slice of the batch, so
    each landscape is evaluated on its own runs only (a vmapped ``lax.switch`` would evaluate
    every landscape for every run). Compilation dominates 2-D work, so the loop body holds each
    landscape exactly once: the mean is evaluated in the same batch as the candidates, the
    scan runs one extra step whose evaluation of the mean is the final fitness (its update is
    discarded), and kept populations go into a buffer in the carry rather than a second body.
    The steps run as chunks of one compiled scan (``_chunked``), one chunk without ``progress``.
    """
    fitness_fns = [landscape.fitness_fn for landscape in unique]
    surrogate_fns = [landscape.surrogate_gradient for landscape in unique]
    fold = jax.vmap(jax.random.fold_in, in_axes=(0, None))
    kept = -(-iterations // population_every) if population_every else 0
    means_kept = -(-iterations // mean_every)

    def per_group(functions, batched, keys):
        parts = [jax.vmap(fn)(batched[a:b], keys[a:b]) for fn, (a, b) in zip(functions, groups)]
        return parts[0] if len(parts) == 1 else jnp.concatenate(parts)

    def batched_step(eval_keys, surrogate_keys) -> Step:
        def ask(states, t):
            if optimizer.uses_surrogate:
                guide = per_group(surrogate_fns, states.mean, fold(surrogate_keys, t))
                return jax.vmap(optimizer.ask)(states, guide)
            return jax.vmap(optimizer.ask)(states)

        def evaluate(states, candidates, t):
            batch = jnp.concatenate([states.mean[:, None], candidates], axis=1)
            values = per_group(fitness_fns, batch, fold(eval_keys, t))
            return values[:, 0], values[:, 1:]

        return Step(ask=ask, evaluate=evaluate, tell=jax.vmap(optimizer.tell), sigma_of=jax.vmap(optimizer.sigma_of))

    def body(step, carry, t):
        states, buffer, means, final_mean = carry
        states, row, proposal = step(states, t)
        final_mean = jnp.where(t == iterations, row.mean, final_mean)
        if mean_every > 1:  # large n: keep every k-th mean in the carry, not T of them
            (means,) = _kept_every(mean_every, means_kept, iterations, t, (means,), (row.mean,))
        if population_every:
            buffer = _kept_every(population_every, kept, iterations, t, buffer, (proposal.candidates, proposal.fitness))
        out = {"fitness": row.fitness, "expected_fitness": row.expected_fitness, "sigma": row.sigma,
               "evaluations": row.evaluations, "nonfinite": row.nonfinite}
        if mean_every == 1:
            out["mean"] = row.mean
        return (states, buffer, means, final_mean), out

    def start(theta0, seeds, swept):
        optimizer_keys, eval_keys, surrogate_keys = jax.vmap(run_keys)(seeds)
        states = jax.vmap(optimizer.init)(theta0, optimizer_keys, **swept)
        runs, dimension = theta0.shape
        size = optimizer.population_size_for(dimension)
        dtype = states.mean.dtype
        buffer = ((jnp.zeros((kept, runs, size, dimension), dtype), jnp.zeros((kept, runs, size), dtype))
                  if population_every else ())
        means = jnp.zeros((means_kept if mean_every > 1 else 0, runs, dimension), dtype)
        return (states, buffer, means, states.mean), (eval_keys, surrogate_keys)

    def advance(carry, keys, steps):
        step = batched_step(*keys)
        return jax.lax.scan(lambda c, t: body(step, c, t), carry, steps)

    def finish(carry, trace):
        _, buffer, means, final_mean = carry
        return _outputs(trace, buffer, means, final_mean, iterations, population_every, mean_every)

    # Three programs, not one: XLA compiles a kept population's write into the carry otherwise in
    # one program than across calls (1 ulp apart), so with and without progress they are these.
    return _chunked(jax.jit(start), jax.jit(advance), jax.jit(finish), iterations, progress)


PROGRESS_UPDATES = 100  # chunks of a fused call's steps, at most, when it reports its progress


def _chunked(start, advance, finish, iterations: int, progress):
    """The fused program: ``start``, ``advance`` over the T + 1 steps, ``finish``. With
    ``progress``, ``advance`` runs chunks of k = ceil((T + 1) / 100) steps, each a call of the
    same compiled scan (one compilation, cached on disk: a host callback inside the scan would
    keep it out of JAX's persistent cache), and ``progress(done, T)`` follows each chunk. The
    last chunk runs past t = T, steps whose rows ``finish`` drops and that change nothing it
    keeps (the final mean is taken at t = T, kept means and populations at t < T): at most
    k - 1 steps, 1 % of the work. Chunks of any size give the same records, bit for bit."""
    every = iterations + 1 if progress is None else -(-(iterations + 1) // PROGRESS_UPDATES)

    def run(theta0, seeds, swept):
        carry, keys = start(theta0, seeds, swept)
        traces = []
        for first in range(0, iterations + 1, every):
            carry, trace = advance(carry, keys, jnp.arange(first, first + every))
            if progress is not None:
                traces.append(jax.block_until_ready(trace))
                progress(min(first + every, iterations), iterations)
            else:
                traces.append(trace)
        if len(traces) == 1:
            return finish(carry, traces[0])
        return finish(carry, {k: jnp.concatenate([trace[k] for trace in traces]) for k in traces[0]})

    return run


def _kept_every(every: int, slots: int, iterations: int, t, buffers: tuple, values: tuple) -> tuple:
    """Write ``values`` into slot t // every of ``buffers`` at iterations 0, every, 2 every, ...
    (a fixed-size buffer in the scan's carry; other iterations leave it as it was)."""
    slot = jnp.minimum(t // every, slots - 1)
    keep = (t % every == 0) & (t < iterations)
    return tuple(b.at[slot].set(jnp.where(keep, new, b[slot])) for b, new in zip(buffers, values))


def _outputs(trace, buffer, means, final_mean, iterations, population_every, mean_every) -> dict:
    """The scan's trace as the records' arrays, runs first (the scan stacks time first). Step T
    only evaluated the final mean."""
    result = {k: jnp.swapaxes(v[:iterations], 0, 1) for k, v in trace.items()}
    runs = final_mean.shape[0]
    result["final_mean"] = final_mean
    if mean_every > 1:
        result["mean"] = jnp.swapaxes(means, 0, 1)
        result["mean_iterations"] = jnp.broadcast_to(jnp.arange(0, iterations, mean_every), (runs, means.shape[0]))
    result["final_fitness"] = trace["fitness"][iterations]
    result["final_expected_fitness"] = trace["expected_fitness"][iterations]
    if population_every:
        result["population"] = jnp.swapaxes(buffer[0], 0, 1)
        result["population_fitness"] = jnp.swapaxes(buffer[1], 0, 1)
        result["population_iterations"] = jnp.broadcast_to(
            jnp.arange(0, iterations, population_every), (runs, buffer[0].shape[0])
        )
    return result
