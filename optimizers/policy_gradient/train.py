"""The policy-gradient driver: a TRPO or PPO run (``methods``) on an episodic landscape, kept as
an ordinary run record, so that ``robustness``, ``report``, ``view`` and ``--log`` read it as they
read an ES run. It is the third driver beside the ask/tell (``optimizers.loop``) and the fused
one (``optimizers.fused``), and shares what they share: the run's keys (``run_setup.run_keys``),
the start point and seed checks, the growing record (``recorder.Recorder``), the stopping rule,
the checkpoints (``optimizers.checkpoint``) and the record's assembly (``run_setup.run_record``).

Per iteration t the record holds what an ES record holds, with these meanings:

- ``mean``: the mean network's parameters theta before the update (the deterministic policy,
  a point of the landscape), and ``fitness`` its fitness there, one evaluation of the landscape
  with the iteration's key, as the ES drivers measure their mean;
- ``expected_fitness``: the mean return of the training episodes that ended in the iteration's
  batch (the stochastic policy's; NaN when none ended);
- ``evaluations``: training episodes ended so far (``run["env_steps"]`` lists the environment
  steps so far, per iteration: the count the papers compare ES with);
- ``sigma``: 0 (the policy's noise is in action space, not parameter space; its
  ``log_std`` is in ``run["log_std"]`` after the last update), ``nonfinite``: 0.

The value network and the optimizers' states are not kept in the record (a checkpoint keeps
them): the record describes the policy. Observations reach the policy as the landscape gives
them (a ``jax:`` task's scaling included; a normalizing landscape's running statistics, which the
training rollouts update and the record keeps as its ``landscape_state``, as ES records keep
theirs), so the recorded theta is scored by the landscape exactly as trained. That is why the
observation normalization baselines' ``run.py`` gives MuJoCo envs (``VecNormalize``: statistics
updated at every step, clipped at 10) is not the trainer's own: statistics the landscape did not
score with would make the recorded theta another policy than the one trained. Its form is the
landscape's, which is the one baselines' ``trpo_mpi`` had before run.py (the policy's ``ob_rms``:
sums from a count of 0.01, std floored at 0.1, clipped at 5, updated after each batch); make a
``gym:`` landscape with ``normalize_observations`` for it. The returns are normalized here, as
``VecNormalize`` normalizes them (``normalize_returns``, ``normalization``): that changes only
what the learner sees, never the record's returns. Rollouts:
``rollouts`` and ``stepped_rollouts``; the state and the update: ``trainer``.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from sigmascope.landscapes.base import Episodic, Landscape, SteppedInJax
from sigmascope.optimizers import checkpoint as checkpoints
from sigmascope.optimizers import warm_start
from sigmascope.optimizers.base import OptimizerError
from sigmascope.optimizers.loop import Checkpointer, Iteration, StopRule
from sigmascope.optimizers.policy_gradient.methods import ENVIRONMENTS, PolicyGradient, method
from sigmascope.optimizers.policy_gradient.rollouts import JaxRollouts
from sigmascope.optimizers.policy_gradient.trainer import Trainer
from sigmascope.optimizers.recorder import KEPT, Recorder
from sigmascope.optimizers.records import PER_ITERATION, RunRecord
from sigmascope.optimizers.run_setup import (
    check_budget,
    check_seed,
    optimizer_config,
    run_keys,
    run_record,
    start_point,
)
from sigmascope.optimizers.step import Row

__all__ = ["ENVIRONMENTS", "rollouts_for", "train"]


def rollouts_for(landscape: Landscape, environments: int):
    """The rollout collector of ``landscape``: compiled for a ``SteppedInJax`` task (``jax:``),
    stepped from numpy for any other ``Episodic`` one (``gym:``, the humanoid, the MuJoCo
    pendulum; ``landscapes.base``), or an error naming what is episodic."""
    from sigmascope.optimizers.policy_gradient.stepped_rollouts import SteppedRollouts

    task = landscape.task
    if isinstance(task, SteppedInJax):
        return JaxRollouts(task, environments)
    if isinstance(task, Episodic):
        return SteppedRollouts(task, environments)
    raise OptimizerError(f"trpo and ppo train policies on episodic landscapes (jax: and gym: tasks, the humanoid, "
                         f"the MuJoCo pendulum); {landscape.name!r} is not one")


def train(trainer: str | PolicyGradient, landscape: Landscape, iterations: int, seed: int = 0, start=None,
          settings=None, environments: int | None = None, progress: Callable[[int, int], None] | None = None,
          stop_at: float | None = None, stop_patience: int = 1, mean_every: int = 1,
          watch: Callable[[Iteration], None] | None = None, checkpoint: str | os.PathLike | None = None,
          checkpoint_every: int = 20) -> RunRecord:
    """``iterations`` updates of ``trainer`` (``methods.TRPO()`` or ``PPO()``, or "trpo" or "ppo"
    with ``settings``, its ``TRPOSettings`` or ``PPOSettings``, and ``environments``; baselines'
    MuJoCo defaults by default) from ``start`` (default: the landscape's start): the policy's mean
    network starts there, its log-std (not a part of theta) at 0 whatever the start. ``start``
    may be a file or a ``warm_start.WarmStart``, a policy trained elsewhere: the record then says
    it was warm-started, and from what.

    ``stop_at``, ``stop_patience``, ``mean_every``, ``progress`` and ``watch`` are as for
    ``optimizers.run``: the first iteration t >= 1 after ``stop_patience`` means in a row scored
    at least ``stop_at`` ends the run, that mean being the final one. ``checkpoint`` (a file) is
    written every ``checkpoint_every`` iterations and on Ctrl-C; if it exists when the run starts,
    the run resumes from it and ends with the record an uninterrupted run would have made (wall
    times aside). A task whose episodes cannot be saved mid-run (``EpisodeSlots.snapshot``) is
    trained without checkpoints, and a warning says so."""
    chosen = method(trainer, settings, environments)
    check_budget(iterations, 0, mean_every)
    check_seed(seed)
    if not isinstance(checkpoint_every, int) or checkpoint_every < 1:
        raise OptimizerError(f"checkpoint_every must be an integer >= 1, got {checkpoint_every!r}")
    rollouts = rollouts_for(landscape, chosen.environments)
    start, warm = warm_start.resolved(start, landscape.dimension)
    theta0 = start_point(landscape, start, jnp)
    optimizer_key, eval_key, _ = run_keys(seed)
    saver = None
    if checkpoint is not None:
        options = {"iterations": iterations, "mean_every": mean_every, "stop_at": stop_at,
                   "stop_patience": stop_patience, "dtype": str(np.dtype(theta0.dtype))}
        identity = checkpoints.fingerprint(landscape.config(), chosen.config(), seed, np.asarray(theta0), options)
        saver = Checkpointer(Path(checkpoint), checkpoint_every, identity)
    run = _TrainingLoop(Trainer(chosen, rollouts, landscape, theta0, optimizer_key, eval_key),
                        Recorder(mean_every), StopRule(stop_at, stop_patience), saver, watch, progress)
    final = run.run(iterations)
    log_std = run.trainer.params.get("log_std")
    return run_record(
        landscape, optimizer_config(chosen, landscape, iterations, {}), seed,
        {**run.recorder.arrays(run.trainer.theta, len(run.env_steps)), **warm_start.record_arrays(warm)}, final,
        run.expected_fitness(), runner="policy-gradient", wall_time="measured per iteration",
        env_steps=list(run.env_steps), **warm_start.record_run(warm),
        log_std=None if log_std is None else np.asarray(log_std).tolist(),
        **({"resumed_at": run.first} if run.first else {}),
        **({"stop_at": float(stop_at), "stopped_early": run.reached} if stop_at is not None else {}),
        landscape_state=landscape.state() if rollouts.normalizer is not None else None)


class _TrainingLoop:
    """The loop and the little it changes as it goes: the trainer, the recorder, the episode
    and step counts, the stopping counter, and what a checkpoint would hold right now."""

    def __init__(self, trainer: Trainer, recorder: Recorder, stopping: StopRule, saver: Checkpointer | None,
                 watch, progress):
        self.trainer, self.recorder, self.stopping = trainer, recorder, stopping
        self.watch, self.progress = watch, progress
        self.saver = saver if saver is None or self._saveable() else None
        self.first, self.spent, self.episodes, self.env_steps, self.reached = 0, 0.0, 0, [], False

    def _saveable(self) -> bool:
        if self.trainer.state()["collector"] is not None:
            return True
        import warnings

        warnings.warn(f"{self.trainer.landscape.name}'s episodes cannot be saved mid-run: this "
                      f"{self.trainer.method.name} run writes no checkpoint, and a stopped one is run again",
                      stacklevel=4)
        return False

    def run(self, iterations: int) -> float:
        """The run to its end; the final mean's fitness."""
        if self.saver is not None and self.saver.path.exists():
            self._resume()
        self.committed = self._commit(self.first)
        began = time.perf_counter() - self.spent
        try:
            for t in range(self.first, iterations + 1):
                fitness = self.trainer.score(t)
                self.reached = self.stopping.update(t, fitness) and t < iterations
                if self.reached or t == iterations:
                    return fitness
                theta = self.trainer.theta
                returns, steps = self.trainer.iteration(t, iterations)
                self.episodes += int(returns.size)
                self.env_steps.append((self.env_steps[-1] if self.env_steps else 0) + steps)
                row = Row(theta, 0.0, fitness, float(returns.mean()) if returns.size else np.nan, 0, self.episodes)
                wall_time = time.perf_counter() - began
                self.recorder.add_row(t, row, wall_time)
                self.committed = self._commit(t + 1)
                if self.saver is not None and self.saver.due(t + 1, iterations):
                    self._save(began)
                if self.watch is not None:
                    self.watch(Iteration(t, theta, 0.0, np.zeros((0, theta.size)), np.zeros(0), fitness,
                                         row.expected_fitness, self.episodes, wall_time))
                if self.progress is not None:
                    self.progress(t + 1, iterations)
        except KeyboardInterrupt:  # Ctrl-C leaves a checkpoint to resume from
            if self.saver is not None:
                self._save(began)
            raise

    def expected_fitness(self) -> float:
        """The final expected fitness: the last batch's ended episodes' mean return."""
        history = self.recorder.history["expected_fitness"]
        return float(history[-1]) if history else float("nan")

    def _commit(self, done: int) -> tuple:
        """What a checkpoint holds after ``done`` iterations: assigned as one tuple at the end of
        an iteration, so that a Ctrl-C anywhere in one saves the run as it was before it."""
        return (done, self.trainer.state(), self.stopping.reached, self.episodes, list(self.env_steps),
                self.trainer.landscape.state())

    def _save(self, began: float) -> None:
        done, state, reached, episodes, env_steps, landscape_state = self.committed
        history, kept, _ = self.recorder.until(done)
        meta = {"fingerprint": self.saver.identity, "next": done, "reached": reached,
                "seconds": time.perf_counter() - began, "landscape_state": landscape_state, "events": [],
                "env_steps": env_steps}
        checkpoints.save(self.saver.path, meta, state, history, kept, None)

    def _resume(self) -> None:
        saver, trainer = self.saver, self.trainer
        resumed = checkpoints.load(saver.path, trainer.state(), saver.identity, PER_ITERATION, KEPT)
        meta = resumed.meta
        env_steps = meta.get("env_steps")
        if (not isinstance(env_steps, list) or len(env_steps) != meta["next"]
                or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in env_steps)
                or env_steps != sorted(env_steps)):
            raise checkpoints.CheckpointError(f"{saver.path} is not a valid checkpoint: its env_steps are not "
                                              f"{meta['next']} growing step counts")
        try:
            trainer.load(resumed.state)
        except ValueError as error:
            raise checkpoints.CheckpointError(f"{saver.path} is not a valid checkpoint: {error}") from None
        self.recorder.restore(resumed.history, resumed.kept, None)
        self.first, self.stopping.reached, self.spent = meta["next"], meta["reached"], meta["seconds"]
        self.env_steps = env_steps
        evaluations = resumed.history["evaluations"]
        self.episodes = int(evaluations[-1]) if len(evaluations) else 0
        trainer.landscape.load_state(meta["landscape_state"])
