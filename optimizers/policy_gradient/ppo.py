"""PPO with the clipped surrogate (Schulman, Wolski, Dhariwal, Radford & Klimov 2017, "Proximal
Policy Optimization Algorithms", eq. 7 and 9), one update on a batch, as OpenAI baselines'
``ppo2`` runs it on MuJoCo (``ppo2/ppo2.py``, ``ppo2/model.py``).

Per minibatch, with r_i = exp(log pi_theta(a_i|s_i) - log pi_behaviour(a_i|s_i)) and the
minibatch's advantages standardized, (A - mean) / (std + 1e-8), the loss minimized is

    pg_loss = mean_i max(-A_i r_i, -A_i clip(r_i, 1 - eps, 1 + eps))
    vf_loss = 1/2 mean_i max((V_i - R_i)^2, (V_old,i + clip(V_i - V_old,i, -eps, eps) - R_i)^2)
    loss    = pg_loss - ent_coef mean_i H_i + vf_coef vf_loss,

eps the cliprange. The batch is shuffled afresh for each of ``noptepochs`` epochs and cut into
``nminibatches`` minibatches; each takes one step of a single Adam (eps 1e-5) over the policy and
value parameters together, after their gradients are clipped to global norm ``max_grad_norm``.

Where baselines and the paper differ, this module does as baselines:

- the value loss is clipped around the old predictions with the policy's cliprange (ppo2's
  ``vpredclipped``, not in the paper), and carries the factor 1/2; the clip is in the units of
  the returns the critic learns, which ``normalize_returns`` (on by default, as ``run.py``'s
  ``VecNormalize`` on MuJoCo; ``normalization``) scales to order 1: on raw returns of order 100
  the clip of 0.2 per update leaves the critic all but still;
- advantages are standardized per minibatch (not in the paper);
- gradients are clipped to global norm 0.5 and Adam's eps is 1e-5 (TF's, whose eps sits beside
  sqrt(v) before bias correction; optax's after it, a difference of size eps);
- the learning rate decays linearly to 0 over training (ppo2's MuJoCo ``lr=lambda f: 3e-4 * f``):
  the training loop passes f, the fraction of updates left, as ``learning_rate_fraction``;
- the logged ``approx_kl`` is ppo2's 1/2 mean (log r)^2, not the KL.

V_old, the behaviour's value predictions the clipping needs, is ``returns - advantages``: GAE's
returns are the advantages plus those predictions (ppo2 reverses it the same way, advs =
returns - values).
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import optax

from sigmascope.optimizers.base import hyperparameter
from sigmascope.optimizers.policy_gradient.advantages import Batch, standardized
from sigmascope.optimizers.policy_gradient.distributions import is_discrete, policy_distribution

ADVANTAGE_EPSILON = 1e-8  # ppo2/model.py: advs.std() + 1e-8
STATISTICS = ("policy_loss", "value_loss", "entropy", "approx_kl", "clip_fraction")


@dataclasses.dataclass(frozen=True)
class PPOSettings:
    """Baselines' MuJoCo defaults (``ppo2/defaults.py: mujoco()`` unless a help says otherwise),
    declared as the evolution strategies' hyperparameters are, so that ``sigmascope run
    --optimizer ppo`` takes each as a flag. Frozen and hashable: the update takes it as a static
    argument."""

    nsteps: int = hyperparameter(2048, "transitions per update, over all environments")
    nminibatches: int = hyperparameter(32, "minibatches per epoch (of 64 with 2048 transitions, the paper's "
                                           "Table 3)")
    noptepochs: int = hyperparameter(10, "epochs over each batch")
    lr: float = hyperparameter(3e-4, "Adam's learning rate at the start; it decays linearly to 0 over the run")
    cliprange: float = hyperparameter(0.2, "the clip of the probability ratio (and of the value change)")
    ent_coef: float = hyperparameter(0.0, "entropy bonus coefficient")
    vf_coef: float = hyperparameter(0.5, "the value loss's weight (ppo2.learn()'s default)")
    max_grad_norm: float | None = hyperparameter(0.5, "global gradient-norm clip (ppo2.learn()'s default)")
    gamma: float = hyperparameter(0.99, "discount factor per environment step")
    lam: float = hyperparameter(0.95, "GAE's lambda")
    adam_epsilon: float = hyperparameter(1e-5, "Adam's epsilon (ppo2/model.py)")
    clip_value: bool = hyperparameter(True, "clip the value loss as ppo2/model.py's vpredclipped (False: the "
                                            "paper's plain squared error)", command_line=False)
    hidden_sizes: tuple[int, ...] = hyperparameter((64, 64), "the value network's hidden widths, tanh "
                                                   "(common/models.mlp's default)", command_line=False)
    normalize_returns: bool = hyperparameter(True, "scale rewards by the running std of the discounted return, as "
                                                   "run.py's VecNormalize (normalization.py)", command_line=False)
    clip_rewards: float = hyperparameter(10.0, "bound of a scaled reward (VecNormalize's cliprew), with "
                                               "normalize_returns")


def ppo_optimizer(settings: PPOSettings = PPOSettings()) -> optax.GradientTransformation:
    """Global-norm clipping, then Adam with its learning rate injected into the state (so that
    ``ppo_update`` can anneal it without recompiling)."""
    clip = optax.identity() if settings.max_grad_norm is None else optax.clip_by_global_norm(settings.max_grad_norm)
    adam = optax.inject_hyperparams(optax.adam)(learning_rate=settings.lr, eps=settings.adam_epsilon)
    return optax.chain(clip, adam)


def ppo_init(params, value_params, settings: PPOSettings = PPOSettings()):
    """The optimizer state over (params, value_params), ``ppo_update``'s ``opt_state``."""
    return ppo_optimizer(settings).init((params, value_params))


def ppo_losses(params, value_params, batch: Batch, outputs_fn, value_fn, settings: PPOSettings = PPOSettings()):
    """(loss, statistics) on ``batch`` (a minibatch in ``ppo_update``), as the module writes it;
    statistics maps STATISTICS to scalars, the clip fraction being the share of |r - 1| > eps."""
    distribution = policy_distribution(params, outputs_fn, batch.observations, is_discrete(batch.actions))
    log_ratio = distribution.log_prob(batch.actions) - batch.log_probs
    ratio = jnp.exp(log_ratio)
    advantages = standardized(batch.advantages, ADVANTAGE_EPSILON)
    clipped_ratio = jnp.clip(ratio, 1.0 - settings.cliprange, 1.0 + settings.cliprange)
    policy_loss = jnp.mean(jnp.maximum(-advantages * ratio, -advantages * clipped_ratio))

    values = value_fn(value_params, batch.observations)
    squared_error = (values - batch.returns) ** 2
    if settings.clip_value:
        old_values = batch.returns - batch.advantages
        clipped_values = old_values + jnp.clip(values - old_values, -settings.cliprange, settings.cliprange)
        squared_error = jnp.maximum(squared_error, (clipped_values - batch.returns) ** 2)
    value_loss = 0.5 * jnp.mean(squared_error)

    entropy = jnp.mean(distribution.entropy())
    loss = policy_loss - settings.ent_coef * entropy + settings.vf_coef * value_loss
    clip_fraction = jnp.mean((jnp.abs(ratio - 1.0) > settings.cliprange).astype(ratio.dtype))
    statistics = dict(zip(STATISTICS, (policy_loss, value_loss, entropy, 0.5 * jnp.mean(log_ratio ** 2),
                                       clip_fraction)))
    return loss, statistics


def _with_learning_rate(opt_state, learning_rate):
    """``opt_state`` of ``ppo_optimizer`` with Adam's injected learning rate replaced."""
    clip_state, adam_state = opt_state
    current = adam_state.hyperparams["learning_rate"]
    hyperparams = {**adam_state.hyperparams, "learning_rate": jnp.asarray(learning_rate, current.dtype)}
    return clip_state, adam_state._replace(hyperparams=hyperparams)


@functools.partial(jax.jit, static_argnames=("outputs_fn", "value_fn", "settings"))
def ppo_update(params, value_params, opt_state, batch: Batch, outputs_fn, value_fn, key,
               settings: PPOSettings = PPOSettings(), learning_rate_fraction=1.0):
    """One PPO update on ``batch`` (B transitions, B a multiple of ``nminibatches``): ``noptepochs``
    shuffled passes of minibatch steps. ``params`` are the policy's ({"theta", "log_std"}, as
    TRPO's), ``value_params`` the value function's (``value_fn(value_params, observations)``
    (B,)), ``opt_state`` from ``ppo_init``; the learning rate is ``settings.lr *
    learning_rate_fraction``. Returns (params, value_params, opt_state, info): info maps each of
    STATISTICS to its mean over all minibatches (what ppo2 logs), each taken before its
    minibatch's step, and ``per_minibatch`` to the same as (noptepochs, nminibatches) arrays.

    ``outputs_fn``, ``value_fn`` and ``settings`` are static: pass the same objects each call."""
    size = batch.observations.shape[0]
    if size % settings.nminibatches:
        raise ValueError(f"the batch of {size} transitions does not split into {settings.nminibatches} minibatches")
    optimizer = ppo_optimizer(settings)
    opt_state = _with_learning_rate(opt_state, settings.lr * learning_rate_fraction)
    loss_and_gradient = jax.value_and_grad(
        lambda both, minibatch: ppo_losses(*both, minibatch, outputs_fn, value_fn, settings), has_aux=True)

    def minibatch_step(carry, indices):
        both, state = carry
        minibatch = jax.tree.map(lambda x: x[indices], batch)
        (_, statistics), gradients = loss_and_gradient(both, minibatch)
        updates, state = optimizer.update(gradients, state, both)
        return (optax.apply_updates(both, updates), state), statistics

    def epoch(carry, epoch_key):
        order = jax.random.permutation(epoch_key, size).reshape(settings.nminibatches, -1)
        return jax.lax.scan(minibatch_step, carry, order)

    keys = jax.random.split(key, settings.noptepochs)
    ((params, value_params), opt_state), per_minibatch = jax.lax.scan(epoch, ((params, value_params), opt_state), keys)
    info = {name: jnp.mean(per_minibatch[name]) for name in STATISTICS}
    info["per_minibatch"] = per_minibatch
    return params, value_params, opt_state, info
