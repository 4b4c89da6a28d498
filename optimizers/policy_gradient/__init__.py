"""Policy-gradient baselines to set beside evolution strategies: TRPO as OpenAI baselines'
``trpo_mpi`` and PPO as its ``ppo2`` run them on MuJoCo.

Only the algorithms' core lives here, pure functions of a batch of transitions; collecting the
rollouts and the training loop are the caller's. One TRPO iteration, for instance:

    >>> advantages, returns = gae(rewards, values, next_values, terminated, ended, settings.gamma, settings.lam)
    >>> batch = Batch(observations, actions, log_probs, advantages.ravel(), returns.ravel())
    >>> params, info = trpo_step(params, batch, policy_net.outputs, settings)
    >>> value_params, value_state, _ = fit_value(value_params, value_net.values, observations, returns.ravel(),
    ...                                         key, settings, value_state)

(the (T, N) arrays flattened alike, row t * N + n for step t of environment n).
"""

from sigmascope.optimizers.policy_gradient.advantages import MLP, Batch, gae, standardized
from sigmascope.optimizers.policy_gradient.distributions import (
    Categorical,
    DiagonalGaussian,
    is_discrete,
    policy_distribution,
)
from sigmascope.optimizers.policy_gradient.ppo import PPOSettings, ppo_init, ppo_losses, ppo_optimizer, ppo_update
from sigmascope.optimizers.policy_gradient.trpo import (
    TRPOSettings,
    conjugate_gradient,
    fit_value,
    trpo_step,
    value_optimizer,
)

__all__ = [
    "MLP",
    "Batch",
    "Categorical",
    "DiagonalGaussian",
    "PPOSettings",
    "TRPOSettings",
    "conjugate_gradient",
    "fit_value",
    "gae",
    "is_discrete",
    "policy_distribution",
    "ppo_init",
    "ppo_losses",
    "ppo_optimizer",
    "ppo_update",
    "standardized",
    "trpo_step",
    "value_optimizer",
]
