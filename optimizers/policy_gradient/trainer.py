"""One policy-gradient training run's state and its iteration: the policy's and the value
network's parameters, the optimizers' states, the environments between two batches and the
return normalization's running statistics (``normalization.ReturnStatistics``), as one
pytree (``state``), so that the driver (``policy_gradient.train``) checkpoints it as the ask/tell
driver checkpoints an optimizer's state.

Randomness, from the run's keys (``run_setup.run_keys``, as every driver takes them): the
first (the optimizer's) gives the value network's initial weights, the environments' first
resets and the training key, whose ``fold_in(·, t)`` iteration t splits into the batch's
collection key and its update key; the second (the landscape's evaluations) scores iteration t's
mean with ``fold_in(eval_key, t)``, the key the ES drivers evaluate their mean with.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from sigmascope.landscapes.base import Landscape
from sigmascope.optimizers.base import OptimizerError
from sigmascope.optimizers.policy_gradient.advantages import MLP, Batch, gae
from sigmascope.optimizers.policy_gradient.methods import TRPO, PolicyGradient
from sigmascope.optimizers.policy_gradient.normalization import ReturnStatistics, normalized_rewards
from sigmascope.optimizers.policy_gradient.ppo import ppo_init, ppo_update
from sigmascope.optimizers.policy_gradient.trpo import fit_value, trpo_step, value_optimizer

_compiled_gae = jax.jit(gae)  # outside jit its scan would compile again at every call


@functools.lru_cache(maxsize=64)
def _value_fn(value_net: MLP):
    """One value function object per network shape (a static argument of the updates: equal
    shapes reuse their compiled programs)."""
    return value_net.values


@functools.lru_cache(maxsize=64)
def _compiled_values(value_net: MLP):
    return jax.jit(_value_fn(value_net))


class Trainer:
    """The state of one training run, and what an iteration does to it."""

    def __init__(self, method: PolicyGradient, rollouts, landscape: Landscape, theta0, optimizer_key, eval_key):
        self.method, self.rollouts, self.landscape = method, rollouts, landscape
        self.eval_key = eval_key
        dtype = theta0.dtype
        log_std = jnp.zeros(rollouts.action_size, dtype)
        self.params = {"theta": theta0} if rollouts.discrete else {"theta": theta0, "log_std": log_std}
        self.value_net = MLP((rollouts.policy.sizes[0], *method.hidden_sizes, 1))
        value_key, start_key, self.key = jax.random.split(optimizer_key, 3)
        self.value_params = self.value_net.init(value_key, dtype)
        self.environments = rollouts.start(start_key)
        self.return_statistics = ReturnStatistics.start(rollouts.count, jnp.result_type(float))
        # The optimizers' states from the start, so the first update compiles the same program as the rest.
        self.opt_state = value_optimizer(method).init(self.value_params) if isinstance(method, TRPO) else \
            ppo_init(self.params, self.value_params, method)
        self.collect = rollouts.collector()
        # A pure-JAX landscape scores the mean in one compiled call (not one compilation per iteration).
        self.compiled_fitness = jax.jit(landscape.fitness_fn) if landscape.pure_jax else None
        self.values = _compiled_values(self.value_net)

    @property
    def theta(self) -> np.ndarray:
        return np.asarray(self.params["theta"])

    def state(self) -> dict:
        """Everything the next iteration reads, as a pytree of arrays (a checkpoint's leaves);
        None for the collector's part when its environments cannot be saved."""
        return {"params": self.params, "value_params": self.value_params, "opt_state": self.opt_state,
                "environments": self.environments, "collector": self.rollouts.snapshot(),
                "return_statistics": self.return_statistics._asdict()}

    def load(self, state: dict) -> None:
        """Continue from ``state`` (a ``state()`` restored from a checkpoint)."""
        self.params, self.value_params, self.opt_state = state["params"], state["value_params"], state["opt_state"]
        self.environments = type(self.environments)(*state["environments"])
        self.return_statistics = ReturnStatistics(**state["return_statistics"])
        self.rollouts.restore(state["collector"])

    def score(self, t: int) -> float:
        """The fitness of the current mean (the deterministic policy), with iteration t's evaluation key."""
        key = jax.random.fold_in(self.eval_key, t)
        theta = self.theta[None]
        if self.compiled_fitness is not None:
            return float(np.asarray(self.compiled_fitness(theta, key))[0])
        return float(np.asarray(self._scoring().fitness(theta, key))[0])

    def iteration(self, t: int, iterations: int) -> tuple[np.ndarray, int]:
        """Iteration t's batch and update: (the returns of the episodes that ended in the batch,
        the environment steps it took)."""
        collect_key, update_key = jax.random.split(jax.random.fold_in(self.key, t))
        steps = self.method.steps_per_environment
        self.environments, trajectory = self.collect(self.params, self.environments, collect_key, steps)
        if self.rollouts.normalizer is not None:  # the batch's raw observations, after it ran on frozen ones
            self.rollouts.normalizer.include_sums(*self.rollouts.sums)
        batch = self._batch(trajectory)
        if not all(bool(np.isfinite(np.asarray(x)).all()) for x in (batch.observations, batch.advantages)):
            raise OptimizerError(f"{self.method.name} diverged at iteration {t}: non-finite observations or returns "
                                 "in its batch (the policy's outputs or the environment's state overflowed)")
        self._update(batch, update_key, t, iterations)
        ended = np.asarray(trajectory.episode_returns)
        return ended[np.isfinite(ended)], int(np.prod(trajectory.rewards.shape))

    def _scoring(self) -> Landscape:
        """The landscape that scores the mean: with observation statistics, frozen at the
        current ones (an evaluation must not teach them; the rollouts do)."""
        if self.rollouts.normalizer is None:
            return self.landscape
        return self.landscape.task.frozen(self.landscape.task.state())

    def _rewards(self, trajectory):
        """The rewards the learner sees: the batch's, scaled as ``normalization`` says when the
        method normalizes returns (the running statistics move on), else as the task gave them."""
        if not self.method.normalize_returns:
            return trajectory.rewards
        statistics = self.return_statistics
        rewards = jnp.asarray(trajectory.rewards, statistics.var.dtype)
        scaled, self.return_statistics = normalized_rewards(rewards, trajectory.ended, statistics,
                                                            self.method.gamma, self.method.clip_rewards)
        return scaled

    def _batch(self, trajectory) -> Batch:
        steps, count = trajectory.rewards.shape
        flat = trajectory.observations.reshape(steps * count, -1)
        values = self.values(self.value_params, flat).reshape(steps, count)
        following = self.values(self.value_params, trajectory.next_observations.reshape(steps * count, -1))
        gamma, lam = self.method.gamma, self.method.lam
        advantages, returns = _compiled_gae(self._rewards(trajectory), values, following.reshape(steps, count),
                                            trajectory.terminated, trajectory.ended, gamma, lam)
        actions = trajectory.actions.reshape(steps * count, *trajectory.actions.shape[2:])
        return Batch(flat, actions, trajectory.log_probs.ravel(), advantages.ravel(), returns.ravel())

    def _update(self, batch: Batch, key, t: int, iterations: int) -> None:
        method = self.method
        if isinstance(method, TRPO):
            _, value_key = jax.random.split(key)
            self.params, _ = trpo_step(self.params, batch, self.rollouts.outputs, method)
            self.value_params, self.opt_state, _ = fit_value(self.value_params, _value_fn(self.value_net),
                                                             batch.observations, batch.returns, value_key,
                                                             method, self.opt_state)
        else:  # ppo2 anneals its learning rate linearly to 0 over the run
            self.params, self.value_params, self.opt_state, _ = ppo_update(
                self.params, self.value_params, self.opt_state, batch, self.rollouts.outputs, _value_fn(self.value_net),
                key, method, learning_rate_fraction=1.0 - t / iterations)
