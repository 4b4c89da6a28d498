"""Runners: drive an optimizer on a landscape and leave a run record.

- ``run``: the ask/tell loop, one iteration at a time (jitted ask and tell). It works for any
  landscape, pure JAX or not, and measures wall time per iteration. A backend
  (``optimizers.backends``: this process, or Ray actors) evaluates each population, and a
  checkpoint (``optimizers.checkpoint``) makes the run resumable; neither changes the record.
- ``run_fused``: many runs as *one* compiled call: ``lax.scan`` over iterations, ``vmap``
  over runs, and ``lax.switch`` over landscapes, so a whole paper figure, or a whole paper,
  compiles once. Each run may have its own landscape, seed, start and swept hyperparameters
  (sigma, learning rate, momentum ...). Only pure-JAX landscapes can be fused.

Both draw the same random numbers for the same seed: the optimizer samples from
the first half of ``split(key(seed))``, and a stochastic landscape gets keys from the second:
iteration t evaluates the mean and its candidates as one batch with ``fold_in(eval_key, t)``.
Both runners take one extra step at t = T that evaluates the final mean and a population around
it (for ``final_fitness`` and ``final_expected_fitness``; not counted in ``evaluations``) and
discards its update. So ask/tell and fused runs agree (to rounding).
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any, Callable, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from sigmascope.landscapes.base import Landscape
from sigmascope.optimizers import checkpoint as checkpoints
from sigmascope.optimizers.backends import LocalBackend
from sigmascope.optimizers.base import Optimizer, OptimizerError
from sigmascope.optimizers.records import PER_ITERATION, RunRecord

ProgressFn = Callable[[int, int], None]


class Iteration(NamedTuple):
    """What ``run``'s ``watch`` sees of iteration t, as numpy (a live viewer draws it)."""

    t: int
    mean: np.ndarray  # (n,) the mean evaluated at t
    sigma: float
    candidates: np.ndarray  # (P, n)
    fitness: np.ndarray  # (P,)
    fitness_at_mean: float
    expected_fitness: float


def run(
    optimizer: Optimizer,
    landscape: Landscape,
    iterations: int,
    seed: int = 0,
    start=None,
    population_every: int = 0,
    progress: ProgressFn | None = None,
    dtype=None,
    mean_every: int = 1,
    stop_at: float | None = None,
    stop_patience: int = 1,
    watch: Callable[[Iteration], None] | None = None,
    backend=None,
    checkpoint: str | os.PathLike | None = None,
    checkpoint_every: int = 20,
    **swept,
) -> RunRecord:
    """``iterations`` of ask/tell from ``start`` (default: the landscape's), as a run record.

    ``stop_at``: end the run early, at the first iteration t >= 1 whose mean has a fitness of at
    least this (methods "trained to a common return", Lehman et al. 2018): that mean becomes the
    final mean, with the fitness just measured, and the record has t iterations. On a noisy
    landscape ``stop_patience`` k > 1 asks for the means of k iterations in a row to reach it,
    so that one lucky episode does not end the run.

    ``population_every`` k > 0 keeps the population of iterations 0, k, 2k, ...
    ``progress(done, total)`` is called after each iteration, and ``watch(Iteration)`` with what
    it evaluated (``sigmascope run --view`` streams it to the browser). ``dtype`` (float32 or float64)
    is the parameters' precision, by default float64 when JAX's x64 mode is on; finite
    differences with a small epsilon always run in float64. ``mean_every`` k > 1 keeps only
    the means of iterations 0, k, 2k, ... (for large n: 10,000 means of 1000 parameters are
    40 MB); everything else is still recorded per iteration.

    ``backend`` evaluates the populations (``optimizers.backends.LocalBackend`` by default, or
    ``optimizers.ray_backend.RayBackend``); the record is the same, bit for bit, whichever.
    ``checkpoint`` (a file) is written every ``checkpoint_every`` iterations and on Ctrl-C; if
    it exists when the run starts, the run resumes from it and ends with the record an
    uninterrupted run would have made (wall times aside). It is left in place at the end:
    whoever saves the record removes it.
    """
    _check_iterations(iterations, population_every, mean_every)
    if not isinstance(stop_patience, int) or stop_patience < 1:
        raise OptimizerError(f"stop_patience must be an integer >= 1, got {stop_patience!r}")
    if not isinstance(checkpoint_every, int) or checkpoint_every < 1:
        raise OptimizerError(f"checkpoint_every must be an integer >= 1, got {checkpoint_every!r}")
    _check_seed(seed)
    optimizer = optimizer.for_landscape(landscape)
    optimizer.check_overrides(swept)
    dtype = optimizer.parameter_dtype(_dtype(dtype), _epsilons(swept))
    theta0 = _start_point(landscape, start, jnp, dtype)
    optimizer_key, eval_key, surrogate_key = _keys(seed)
    state = optimizer.init(theta0, optimizer_key, **swept)
    _check_surrogates(optimizer, [landscape])

    def ask(state):
        if optimizer.uses_surrogate:
            guide = landscape.surrogate_gradient(state.mean, jax.random.fold_in(surrogate_key, state.iteration))
            return optimizer.ask(state, guide)
        return optimizer.ask(state)

    tell = optimizer.tell
    if optimizer.jittable:
        ask, tell = jax.jit(ask), jax.jit(tell)
    evaluate = (backend or LocalBackend()).evaluator(landscape, eval_key, optimizer)

    history: dict[str, list] = {k: [] for k in PER_ITERATION}
    kept: dict[str, list] = {"population": [], "population_fitness": [], "population_iterations": []}
    told: list | None = None if optimizer.jittable else []  # every population's fitness: replays a stateful engine
    first, reached, spent = 0, 0, 0.0  # reached: iterations in a row whose mean reached stop_at
    options = {"iterations": iterations, "population_every": population_every, "mean_every": mean_every,
               "stop_at": stop_at, "stop_patience": stop_patience, "dtype": str(np.dtype(dtype)), "swept": swept}
    identity = checkpoints.fingerprint(landscape.config(), optimizer.config(), seed, np.asarray(theta0), options)
    if checkpoint is not None and Path(checkpoint).exists():
        resumed = checkpoints.load(Path(checkpoint), state, identity, PER_ITERATION, kept)
        state, history, kept = resumed.state, resumed.history, resumed.kept
        first, reached, spent = resumed.meta["next"], resumed.meta["reached"], resumed.meta["seconds"]
        evaluate.events.extend(resumed.meta["events"])
        landscape.load_state(resumed.meta["landscape_state"])
        if told is not None:  # replay the engine: ask and tell again what it was told
            told = resumed.told
            for fitness in told:
                candidates, state = ask(state)
                state, _ = tell(state, candidates, fitness)
    # What a checkpoint holds: the iterations done, the state after their last tell and the
    # stopping counter then, assigned as one tuple at the end of an iteration, so that a Ctrl-C
    # anywhere in one saves the run as it was before it.
    committed = (first, state, reached)
    began = time.perf_counter() - spent

    def save_checkpoint() -> None:
        done, told_state, told_reached = committed
        count = {k: done for k in PER_ITERATION}
        count["mean"] = -(-done // mean_every)
        cut = {k: v[:count[k]] for k, v in history.items()}
        populations = sum(1 for i in kept["population_iterations"] if i < done)
        meta = {"fingerprint": identity, "next": done, "reached": told_reached,
                "seconds": time.perf_counter() - began, "landscape_state": landscape.state(), "events": evaluate.events}
        checkpoints.save(Path(checkpoint), meta, told_state, cut, {k: v[:populations] for k, v in kept.items()},
                         told[:done] if told is not None else None)

    try:
        for t in range(first, iterations + 1):
            candidates, state = ask(state)
            landscape_state = landscape.state()  # of a stateful landscape, as this evaluation sees it
            at_mean, fitness = evaluate(state, candidates, t)
            reached = reached + 1 if stop_at is not None and t > 0 and float(at_mean) >= stop_at else 0
            stopping = reached >= stop_patience
            if t == iterations or stopping:  # as in the fused runner: this step only evaluates the final mean
                final_fitness = float(at_mean)
                if optimizer.jittable:  # a pure tell: its Info is the fused runner's number
                    final_expected = float(tell(state, candidates, fitness)[1].expected_fitness)
                else:  # a stateful engine (pycma) must not be told a generation past the record
                    finite = np.asarray(fitness, dtype=float)
                    finite = finite[np.isfinite(finite)]
                    final_expected = float(finite.mean()) if finite.size else float("nan")
                break
            evaluated_mean = state.mean
            if t % mean_every == 0:
                history["mean"].append(np.asarray(state.mean))
            history["sigma"].append(np.asarray(optimizer.sigma_of(state)))
            history["fitness"].append(np.asarray(at_mean))
            state, info = tell(state, candidates, fitness)
            if told is not None:
                told.append(np.asarray(fitness, dtype=float))
            history["expected_fitness"].append(np.asarray(info.expected_fitness))
            history["nonfinite"].append(np.asarray(info.nonfinite))
            history["evaluations"].append(np.asarray(state.evaluations))
            history["wall_time"].append(time.perf_counter() - began)
            if population_every and t % population_every == 0:
                kept["population"].append(np.asarray(candidates))
                kept["population_fitness"].append(np.asarray(fitness))
                kept["population_iterations"].append(t)
            if watch is not None:
                watch(Iteration(t, np.asarray(evaluated_mean), float(history["sigma"][-1]), np.asarray(candidates),
                                np.asarray(fitness), float(at_mean), float(info.expected_fitness)))
            committed = (t + 1, state, reached)
            if checkpoint is not None and (t + 1) % checkpoint_every == 0 and t + 1 < iterations:
                save_checkpoint()
            if progress is not None:
                progress(t + 1, iterations)
    except KeyboardInterrupt:  # Ctrl-C leaves a checkpoint to resume from
        if checkpoint is not None:
            save_checkpoint()
        raise
    arrays = {k: np.stack(v) if k == "mean" else np.asarray(v) for k, v in history.items()}
    arrays["final_mean"] = np.asarray(state.mean)
    if mean_every > 1:
        arrays["mean_iterations"] = np.arange(0, t, mean_every)
    if population_every:
        arrays.update({k: np.asarray(v) for k, v in kept.items()})
    return RunRecord(
        landscape=landscape.config(),
        optimizer=_optimizer_config(optimizer, landscape, iterations, swept),
        seed=int(seed),
        arrays=arrays,
        final_fitness=final_fitness,
        final_expected_fitness=final_expected,
        run={"runner": "ask-tell", "wall_time": "measured per iteration", **_versions(),
             "backend": evaluate.describe(), **({"resumed_at": first} if first else {}),
             **({"stop_at": float(stop_at), "stopped_early": t < iterations} if stop_at is not None else {})},
        landscape_state=landscape_state,
    )


def run_fused(
    optimizer: Optimizer,
    landscapes: Landscape | Sequence[Landscape],
    iterations: int,
    seeds: int | Sequence[int] = 0,
    starts=None,
    population_every: int = 0,
    dtype=None,
    mean_every: int = 1,
    **swept,
) -> list[RunRecord]:
    """Many runs of one optimizer as one compiled call; one run record per run.

    Every argument but ``optimizer``, ``iterations`` and ``population_every`` is either one
    value for all runs or a sequence with one entry per run: ``landscapes``, ``seeds``,
    ``starts`` (points, default each landscape's start) and each swept hyperparameter, e.g.
    ``sigma=[0.16, 0.04, 0.002]``. ``dtype`` and ``mean_every`` are as for ``run``. Wall time of a fused run is measured for the whole call
    (compilation included) and recorded spread evenly over its iterations and runs.
    """
    _check_iterations(iterations, population_every, mean_every)
    if not optimizer.jittable:
        raise OptimizerError(f"{optimizer.name} is not pure JAX and cannot be fused; use run()")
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
    dimensions = {landscape.dimension for landscape in unique}
    if len(dimensions) != 1:
        raise OptimizerError("a fused call needs landscapes of one dimension")
    adapted = {optimizer.for_landscape(landscape) for landscape in unique}
    if len(adapted) != 1:
        raise OptimizerError("a fused call of a per-layer rule needs landscapes of the same layers")
    optimizer = adapted.pop()
    _check_surrogates(optimizer, unique)

    seed_list = list(_broadcast(seeds, count))
    for seed in seed_list:
        _check_seed(seed)
    seed_list = [int(seed) for seed in seed_list]
    if starts is None:
        start_list = [landscape.start for landscape in landscape_list]
    else:
        start_list = _broadcast(starts, count, is_scalar=lambda v: np.ndim(v) == 1)
    optimizer.check_overrides(swept)
    dtype = optimizer.parameter_dtype(_dtype(dtype), _epsilons(swept))
    theta0 = np.stack(
        [_start_point(landscape, s, np, dtype) for landscape, s in zip(landscape_list, start_list)]
    )
    swept_lists = {name: [float(v) for v in _broadcast(value, count)] for name, value in swept.items()}
    for name, values in swept_lists.items():
        for v in values:
            optimizer.check_hyperparameters({name: v})
    swept_values = {name: np.asarray(values, dtype=dtype) for name, values in swept_lists.items()}

    # Sort runs by landscape so each landscape evaluates a contiguous slice of the batch.
    order = sorted(range(count), key=lambda i: unique.index(landscape_list[i]))
    sizes = [sum(1 for landscape in landscape_list if landscape is u) for u in unique]
    bounds = np.cumsum([0] + sizes)
    groups = tuple(zip(bounds[:-1].tolist(), bounds[1:].tolist()))
    compiled = _fused_program(optimizer, tuple(unique), groups, iterations, population_every, mean_every)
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
    versions = _versions()
    per_iteration_time = elapsed / (count * iterations)
    for i in range(count):
        arrays = {k: v[i] for k, v in outputs.items() if not k.startswith("final_") or k == "final_mean"}
        arrays["wall_time"] = per_iteration_time * np.arange(1, iterations + 1)
        own = {k: values[i] for k, values in swept_lists.items()}  # as given, not as rounded
        records.append(
            RunRecord(
                landscape=landscape_list[i].config(),
                optimizer=_optimizer_config(optimizer, landscape_list[i], iterations, own),
                seed=seed_list[i],
                arrays=arrays,
                final_fitness=float(outputs["final_fitness"][i]),
                final_expected_fitness=float(outputs["final_expected_fitness"][i]),
                run={
                    "runner": "fused",
                    "fused_runs": count,
                    "wall_time": "prorated: one compiled call of all fused runs, compilation included",
                    "fused_seconds": elapsed,
                    **versions,
                },
            )
        )
    return records


# -- internals ---------------------------------------------------------------------------------


def _fused_program(optimizer, unique, groups, iterations, population_every, mean_every):
    """The jitted function of (theta0, seeds, swept) for all runs, batched on axis 0.

    Runs arrive sorted by landscape; ``groups`` gives each landscape's slice of the batch, so
    each landscape is evaluated on its own runs only (a vmapped ``lax.switch`` would evaluate
    every landscape for every run). Compilation dominates 2-D work, so the loop body holds each
    landscape exactly once: the mean is evaluated in the same batch as the candidates, the
    scan runs one extra step whose evaluation of the mean is the final fitness (its update is
    discarded), and kept populations go into a buffer in the carry rather than a second body.
    """
    fitness_fns = [landscape.fitness_fn for landscape in unique]
    surrogate_fns = [landscape.surrogate_gradient for landscape in unique]
    fold = jax.vmap(jax.random.fold_in, in_axes=(0, None))
    kept = -(-iterations // population_every) if population_every else 0
    means_kept = -(-iterations // mean_every)

    def per_group(functions, batched, keys):
        parts = [jax.vmap(fn)(batched[a:b], keys[a:b]) for fn, (a, b) in zip(functions, groups)]
        return parts[0] if len(parts) == 1 else jnp.concatenate(parts)

    def step(carry, t, eval_keys, surrogate_keys):
        states, buffer, means, final_mean = carry
        if optimizer.uses_surrogate:
            guide = per_group(surrogate_fns, states.mean, fold(surrogate_keys, t))
            candidates, states = jax.vmap(optimizer.ask)(states, guide)
        else:
            candidates, states = jax.vmap(optimizer.ask)(states)
        batch = jnp.concatenate([states.mean[:, None], candidates], axis=1)
        values = per_group(fitness_fns, batch, fold(eval_keys, t))
        at_mean, fitness = values[:, 0], values[:, 1:]
        mean, sigma = states.mean, jax.vmap(optimizer.sigma_of)(states)
        states, info = jax.vmap(optimizer.tell)(states, candidates, fitness)
        final_mean = jnp.where(t == iterations, mean, final_mean)
        if mean_every > 1:  # large n: keep every k-th mean in the carry, not T of them
            slot = jnp.minimum(t // mean_every, means_kept - 1)
            keep = (t % mean_every == 0) & (t < iterations)
            means = means.at[slot].set(jnp.where(keep, mean, means[slot]))
        if population_every:
            slot = jnp.minimum(t // population_every, kept - 1)
            keep = (t % population_every == 0) & (t < iterations)
            buffer = tuple(
                b.at[slot].set(jnp.where(keep, new, b[slot]))
                for b, new in zip(buffer, (candidates, fitness))
            )
        out = {
            "fitness": at_mean,
            "expected_fitness": info.expected_fitness,
            "sigma": sigma,
            "evaluations": states.evaluations,
            "nonfinite": info.nonfinite,
        }
        if mean_every == 1:
            out["mean"] = mean
        return (states, buffer, means, final_mean), out

    def program(theta0, seeds, swept):
        optimizer_keys, eval_keys, surrogate_keys = jax.vmap(_keys)(seeds)
        states = jax.vmap(optimizer.init)(theta0, optimizer_keys, **swept)
        runs, dimension = theta0.shape
        size = optimizer.population_size_for(dimension)
        buffer = ()
        if population_every:
            buffer = (
                jnp.zeros((kept, runs, size, dimension), states.mean.dtype),
                jnp.zeros((kept, runs, size), states.mean.dtype),
            )
        means = jnp.zeros((means_kept if mean_every > 1 else 0, runs, dimension), states.mean.dtype)
        carry = (states, buffer, means, states.mean)
        (_, buffer, means, final_mean), trace = jax.lax.scan(
            lambda c, t: step(c, t, eval_keys, surrogate_keys), carry, jnp.arange(iterations + 1)
        )
        # The scan stacks time first; records want runs first. Step T only evaluated the
        # final mean.
        result = {k: jnp.swapaxes(v[:iterations], 0, 1) for k, v in trace.items()}
        result["final_mean"] = final_mean
        if mean_every > 1:
            result["mean"] = jnp.swapaxes(means, 0, 1)
            result["mean_iterations"] = jnp.broadcast_to(
                jnp.arange(0, iterations, mean_every), (runs, means_kept)
            )
        result["final_fitness"] = trace["fitness"][iterations]
        result["final_expected_fitness"] = trace["expected_fitness"][iterations]
        if population_every:
            result["population"] = jnp.swapaxes(buffer[0], 0, 1)
            result["population_fitness"] = jnp.swapaxes(buffer[1], 0, 1)
            result["population_iterations"] = jnp.broadcast_to(
                jnp.arange(0, iterations, population_every), (runs, kept)
            )
        return result

    return jax.jit(program)


def _check_surrogates(optimizer: Optimizer, landscapes: Sequence[Landscape]) -> None:
    if optimizer.uses_surrogate:
        for landscape in landscapes:
            if not landscape.has_surrogate:
                raise OptimizerError(
                    f"{optimizer.name} needs a surrogate gradient; {landscape.name!r} offers none"
                )


@jax.jit
def _keys(seed):
    """Independent keys: the optimizer's sampling, the landscape's evaluations, its surrogate
    (compiled: as eager ops they cost a quarter of a second per process)."""
    keys = jax.random.split(jax.random.key(seed), 3)
    return keys[0], keys[1], keys[2]


def _check_seed(seed) -> None:
    if not isinstance(seed, (int, np.integer)) or not 0 <= int(seed) < 2**32:
        raise OptimizerError(f"seeds must be integers in [0, 2^32), got {seed!r}")


def _epsilons(swept) -> list[float]:
    value = swept.get("epsilon")
    if value is None:
        return []
    return [float(v) for v in (value if _is_sequence(value) else [value])]


def _dtype(dtype):
    if dtype is None:
        return jnp.result_type(float)  # float64 when x64 is enabled
    dtype = np.dtype(dtype)
    if dtype not in (np.float32, np.float64):
        raise OptimizerError(f"dtype must be float32 or float64, got {dtype}")
    if dtype == np.float64 and not jax.config.read("jax_enable_x64"):
        raise OptimizerError("float64 needs jax.config.update('jax_enable_x64', True)")
    return dtype


def _start_point(landscape: Landscape, start, xp=jnp, dtype=None) -> Any:
    point = xp.asarray(landscape.start if start is None else start, dtype=_dtype(dtype))
    if point.shape != (landscape.dimension,):
        raise OptimizerError(
            f"start must have {landscape.dimension} values for {landscape.name!r}, got shape {point.shape}"
        )
    return point


def _check_iterations(iterations: int, population_every: int, mean_every: int = 1) -> None:
    if not isinstance(mean_every, int) or mean_every < 1:
        raise OptimizerError(f"mean_every must be an integer >= 1, got {mean_every!r}")
    if not isinstance(iterations, int) or iterations < 1:
        raise OptimizerError(f"iterations must be an integer >= 1, got {iterations!r}")
    if not isinstance(population_every, int) or population_every < 0:
        raise OptimizerError(f"population_every must be an integer >= 0, got {population_every!r}")


def _is_sequence(value) -> bool:
    """Lists, tuples, ranges and arrays of one entry per run (not strings)."""
    if isinstance(value, (list, tuple, range)):
        return True
    return not isinstance(value, (str, bytes, Landscape)) and np.ndim(value) >= 1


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
