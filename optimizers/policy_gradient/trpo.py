"""TRPO (Schulman, Levine, Moritz, Jordan & Abbeel 2015, "Trust Region Policy Optimization"),
one policy update on a batch, as OpenAI baselines' ``trpo_mpi`` runs it on MuJoCo.

The update maximizes the importance-sampled surrogate (the paper's eq. 14), plus baselines'
entropy bonus,

    L(theta) = mean_i exp(log pi_theta(a_i|s_i) - log pi_old(a_i|s_i)) A_i + entcoeff mean_i H_i,

A_i the batch's advantages standardized to mean 0, std 1 (baselines; not in the paper), subject
to mean_i KL(pi_old || pi_theta) <= max_kl, in nats per sample. With g = grad L at theta_old and
F the Fisher matrix, here the Hessian of the mean KL at theta_old (forward-over-reverse
differentiation of the KL, never built) plus cg_damping I, the direction s ~ F^-1 g comes from
cg_iters steps of conjugate gradient, and the full step s sqrt(2 max_kl / s^T F s) is where the
quadratic model of the KL reaches max_kl (Appendix C). A backtracking line search halves it
until the exact mean KL is at most 1.5 max_kl and the surrogate has not decreased; after 10
tries it keeps theta_old.

Where baselines and the paper differ, this module does as baselines (``trpo_mpi.py``):

- the KL bound of the line search is 1.5 max_kl, not max_kl, and "improved" means the surrogate
  did not decrease (improvement >= 0), not that it beat a fraction of the expected gain;
- the Fisher-vector product uses every 5th sample of the batch (``fisher_subsample``; the paper
  says 10% of it), the gradient and the line search the whole batch;
- the line search tries the fractions 1, 1/2, ..., 1/2^9 (10 tries, 9 halvings), and an all-zero
  gradient (every |g_j| <= 1e-8, ``np.allclose(g, 0)``) leaves the policy as it is;
- pi_old is the policy at ``params`` (baselines' ``oldpi``, assigned from ``pi`` right before
  the update), so the batch's ``log_probs`` are not read: the ratio is exactly 1 at theta_old
  even when the rollout's arithmetic (float32, a since updated observation normalizer) differs.

``fit_value`` is baselines' value regression: ``vf_iters`` epochs of Adam over shuffled
minibatches of 64 (a final partial one dropped) of the squared error mean (V(s) - R)^2.

Units: max_kl and the KL in nats per sample (mean over the batch); cg_damping in the Fisher's
units (per squared parameter unit); vf_stepsize is Adam's learning rate.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import optax
from jax.flatten_util import ravel_pytree

from sigmascope.optimizers.base import hyperparameter
from sigmascope.optimizers.policy_gradient.advantages import Batch, standardized
from sigmascope.optimizers.policy_gradient.distributions import is_discrete, policy_distribution

ZERO_GRADIENT = 1e-8  # np.allclose(g, 0)'s absolute tolerance: baselines skips such an update


@dataclasses.dataclass(frozen=True)
class TRPOSettings:
    """Baselines' MuJoCo defaults (``trpo_mpi/defaults.py: mujoco()`` unless a help says
    otherwise), declared as the evolution strategies' hyperparameters are, so that ``sigmascope
    run --optimizer trpo`` takes each as a flag. Frozen and hashable: the updates take it as a
    static argument."""

    timesteps_per_batch: int = hyperparameter(1024, "transitions per update, over all environments")
    max_kl: float = hyperparameter(0.01, "trust region: mean KL per update, nats per sample")
    cg_iters: int = hyperparameter(10, "conjugate-gradient steps per update")
    cg_damping: float = hyperparameter(0.1, "damping added to the Fisher matrix, per squared parameter unit")
    gamma: float = hyperparameter(0.99, "discount factor per environment step")
    lam: float = hyperparameter(0.98, "GAE's lambda")
    vf_iters: int = hyperparameter(5, "epochs of the value regression per update")
    vf_stepsize: float = hyperparameter(1e-3, "Adam's learning rate of the value regression")
    entcoeff: float = hyperparameter(0.0, "entropy bonus coefficient (mujoco() sets none: learn()'s 0)")
    hidden_sizes: tuple[int, ...] = hyperparameter((32, 32), "the value network's hidden widths, tanh "
                                                   "(mlp(num_hidden=32, num_layers=2))", command_line=False)
    fisher_subsample: int = hyperparameter(5, "every k-th sample enters the Fisher-vector product (trpo_mpi.py)")
    vf_batch_size: int = hyperparameter(64, "minibatch of the value regression (trpo_mpi.py)")
    backtrack_iters: int = hyperparameter(10, "line-search tries (trpo_mpi.py)")
    backtrack_ratio: float = hyperparameter(0.5, "line-search step shrink per try (trpo_mpi.py)")
    kl_tolerance: float = hyperparameter(1.5, "the line search accepts a KL up to max_kl times this (trpo_mpi.py)")
    normalize_returns: bool = hyperparameter(True, "scale rewards by the running std of the discounted return, as "
                                                   "run.py's VecNormalize (normalization.py)", command_line=False)
    clip_rewards: float = hyperparameter(10.0, "bound of a scaled reward (VecNormalize's cliprew), with "
                                               "normalize_returns")


def conjugate_gradient(matrix_vector_product, b, iterations, residual_tolerance=1e-10):
    """x ~ A^-1 b for a symmetric positive-definite A known only through ``matrix_vector_product``
    (Hestenes & Stiefel 1952; Demmel 1997, p. 312, as baselines' ``common/cg.py``): at most
    ``iterations`` steps from x = 0, stopping once the squared residual |b - A x|^2 falls below
    ``residual_tolerance`` (checked after each step, so at least one step is taken)."""

    def keep_going(carry):
        step, _, _, _, residual_square = carry
        return (step < iterations) & ((step == 0) | (residual_square >= residual_tolerance))

    def iterate(carry):
        step, x, residual, direction, residual_square = carry
        product = matrix_vector_product(direction)
        length = residual_square / (direction @ product)
        x = x + length * direction
        residual = residual - length * product
        new_square = residual @ residual
        # The next direction is A-conjugate to all earlier ones: r + (|r_new|^2 / |r_old|^2) p.
        direction = residual + (new_square / residual_square) * direction
        return step + 1, x, residual, direction, new_square

    start = (jnp.asarray(0), jnp.zeros_like(b), b, b, b @ b)
    return jax.lax.while_loop(keep_going, iterate, start)[1]


def _objectives(flat, unravel, batch, outputs_fn, old, advantages, discrete, entcoeff):
    """(L, (mean KL(old || new), mean entropy)) at the flat parameters ``flat``."""
    new = policy_distribution(unravel(flat), outputs_fn, batch.observations, discrete)
    ratio = jnp.exp(new.log_prob(batch.actions) - old.log_prob(batch.actions))
    entropy = jnp.mean(new.entropy())
    gain = jnp.mean(ratio * advantages) + entcoeff * entropy
    return gain, (jnp.mean(old.kl(new)), entropy)


def _fisher_vector_product(flat, unravel, observations, outputs_fn, discrete, damping):
    """v -> (H + damping I) v, H the Hessian at ``flat`` of the mean KL(pi_flat || pi_x) over
    ``observations``: the Fisher information there, as the KL's curvature at its minimum."""
    old = jax.lax.stop_gradient(policy_distribution(unravel(flat), outputs_fn, observations, discrete))

    def mean_kl(x):
        return jnp.mean(old.kl(policy_distribution(unravel(x), outputs_fn, observations, discrete)))

    kl_gradient = jax.grad(mean_kl)

    def product(vector):
        # Forward over reverse: the directional derivative of the KL's gradient along vector.
        return jax.jvp(kl_gradient, (flat,), (vector,))[1] + damping * vector

    return product


def _line_search(objectives, flat, full_step, gain_before, settings):
    """The accepted fraction of ``full_step``: the first of 1, r, r^2, ... (r the backtrack
    ratio, ``backtrack_iters`` tries) where the losses are finite, the mean KL is at most
    kl_tolerance max_kl and the surrogate has not decreased; 0 when none is."""
    ratio = jnp.asarray(settings.backtrack_ratio, flat.dtype)
    kl_limit = settings.kl_tolerance * settings.max_kl

    def acceptable(fraction):
        gain, (kl, entropy) = objectives(flat + fraction * full_step)
        finite = jnp.isfinite(gain) & jnp.isfinite(kl) & jnp.isfinite(entropy)
        return finite & (kl <= kl_limit) & (gain - gain_before >= 0)

    def keep_going(carry):
        tries, accepted = carry
        return (tries < settings.backtrack_iters) & ~accepted

    def attempt(carry):
        tries, _ = carry
        accepted = acceptable(ratio ** tries)
        # An accepted try stays counted as the exponent of its fraction.
        return tries + jnp.where(accepted, 0, 1), accepted

    tries, accepted = jax.lax.while_loop(keep_going, attempt, (jnp.asarray(0), jnp.asarray(False)))
    return jnp.where(accepted, ratio ** tries, jnp.zeros((), flat.dtype))


@functools.partial(jax.jit, static_argnames=("outputs_fn", "settings"))
def trpo_step(params, batch: Batch, outputs_fn, settings: TRPOSettings = TRPOSettings()):
    """One TRPO update of ``params`` ({"theta": (n,), "log_std": (a,)}; log_std absent or
    ignored with integer actions) on ``batch``, the policy's mean or logits being
    ``outputs_fn(theta, observations)`` (B, a). Returns (new_params, info); info holds ``kl``
    (mean KL(old || new), nats), ``improvement`` (of L) and ``expected_improvement`` (g . full
    step), ``step_fraction`` (of the full step; 0 when the line search rejected every try),
    ``entropy`` (mean, nats, at the new params) and ``gradient_norm`` (|g|).

    ``outputs_fn`` and ``settings`` are static: pass the same function object each call, or
    every call compiles anew."""
    discrete = is_discrete(batch.actions)
    flat, unravel = ravel_pytree(params)
    old = jax.lax.stop_gradient(policy_distribution(params, outputs_fn, batch.observations, discrete))
    objectives = functools.partial(_objectives, unravel=unravel, batch=batch, outputs_fn=outputs_fn, old=old,
                                   advantages=standardized(batch.advantages), discrete=discrete,
                                   entcoeff=settings.entcoeff)
    (gain_before, _), gradient = jax.value_and_grad(objectives, has_aux=True)(flat)
    fisher = _fisher_vector_product(flat, unravel, batch.observations[::settings.fisher_subsample], outputs_fn,
                                    discrete, settings.cg_damping)

    def search():
        direction = conjugate_gradient(fisher, gradient, settings.cg_iters)
        # The quadratic model 1/2 s^T F s of the KL reaches max_kl at this multiple of s.
        full_step = direction * jnp.sqrt(2.0 * settings.max_kl / (direction @ fisher(direction)))
        return _line_search(objectives, flat, full_step, gain_before, settings), full_step

    def keep():
        return jnp.zeros((), flat.dtype), jnp.zeros_like(flat)

    fraction, full_step = jax.lax.cond(jnp.all(jnp.abs(gradient) <= ZERO_GRADIENT), keep, search)
    new_flat = jnp.where(fraction > 0, flat + fraction * full_step, flat)
    gain_after, (kl, entropy) = objectives(new_flat)
    info = {"kl": kl, "improvement": gain_after - gain_before, "expected_improvement": gradient @ full_step,
            "step_fraction": fraction, "entropy": entropy, "gradient_norm": jnp.linalg.norm(gradient)}
    return unravel(new_flat), info


def value_optimizer(settings: TRPOSettings = TRPOSettings()) -> optax.GradientTransformation:
    """Adam for the value function, at baselines' ``MpiAdam`` constants (b1 0.9, b2 0.999, eps
    1e-8; MpiAdam puts eps beside sqrt(v) before bias correction, optax after: a difference of
    size eps in the denominator). Its state should persist across updates, as MpiAdam's does."""
    return optax.adam(settings.vf_stepsize, b1=0.9, b2=0.999, eps=1e-8)


@functools.partial(jax.jit, static_argnames=("value_fn", "settings"))
def fit_value(value_params, value_fn, observations, returns, key, settings: TRPOSettings = TRPOSettings(),
              opt_state=None):
    """Baselines' value regression after a TRPO update: ``vf_iters`` epochs, each a fresh shuffle
    of the B transitions cut into B // 64 minibatches (a final partial one dropped), one Adam
    step per minibatch on mean (value_fn(value_params, s) - R)^2. ``returns`` R (B,) are the
    lambda-returns of ``gae``; ``opt_state`` is the Adam state of the previous call (None: a
    fresh one, of ``value_optimizer(settings)``). Returns (value_params, opt_state, info), info
    the squared error over the whole batch before and after (``loss_before``, ``loss_after``)."""
    count = observations.shape[0] // settings.vf_batch_size
    if count == 0:
        raise ValueError(f"fit_value needs at least {settings.vf_batch_size} transitions, got {observations.shape[0]}")
    optimizer = value_optimizer(settings)
    opt_state = optimizer.init(value_params) if opt_state is None else opt_state

    def loss(params, inputs, targets):
        return jnp.mean((value_fn(params, inputs) - targets) ** 2)

    def minibatch_step(carry, indices):
        params, state = carry
        gradients = jax.grad(loss)(params, observations[indices], returns[indices])
        updates, state = optimizer.update(gradients, state, params)
        return (optax.apply_updates(params, updates), state), None

    def epoch(carry, epoch_key):
        order = jax.random.permutation(epoch_key, observations.shape[0])[:count * settings.vf_batch_size]
        return jax.lax.scan(minibatch_step, carry, order.reshape(count, settings.vf_batch_size))[0], None

    keys = jax.random.split(key, settings.vf_iters)
    (new_params, opt_state), _ = jax.lax.scan(epoch, (value_params, opt_state), keys)
    info = {"loss_before": loss(value_params, observations, returns),
            "loss_after": loss(new_params, observations, returns)}
    return new_params, opt_state, info
