"""Return normalization for the policy-gradient baselines, as OpenAI baselines' ``VecNormalize``
(``common/vec_env/vec_normalize.py``) gives it to every algorithm ``baselines/run.py`` runs on a
MuJoCo env (ppo2 and trpo_mpi alike; ``build_env`` wraps ``env_type == 'mujoco'`` in
``VecNormalize(env, use_tf=True)``).

Each of the N environments keeps a running discounted return, ret_n <- gamma ret_n + r_n, and a
running variance of those returns over all environments and steps is kept with Chan et al.'s
parallel update (``common/running_mean_std.py``: mean 0, variance 1 and a count of 1e-4 to
start, each step's N values one batch of moments). At every step, after the update, the reward
the learner sees is

    r_n / sqrt(var + 1e-8), clipped to [-clip_rewards, clip_rewards],

and ret_n is zeroed where the episode ended (baselines' ``news``: a termination or a time-limit
truncation alike). The returns are scaled, not centred: the mean is kept but never subtracted.
Only the training signal changes (the value targets, and with them PPO's value clipping, which
then acts on returns of order 1); a run record's fitness and its training episodes' returns stay
in the environment's units.

Observations are normalized by the landscape, not here: see ``train``'s module docstring.

Units: ``discounted`` in the environment's reward units (a return); ``mean`` the same; ``var``
their square; ``count`` a number of (environment, step) samples.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

RETURN_EPSILON = 1e-8  # VecNormalize's epsilon, beside var under the square root
START_COUNT = 1e-4  # RunningMeanStd's epsilon: the pseudo-count of its start (mean 0, var 1)


class ReturnStatistics(NamedTuple):
    """The running state of the return normalization between two batches."""

    discounted: jnp.ndarray  # (N,) each environment's discounted return so far in its episode
    mean: jnp.ndarray  # () running mean of the discounted returns (kept, not subtracted)
    var: jnp.ndarray  # () their running (population) variance
    count: jnp.ndarray  # () samples counted, from START_COUNT

    @classmethod
    def start(cls, environments: int, dtype) -> ReturnStatistics:
        """VecNormalize's at reset: no return yet, RunningMeanStd(epsilon=1e-4, shape=())."""
        return cls(jnp.zeros(environments, dtype), jnp.zeros((), dtype), jnp.ones((), dtype),
                   jnp.asarray(START_COUNT, dtype))


def _with_moments(statistics: ReturnStatistics, values) -> ReturnStatistics:
    """``statistics`` with the batch ``values`` (N,) added (Chan, Golub & LeVeque 1979's pairwise
    combination, as ``update_mean_var_count_from_moments``)."""
    batch_mean, batch_var, batch_count = jnp.mean(values), jnp.var(values), values.shape[0]
    delta = batch_mean - statistics.mean
    total = statistics.count + batch_count
    mean = statistics.mean + delta * batch_count / total
    squares = (statistics.var * statistics.count + batch_var * batch_count
               + delta ** 2 * statistics.count * batch_count / total)
    return statistics._replace(mean=mean, var=squares / total, count=total)


@jax.jit
def normalized_rewards(rewards, ended, statistics: ReturnStatistics, gamma, clip):
    """(scaled rewards (T, N), statistics after the T steps) for a batch's raw ``rewards`` (T, N)
    and ``ended`` flags (T, N), step by step as ``VecNormalize.step_wait``; ``gamma`` the
    discount of the running returns (baselines': VecNormalize's default 0.99, the algorithms'
    gamma at their MuJoCo defaults), ``clip`` the bound of a scaled reward."""

    def step(carry: ReturnStatistics, row):
        reward, done = row
        carry = carry._replace(discounted=carry.discounted * gamma + reward)
        carry = _with_moments(carry, carry.discounted)
        scaled = jnp.clip(reward / jnp.sqrt(carry.var + RETURN_EPSILON), -clip, clip)
        return carry._replace(discounted=jnp.where(done, 0.0, carry.discounted)), scaled

    statistics, scaled = jax.lax.scan(step, statistics, (rewards, jnp.asarray(ended, bool)))
    return scaled, statistics
