"""The ask/tell driver: one iteration at a time in Python, so any landscape works (pure JAX or
not, MuJoCo, a robot) and wall time is measured per iteration.

``run`` takes the shared step (``optimizers.step``) with jitted ``ask`` and ``tell``; a backend
(``optimizers.backends``: this process, or Ray actors) evaluates each batch, a checkpoint
(``optimizers.checkpoint``) makes the run resumable, and ``stop_at``, ``watch`` and
``progress`` ride along; none of them changes what the record holds. An optimizer whose own
termination criteria fire (``Optimizer.stopped``: CMA-ES's pycma) ends the run early, as
``stop_at`` does. The fused driver (``optimizers.fused.run_fused``) takes the same step under
``lax.scan``.

Both draw the same random numbers for the same seed (``optimizers.run_setup.run_keys``), and
both take one extra step at t = T that evaluates the final mean and a population around it (for
``final_fitness`` and ``final_expected_fitness``; not counted in ``evaluations``) and discards
its update. So ask/tell and fused runs agree (to rounding).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from sigmascope.landscapes.base import Landscape
from sigmascope.optimizers import checkpoint as checkpoints
from sigmascope.optimizers import warm_start
from sigmascope.optimizers.backends import LocalBackend
from sigmascope.optimizers.base import Optimizer, OptimizerError
from sigmascope.optimizers.recorder import KEPT, Recorder
from sigmascope.optimizers.records import PER_ITERATION, RunRecord
from sigmascope.optimizers.run_setup import (
    check_budget,
    check_seed,
    check_surrogates,
    epsilons,
    landscape_for,
    optimizer_config,
    parameter_dtype,
    run_keys,
    run_record,
    start_point,
)
from sigmascope.optimizers.step import Proposal, Row, Step, finite_mean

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
    # Trailing, with defaults, so that building one from the seven fields above and reading
    # them by name keep working: what a scalar log or a live table needs of the record's row.
    evaluations: int = 0  # cumulative candidate evaluations after iteration t (the record's)
    wall_time: float = 0.0  # cumulative wall-clock seconds after iteration t (the record's)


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
    ``start`` may be a file or a ``warm_start.WarmStart`` (a policy trained elsewhere): the
    record then says it was warm-started, and from what (``optimizers.warm_start``).

    ``stop_at``: end the run early, at the first iteration t >= 1 whose mean has a fitness of at
    least this (methods "trained to a common return", Lehman et al. 2018): that mean becomes the
    final mean, with the fitness just measured, and the record has t iterations. On a noisy
    landscape ``stop_patience`` k > 1 asks for the means of k iterations in a row to reach it,
    so that one lucky episode does not end the run.

    An optimizer that says it has stopped after a tell (``Optimizer.stopped``, e.g. CMA-ES on
    pycma's ``tolfun``) ends the run the same way: the next iteration only measures the final
    mean, the record has the iterations run, and ``run["stopped"]`` names the criteria that fired.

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
    check_budget(iterations, population_every, mean_every)
    stopping = StopRule(stop_at, stop_patience)
    if not isinstance(checkpoint_every, int) or checkpoint_every < 1:
        raise OptimizerError(f"checkpoint_every must be an integer >= 1, got {checkpoint_every!r}")
    optimizer, landscape, dtype, (theta0, warm), (optimizer_key, eval_key, surrogate_key) = _prepared(
        optimizer, landscape, seed, start, dtype, swept)
    state = optimizer.init(theta0, optimizer_key, **swept)
    evaluate = (backend or LocalBackend()).evaluator(landscape, eval_key, optimizer)
    saver = None
    if checkpoint is not None:
        options = {"iterations": iterations, "population_every": population_every, "mean_every": mean_every,
                   "stop_at": stop_at, "stop_patience": stop_patience, "dtype": str(np.dtype(dtype)), "swept": swept}
        identity = checkpoints.fingerprint(landscape.config(), optimizer.config(), seed, np.asarray(theta0), options)
        saver = Checkpointer(Path(checkpoint), checkpoint_every, identity)
    loop = _AskTellLoop(optimizer, landscape, _ask_tell_step(optimizer, landscape, surrogate_key, evaluate),
                        Recorder(mean_every, population_every, replay=not optimizer.jittable), stopping,
                        saver, watch, progress)
    final = loop.run(state, iterations)
    return run_record(
        landscape, optimizer_config(optimizer, landscape, iterations, swept), seed,
        {**loop.recorder.arrays(final.state.mean, final.t), **warm_start.record_arrays(warm)}, final.fitness,
        final.expected_fitness, runner="ask-tell", wall_time="measured per iteration", backend=evaluate.describe(),
        **warm_start.record_run(warm),
        **({"resumed_at": loop.first} if loop.first else {}),
        **({"stop_at": float(stop_at), "stopped_early": final.reached} if stop_at is not None else {}),
        **({"stopped": final.stopped} if final.stopped else {}),
        landscape_state=final.landscape_state,
    )


def _prepared(optimizer: Optimizer, landscape: Landscape, seed, start, dtype, swept):
    """The optimizer and the landscape as they run on each other (``landscape_for``: a surrogate
    stepping with the run's rule), the parameters' dtype, the start point and its warm start
    (``warm_start.resolved``: None unless it came from a file), and the run's keys; or the error
    that says why not."""
    check_seed(seed)
    optimizer = optimizer.for_landscape(landscape)
    optimizer.check_overrides(swept)
    landscape = landscape_for(optimizer, landscape, swept)
    dtype = optimizer.parameter_dtype(parameter_dtype(dtype), epsilons(swept))
    start, warm = warm_start.resolved(start, landscape.dimension)
    theta0 = start_point(landscape, start, jnp, dtype)
    keys = run_keys(seed)
    check_surrogates(optimizer, [landscape])
    return optimizer, landscape, dtype, (theta0, warm), keys


class StopRule:
    """Stop at the first iteration t >= 1 after ``patience`` means in a row reached ``level``."""

    def __init__(self, level: float | None, patience: int = 1):
        if not isinstance(patience, int) or patience < 1:
            raise OptimizerError(f"stop_patience must be an integer >= 1, got {patience!r}")
        self.level, self.patience = level, patience
        self.reached = 0  # iterations in a row whose mean reached the level

    def update(self, t: int, fitness_at_mean) -> bool:
        """Count iteration t's fitness at the mean; True when the run should stop here."""
        reached = self.level is not None and t > 0 and float(fitness_at_mean) >= self.level
        self.reached = self.reached + 1 if reached else 0
        return self.reached >= self.patience


class Checkpointer:
    """Where a run's checkpoint lives, how often it is written, and which run it belongs to."""

    def __init__(self, path: Path, every: int, identity: dict):
        self.path, self.every, self.identity = path, every, identity

    def due(self, done: int, iterations: int) -> bool:
        return done % self.every == 0 and done < iterations


class _Final(NamedTuple):
    t: int  # iterations recorded
    state: Any  # the state whose mean is the final mean
    fitness: float
    expected_fitness: float
    landscape_state: dict | None  # the stateful landscape's state the final fitness was measured with
    reached: bool = False  # stop_at's level was reached before the budget
    stopped: dict | None = None  # the optimizer's own criteria that ended the run before the budget


class _AskTellLoop:
    """The loop and the little it changes as it goes: the state, the recorder, the stopping
    counter, and what a checkpoint would hold right now (``committed``)."""

    def __init__(self, optimizer, landscape, step: Step, recorder: Recorder, stopping: StopRule,
                 saver: Checkpointer | None, watch, progress):
        self.optimizer, self.landscape, self.step, self.recorder = optimizer, landscape, step, recorder
        self.stopping, self.saver, self.watch, self.progress = stopping, saver, watch, progress
        self.first, self.spent = 0, 0.0

    def run(self, state, iterations: int) -> _Final:
        if self.saver is not None and self.saver.path.exists():
            state = self._resume(state)
        # What a checkpoint holds: the iterations done, the state after their last tell and the
        # stopping counter then, assigned as one tuple at the end of an iteration, so that a
        # Ctrl-C anywhere in one saves the run as it was before it.
        self.committed = (self.first, state, self.stopping.reached)
        self.began = time.perf_counter() - self.spent
        try:
            for t in range(self.first, iterations + 1):
                landscape_state = self.landscape.state()  # of a stateful landscape, as this evaluation sees it
                stopped = self.optimizer.stopped(state) if t < iterations else None  # after the last tell
                proposal = self.step.propose(state, t)
                reached = self.stopping.update(t, proposal.fitness_at_mean) and t < iterations
                if reached or stopped or t == iterations:
                    return self._final(t, proposal, landscape_state)._replace(reached=reached, stopped=stopped)
                state = self._record(t, proposal)
                self.committed = (t + 1, state, self.stopping.reached)
                if self.saver is not None and self.saver.due(t + 1, iterations):
                    self._save()
                if self.progress is not None:
                    self.progress(t + 1, iterations)
        except KeyboardInterrupt:  # Ctrl-C leaves a checkpoint to resume from
            if self.saver is not None:
                self._save()
            raise

    def _record(self, t: int, proposal: Proposal):
        """Tell the proposal; record the iteration; show it to the watcher."""
        state, row, _ = self.step.advance(proposal)
        wall_time = time.perf_counter() - self.began
        self.recorder.add(t, row, proposal, wall_time)
        if self.watch is not None:
            self.watch(_iteration(t, row, proposal, wall_time))
        return state

    def _final(self, t: int, proposal: Proposal, landscape_state) -> _Final:
        """As in the fused driver, the last step only evaluates the final mean."""
        if self.optimizer.jittable:  # a pure tell: its Info is the fused driver's number
            expected = float(self.step.tell(proposal.state, proposal.candidates, proposal.fitness)[1].expected_fitness)
        else:  # a stateful engine (pycma) must not be told a generation past the record
            expected = finite_mean(proposal.fitness)
        return _Final(t, proposal.state, float(proposal.fitness_at_mean), expected, landscape_state)

    def _resume(self, state):
        saver, recorder = self.saver, self.recorder
        resumed = checkpoints.load(saver.path, state, saver.identity, PER_ITERATION, {name: [] for name in KEPT})
        recorder.restore(resumed.history, resumed.kept, resumed.told)
        self.first, self.stopping.reached = resumed.meta["next"], resumed.meta["reached"]
        self.spent = resumed.meta["seconds"]
        self.step.evaluate.events.extend(resumed.meta["events"])
        self.landscape.load_state(resumed.meta["landscape_state"])
        state = resumed.state
        if recorder.told is not None:  # replay the engine: ask and tell again what it was told
            for t, fitness in enumerate(recorder.told):
                candidates, state = self.step.ask(state, t)
                state, _ = self.step.tell(state, candidates, fitness)
        return state

    def _save(self) -> None:
        done, state, reached = self.committed
        history, kept, told = self.recorder.until(done)
        meta = {"fingerprint": self.saver.identity, "next": done, "reached": reached,
                "seconds": time.perf_counter() - self.began, "landscape_state": self.landscape.state(),
                "events": self.step.evaluate.events}
        checkpoints.save(self.saver.path, meta, state, history, kept, told)


def _ask_tell_step(optimizer: Optimizer, landscape: Landscape, surrogate_key, evaluate) -> Step:
    """The shared step with jitted ask and tell (pycma's are plain Python)."""

    def ask(state):
        if optimizer.uses_surrogate:
            guide = landscape.surrogate_gradient(state.mean, jax.random.fold_in(surrogate_key, state.iteration))
            return optimizer.ask(state, guide)
        return optimizer.ask(state)

    tell = optimizer.tell
    if optimizer.jittable:
        ask, tell = jax.jit(ask), jax.jit(tell)
    return Step(ask=lambda state, t: ask(state), evaluate=evaluate, tell=tell, sigma_of=optimizer.sigma_of)


def _iteration(t: int, row: Row, proposal: Proposal, wall_time: float) -> Iteration:
    return Iteration(t, np.asarray(row.mean), float(np.asarray(row.sigma)), np.asarray(proposal.candidates),
                     np.asarray(proposal.fitness), float(row.fitness), float(row.expected_fitness),
                     int(np.asarray(row.evaluations)), float(wall_time))
