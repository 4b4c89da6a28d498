"""Training a policy-gradient baseline (TRPO or PPO) on an episodic landscape, kept as an
ordinary run record, so that ``robustness``, ``report``, ``view`` and ``--log`` read it as they
read an ES run.

Per iteration t the record holds what an ES record holds, with these meanings:

- ``mean``: the mean network's parameters theta before the update (the deterministic policy,
  a point of the landscape), and ``fitness`` its fitness there, one evaluation of the landscape
  with the iteration's key, as the ES runners measure their mean;
- ``expected_fitness``: the mean return of the training episodes that ended in the iteration's
  batch (the stochastic policy's; NaN when none ended);
- ``evaluations``: training episodes ended so far (``run["env_steps"]`` lists the environment
  steps so far, per iteration: the count the issue compares ES with);
- ``sigma``: 0 (the policy's noise is in action space, not parameter space; its
  ``log_std`` is in ``run["log_std"]`` after the last update), ``nonfinite``: 0.

The value network and the optimizers' states are not kept: the record describes the policy.
Observations reach the policy as the landscape gives them (a ``jax:`` task's scaling included;
a normalizing landscape's running statistics, which the training rollouts update and the record
keeps as its ``landscape_state``, as ES records keep theirs), so the recorded theta is scored by
the landscape exactly as trained. Rollouts: ``rollouts`` and ``stepped_rollouts``.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from sigmascope.landscapes.base import Landscape
from sigmascope.optimizers.base import OptimizerError
from sigmascope.optimizers.loop import StopRule
from sigmascope.optimizers.policy_gradient.advantages import MLP, Batch, gae
from sigmascope.optimizers.policy_gradient.ppo import PPOSettings, ppo_init, ppo_update
from sigmascope.optimizers.policy_gradient.rollouts import JaxRollouts
from sigmascope.optimizers.policy_gradient.trpo import TRPOSettings, fit_value, trpo_step, value_optimizer
from sigmascope.optimizers.records import RunRecord
from sigmascope.optimizers.run_setup import check_budget, check_seed, versions

METHODS = {"trpo": TRPOSettings, "ppo": PPOSettings}
ENVIRONMENTS = 8  # parallel environments of a batch (baselines runs one per MPI worker)


def rollouts_for(landscape: Landscape, environments: int):
    """The rollout collector of ``landscape``: compiled for a ``SteppedInJax`` task (``jax:``),
    stepped from numpy for any other ``Episodic`` one (``gym:``, the humanoid, the MuJoCo
    pendulum; ``landscapes.base``), or an error naming what is episodic."""
    from sigmascope.landscapes.base import Episodic, SteppedInJax
    from sigmascope.optimizers.policy_gradient.stepped_rollouts import SteppedRollouts

    task = landscape.task
    if isinstance(task, SteppedInJax):
        return JaxRollouts(task, environments)
    if isinstance(task, Episodic):
        return SteppedRollouts(task, environments)
    raise OptimizerError(f"trpo and ppo train policies on episodic landscapes (jax: and gym: tasks, the humanoid, "
                         f"the MuJoCo pendulum); {landscape.name!r} is not one")


def train(method: str, landscape: Landscape, iterations: int, seed: int = 0, start=None, settings=None,
          environments: int = ENVIRONMENTS, progress: Callable[[int, int], None] | None = None,
          stop_at: float | None = None, stop_patience: int = 1) -> RunRecord:
    """``iterations`` updates of ``method`` ("trpo" or "ppo", with ``settings``: its Settings,
    baselines' MuJoCo defaults by default) from ``start`` (default: the landscape's start), each
    on a batch of ``environments`` x (transitions per update / environments) steps.
    ``stop_at`` and ``stop_patience`` end the run early as ``optimizers.run``'s do (the first
    iteration t >= 1 after ``stop_patience`` means in a row scored at least ``stop_at``: that
    mean is the final one, and the record has t iterations)."""
    if method not in METHODS:
        raise OptimizerError(f"unknown policy-gradient method {method!r}; valid: {', '.join(METHODS)}")
    check_budget(iterations, 0)
    check_seed(seed)
    settings = settings or METHODS[method]()
    if not isinstance(settings, METHODS[method]):
        raise OptimizerError(f"{method} takes {METHODS[method].__name__}, got {type(settings).__name__}")
    if start is not None and np.shape(start) != (landscape.dimension,):
        raise OptimizerError(f"start must have shape ({landscape.dimension},), got {np.shape(start)}")
    if not isinstance(environments, int) or environments < 1:
        raise OptimizerError(f"environments must be an integer >= 1, got {environments!r}")
    rollouts = rollouts_for(landscape, environments)
    per_update = settings.timesteps_per_batch if method == "trpo" else settings.nsteps
    steps = max(1, per_update // environments)
    trainer = _Trainer(method, settings, rollouts, landscape, steps, seed, start)
    stopping = StopRule(stop_at, stop_patience)
    rows, began = [], time.perf_counter()
    for t in range(iterations + 1):
        fitness = trainer.score(t)
        if stopping.update(t, fitness) or t == iterations:
            record = trainer.record(rows, fitness, iterations)
            if stop_at is not None:
                record.run.update(stop_at=float(stop_at), stopped_early=t < iterations)
            return record
        rows.append(trainer.iteration(t, iterations, fitness, began))
        if progress:
            progress(t + 1, iterations)


_compiled_gae = jax.jit(gae)  # outside jit its scan would compile again at every call


@functools.lru_cache(maxsize=64)
def _value_fn(value_net: MLP):
    """One value function object per network shape (a static argument of the updates: equal
    shapes reuse their compiled programs)."""
    return value_net.values


@functools.lru_cache(maxsize=64)
def _compiled_values(value_net: MLP):
    return jax.jit(_value_fn(value_net))


class _Trainer:
    """The state of one training run: policy and value parameters, optimizer states, keys."""

    def __init__(self, method, settings, rollouts: JaxRollouts, landscape, steps, seed, start):
        self.method, self.settings, self.rollouts, self.landscape = method, settings, rollouts, landscape
        self.steps, self.seed = steps, int(seed)
        dtype = jnp.result_type(float)
        theta = jnp.asarray(landscape.start if start is None else start, dtype)
        log_std = jnp.zeros(rollouts.action_size, dtype)
        self.params = {"theta": theta} if rollouts.discrete else {"theta": theta, "log_std": log_std}
        observations = rollouts.policy.sizes[0]
        self.value_net = MLP((observations, *settings.hidden_sizes, 1))
        key = jax.random.key(seed)
        value_key, start_key, self.key = jax.random.split(key, 3)
        self.value_params = self.value_net.init(value_key, dtype)
        self.environments = rollouts.start(start_key)
        # The optimizers' states from the start, so the first update compiles the same program as the rest.
        self.opt_state = ppo_init(self.params, self.value_params, settings) if method == "ppo" else \
            value_optimizer(settings).init(self.value_params)
        self.collect = rollouts.collector()
        # A pure-JAX landscape scores the mean in one compiled call (not one compilation per iteration).
        self.compiled_fitness = jax.jit(landscape.fitness_fn) if landscape.pure_jax else None
        self.values = _compiled_values(self.value_net)
        self.episodes = self.env_steps = 0
        self.env_steps_so_far: list[int] = []

    def score(self, t: int) -> float:
        """The fitness of iteration t's mean (the deterministic policy), with t's evaluation key."""
        evaluation_key = jax.random.split(jax.random.fold_in(self.key, t), 3)[2]
        theta = np.asarray(self.params["theta"])
        if self.compiled_fitness is not None:
            return float(np.asarray(self.compiled_fitness(theta[None], evaluation_key))[0])
        return float(np.asarray(self._scoring().fitness(theta[None], evaluation_key))[0])

    def iteration(self, t: int, iterations: int, fitness: float, began: float) -> dict:
        """Iteration t's batch and update, and its row of the record."""
        collect_key, update_key, _ = jax.random.split(jax.random.fold_in(self.key, t), 3)
        theta = np.asarray(self.params["theta"])
        self.environments, trajectory = self.collect(self.params, self.environments, collect_key, self.steps)
        if self.rollouts.normalizer is not None:  # the batch's raw observations, after it ran on frozen ones
            self.rollouts.normalizer.include_sums(*self.rollouts.sums)
        batch = self._batch(trajectory)
        if not all(bool(np.isfinite(np.asarray(x)).all()) for x in (batch.observations, batch.advantages)):
            raise OptimizerError(f"{self.method} diverged at iteration {t}: non-finite observations or returns in "
                                 "its batch (the policy's outputs or the environment's state overflowed)")
        self._update(batch, update_key, t, iterations)
        ended = np.asarray(trajectory.episode_returns)
        ended = ended[np.isfinite(ended)]
        self.episodes += int(ended.size)
        self.env_steps += int(np.prod(trajectory.rewards.shape))
        self.env_steps_so_far.append(self.env_steps)
        return {"mean": theta, "fitness": fitness, "expected_fitness": float(ended.mean()) if ended.size else np.nan,
                "evaluations": self.episodes, "wall_time": time.perf_counter() - began}

    def _scoring(self) -> Landscape:
        """The landscape that scores the mean: with observation statistics, frozen at the
        current ones (an evaluation must not teach them; the rollouts do)."""
        if self.rollouts.normalizer is None:
            return self.landscape
        return self.landscape.task.frozen(self.landscape.task.state())

    def _batch(self, trajectory) -> Batch:
        steps, count = trajectory.rewards.shape
        flat = trajectory.observations.reshape(steps * count, -1)
        values = self.values(self.value_params, flat).reshape(steps, count)
        following = self.values(self.value_params, trajectory.next_observations.reshape(steps * count, -1))
        gamma, lam = self.settings.gamma, self.settings.lam
        advantages, returns = _compiled_gae(trajectory.rewards, values, following.reshape(steps, count),
                                            trajectory.terminated, trajectory.ended, gamma, lam)
        actions = trajectory.actions.reshape(steps * count, *trajectory.actions.shape[2:])
        return Batch(flat, actions, trajectory.log_probs.ravel(), advantages.ravel(), returns.ravel())

    def _update(self, batch: Batch, key, t: int, iterations: int) -> None:
        if self.method == "trpo":
            policy_key, value_key = jax.random.split(key)
            self.params, _ = trpo_step(self.params, batch, self.rollouts.outputs, self.settings)
            self.value_params, self.opt_state, _ = fit_value(self.value_params, _value_fn(self.value_net),
                                                             batch.observations, batch.returns, value_key,
                                                             self.settings, self.opt_state)
        else:  # ppo2 anneals its learning rate linearly to 0 over the run
            self.params, self.value_params, self.opt_state, _ = ppo_update(
                self.params, self.value_params, self.opt_state, batch, self.rollouts.outputs, _value_fn(self.value_net),
                key, self.settings, learning_rate_fraction=1.0 - t / iterations)

    def record(self, rows: list[dict], final: float, budget: int) -> RunRecord:
        """The run record of ``rows``, ending at the current mean, whose fitness is ``final``."""
        theta, iterations = np.asarray(self.params["theta"]), len(rows)
        arrays = {name: np.asarray([row[name] for row in rows]) for name in ("fitness", "expected_fitness",
                                                                            "evaluations", "wall_time")}
        arrays.update(mean=np.stack([row["mean"] for row in rows]), sigma=np.zeros(iterations),
                      nonfinite=np.zeros(iterations, int), final_mean=theta)
        config = {"name": self.method, **self.settings._asdict(), "sigma": None, "iterations": budget,
                  "environments": self.rollouts.count, "steps_per_environment": self.steps,
                  "population_size": self.rollouts.count * self.steps}
        config["hidden_sizes"] = list(config["hidden_sizes"])
        log_std = self.params.get("log_std")
        run = {"runner": "policy-gradient", "wall_time": "measured per iteration", **versions(),
               "env_steps": self.env_steps_so_far,
               "log_std": None if log_std is None else np.asarray(log_std).tolist()}
        return RunRecord(landscape=self.landscape.config(), optimizer=config, seed=self.seed,
                         arrays=arrays, final_fitness=final,
                         final_expected_fitness=float(arrays["expected_fitness"][-1]), run=run,
                         landscape_state=self.landscape.task.state() if self.rollouts.normalizer is not None else None)
