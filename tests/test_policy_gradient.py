"""The policy-gradient baselines (optimizers/policy_gradient) against outside references: numpy's
solver, scipy's distributions, a direct sum for GAE, and a numpy transcription of one TRPO update
written from the formulas (analytic gradient, closed-form Fisher matrix, CG, step scaling and
line search), not from the JAX code."""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import integrate, stats

from sigmascope.optimizers.policy_gradient import (
    MLP,
    Batch,
    Categorical,
    DiagonalGaussian,
    PPOSettings,
    TRPOSettings,
    conjugate_gradient,
    fit_value,
    gae,
    policy_distribution,
    ppo_init,
    ppo_losses,
    ppo_update,
    trpo_step,
    value_optimizer,
)

jax.config.update("jax_enable_x64", True)  # the conftest does too; these comparisons need it

OBSERVATIONS, ACTIONS, TRANSITIONS = 3, 2, 64


def linear_mean(theta, observations):
    """mean = W obs + b, W (2, 3) row-major in theta[:6], b in theta[6:8]."""
    return observations @ theta[:6].reshape(ACTIONS, OBSERVATIONS).T + theta[6:]


def linear_value(weights, observations):
    return observations @ weights[:OBSERVATIONS] + weights[OBSERVATIONS]


def gaussian_batch(seed=0):
    """A fixed on-policy batch of a linear Gaussian policy: actions drawn from it, log_probs its own."""
    rng = np.random.default_rng(seed)
    params = {"theta": jnp.asarray(rng.normal(size=8) * 0.3), "log_std": jnp.asarray([-0.2, 0.1])}
    observations = rng.normal(size=(TRANSITIONS, OBSERVATIONS))
    mean = np.asarray(linear_mean(params["theta"], observations))
    actions = mean + np.exp(np.asarray(params["log_std"])) * rng.normal(size=(TRANSITIONS, ACTIONS))
    log_probs = policy_distribution(params, linear_mean, jnp.asarray(observations), False).log_prob(actions)
    batch = Batch(jnp.asarray(observations), jnp.asarray(actions), log_probs, jnp.asarray(rng.normal(size=TRANSITIONS)),
                  jnp.asarray(rng.normal(size=TRANSITIONS)))
    return params, batch


def test_conjugate_gradient_solves_a_positive_definite_system():
    rng = np.random.default_rng(1)
    m = rng.normal(size=(20, 20))
    matrix = m @ m.T / 20 + 0.5 * np.eye(20)
    b = rng.normal(size=20)
    x = conjugate_gradient(lambda v: jnp.asarray(matrix) @ v, jnp.asarray(b), 60, residual_tolerance=1e-28)
    np.testing.assert_allclose(np.asarray(x), np.linalg.solve(matrix, b), rtol=0, atol=1e-8)


def test_gae_is_the_discounted_sum_of_td_errors_within_each_episode():
    rng = np.random.default_rng(2)
    steps, envs, gamma, lam = 7, 3, 0.9, 0.8
    rewards, values, next_values = (rng.normal(size=(steps, envs)) for _ in range(3))
    terminated = np.zeros((steps, envs), bool)
    truncated = np.zeros((steps, envs), bool)
    terminated[2, 0] = terminated[5, 1] = terminated[6, 2] = True
    truncated[3, 0] = truncated[1, 2] = True
    ended = terminated | truncated
    advantages, returns = gae(*map(jnp.asarray, (rewards, values, next_values, terminated, ended)), gamma, lam)
    expected = np.zeros((steps, envs))
    for n in range(envs):
        for t in range(steps):
            # A_t = sum_k (gamma lam)^(k - t) delta_k, from t up to the end of its episode or of the batch.
            for k in range(t, steps):
                delta = rewards[k, n] + gamma * next_values[k, n] * (not terminated[k, n]) - values[k, n]
                expected[t, n] += (gamma * lam) ** (k - t) * delta
                if ended[k, n]:
                    break
    np.testing.assert_allclose(np.asarray(advantages), expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.asarray(returns), expected + values, rtol=0, atol=1e-12)


def test_the_gaussian_matches_scipy():
    rng = np.random.default_rng(3)
    mean, other_mean = rng.normal(size=(2, 5, 2))
    log_std, other_log_std = np.array([-0.3, 0.4]), np.array([0.2, -0.1])
    actions = rng.normal(size=(5, 2))
    p, q = DiagonalGaussian(jnp.asarray(mean), jnp.asarray(log_std)), DiagonalGaussian(jnp.asarray(other_mean),
                                                                                        jnp.asarray(other_log_std))
    std, other_std = np.exp(log_std), np.exp(other_log_std)
    np.testing.assert_allclose(p.log_prob(actions), stats.norm.logpdf(actions, mean, std).sum(axis=1), rtol=1e-12)
    np.testing.assert_allclose(p.entropy(), np.full(5, stats.norm(scale=std).entropy().sum()), rtol=1e-12)
    closed_form = (np.log(other_std / std) + (std ** 2 + (mean - other_mean) ** 2) / (2 * other_std ** 2) - 0.5).sum(1)
    np.testing.assert_allclose(p.kl(q), closed_form, rtol=1e-12)
    # and the KL of the first state by quadrature, dimension by dimension: integral of p log(p / q)
    quadrature = sum(integrate.quad(lambda x, j=j: stats.norm.pdf(x, mean[0, j], std[j]) * (
        stats.norm.logpdf(x, mean[0, j], std[j]) - stats.norm.logpdf(x, other_mean[0, j], other_std[j])),
        -30, 30, epsabs=1e-13)[0] for j in range(2))
    assert float(p.kl(q)[0]) == pytest.approx(quadrature, rel=1e-9)


def test_the_categorical_matches_scipy_and_survives_large_logits():
    rng = np.random.default_rng(4)
    logits, other_logits = rng.normal(size=(2, 6, 4)) * 3
    actions = rng.integers(0, 4, size=6)
    p, q = Categorical(jnp.asarray(logits)), Categorical(jnp.asarray(other_logits))
    probabilities = np.exp(logits) / np.exp(logits).sum(axis=1, keepdims=True)
    other_probabilities = np.exp(other_logits) / np.exp(other_logits).sum(axis=1, keepdims=True)
    np.testing.assert_allclose(p.log_prob(jnp.asarray(actions)), np.log(probabilities[np.arange(6), actions]),
                               rtol=1e-12)
    np.testing.assert_allclose(p.entropy(), stats.entropy(probabilities, axis=1), rtol=1e-12)
    np.testing.assert_allclose(p.kl(q), stats.entropy(probabilities, other_probabilities, axis=1), rtol=1e-10)
    shifted = Categorical(jnp.asarray(logits + 1000.0))  # exp would overflow: softmax must not see it
    np.testing.assert_allclose(shifted.entropy(), p.entropy(), rtol=1e-12)
    np.testing.assert_allclose(shifted.kl(q), p.kl(q), rtol=1e-10)


# ---- TRPO, transcribed in numpy from the formulas ------------------------------------------------

def _numpy_mean(theta, observations):
    return observations @ theta[:6].reshape(ACTIONS, OBSERVATIONS).T + theta[6:]


def _numpy_log_prob(theta, log_std, observations, actions):
    z = (actions - _numpy_mean(theta, observations)) / np.exp(log_std)
    return -0.5 * (z ** 2).sum(1) - log_std.sum() - ACTIONS * 0.5 * np.log(2 * np.pi)


def _numpy_objectives(x, x_old, observations, actions, advantages, entcoeff):
    """(surrogate + entropy bonus, mean KL(old || new)); x = (theta (8), log_std (2))."""
    theta, log_std, theta_old, log_std_old = x[:8], x[8:], x_old[:8], x_old[8:]
    ratio = np.exp(_numpy_log_prob(theta, log_std, observations, actions)
                   - _numpy_log_prob(theta_old, log_std_old, observations, actions))
    entropy = log_std.sum() + ACTIONS * 0.5 * np.log(2 * np.pi * np.e)
    gap = _numpy_mean(theta_old, observations) - _numpy_mean(theta, observations)
    kl = (log_std - log_std_old + (np.exp(2 * log_std_old) + gap ** 2) / (2 * np.exp(2 * log_std)) - 0.5).sum(1)
    return np.mean(ratio * advantages) + entcoeff * entropy, kl.mean()


def _numpy_gradient(x, observations, actions, advantages, entcoeff):
    """grad of mean(ratio A) + entcoeff H at the old parameters (ratio 1): d log pi / d mean is
    (a - mean) / sigma^2, d log pi / d log_std is ((a - mean) / sigma)^2 - 1, dH / d log_std 1."""
    theta, log_std = x[:8], x[8:]
    residual = actions - _numpy_mean(theta, observations)
    variance = np.exp(2 * log_std)
    per_mean = advantages[:, None] * residual / variance / len(advantages)  # dL / d mean_i
    grad_weights = per_mean.T @ observations
    grad_log_std = (advantages[:, None] * (residual ** 2 / variance - 1)).mean(0) + entcoeff
    return np.concatenate([grad_weights.ravel(), per_mean.sum(0), grad_log_std])


def _numpy_fisher(x, observations):
    """The closed-form Fisher matrix: mean_i J_i^T diag(1 / sigma^2) J_i for theta (J_i = d mean_i
    / d theta), 2 for each log_std, no cross terms."""
    inverse_variance = np.exp(-2 * x[8:])
    block = np.zeros((8, 8))
    for observation in observations:
        jacobian = np.zeros((ACTIONS, 8))
        for j in range(ACTIONS):
            jacobian[j, j * OBSERVATIONS:(j + 1) * OBSERVATIONS] = observation
            jacobian[j, 6 + j] = 1.0
        block += jacobian.T @ np.diag(inverse_variance) @ jacobian / len(observations)
    fisher = np.zeros((10, 10))
    fisher[:8, :8], fisher[8:, 8:] = block, 2 * np.eye(2)
    return fisher


def _numpy_cg(matrix, b, iterations, tolerance=1e-10):
    x, r, p = np.zeros_like(b), b.copy(), b.copy()
    r_square = r @ r
    for _ in range(iterations):
        alpha = r_square / (p @ matrix @ p)
        x, r = x + alpha * p, r - alpha * (matrix @ p)
        new_square = r @ r
        p, r_square = r + new_square / r_square * p, new_square
        if r_square < tolerance:
            break
    return x


def _numpy_trpo(x, batch, settings):
    observations, actions = np.asarray(batch.observations), np.asarray(batch.actions)
    advantages = np.asarray(batch.advantages)
    advantages = (advantages - advantages.mean()) / advantages.std()
    gradient = _numpy_gradient(x, observations, actions, advantages, settings.entcoeff)
    fisher = _numpy_fisher(x, observations[::settings.fisher_subsample]) + settings.cg_damping * np.eye(10)
    direction = _numpy_cg(fisher, gradient, settings.cg_iters)
    full_step = direction * np.sqrt(2 * settings.max_kl / (direction @ fisher @ direction))
    before, _ = _numpy_objectives(x, x, observations, actions, advantages, settings.entcoeff)
    fraction = 1.0
    for _ in range(10):
        gain, kl = _numpy_objectives(x + fraction * full_step, x, observations, actions, advantages, settings.entcoeff)
        if kl <= 1.5 * settings.max_kl and gain >= before:
            return x + fraction * full_step, fraction
        fraction /= 2
    return x, 0.0


TRPO_CASES = {  # name: (batch seed, settings); the line search accepts 1, 1, 1, 1/2 and 1/8 of the full step
    "defaults": (0, TRPOSettings()),
    "whole-batch-fisher-entropy": (0, TRPOSettings(fisher_subsample=1, entcoeff=0.01, max_kl=0.05)),
    "truncated-cg": (0, TRPOSettings(max_kl=1e-4, cg_iters=3, cg_damping=0.01)),
    "one-halving": (2, TRPOSettings(max_kl=0.3, cg_damping=1e-3)),
    "three-halvings": (1, TRPOSettings(max_kl=100.0)),
}


@pytest.mark.parametrize("seed, settings", TRPO_CASES.values(), ids=TRPO_CASES.keys())
def test_one_trpo_update_matches_a_numpy_transcription(seed, settings):
    params, batch = gaussian_batch(seed)
    x = np.concatenate([np.asarray(params["theta"]), np.asarray(params["log_std"])])
    expected, expected_fraction = _numpy_trpo(x, batch, settings)
    new, info = trpo_step(params, batch, linear_mean, settings)
    assert float(info["step_fraction"]) == expected_fraction > 0
    np.testing.assert_allclose(np.asarray(new["theta"]), expected[:8], rtol=0, atol=1e-8)
    np.testing.assert_allclose(np.asarray(new["log_std"]), expected[8:], rtol=0, atol=1e-8)
    assert 0 < float(info["kl"]) <= 1.5 * settings.max_kl and float(info["improvement"]) >= 0


def test_a_trpo_step_whose_every_try_fails_keeps_the_policy():
    params, batch = gaussian_batch()
    start = np.asarray(params["theta"])

    def broken_away_from_the_start(theta, observations):  # NaN anywhere but at the current parameters
        return linear_mean(theta, observations) + jnp.where(jnp.any(theta != start), jnp.nan, 0.0)

    new, info = trpo_step(params, batch, broken_away_from_the_start, TRPOSettings())
    assert float(info["step_fraction"]) == 0.0 and float(info["kl"]) == 0.0
    np.testing.assert_array_equal(np.asarray(new["theta"]), start)


def test_trpo_and_ppo_take_categorical_policies():
    rng = np.random.default_rng(5)
    observations = jnp.asarray(rng.normal(size=(TRANSITIONS, OBSERVATIONS)))
    params = {"theta": jnp.asarray(rng.normal(size=16) * 0.5)}  # logits = W obs + b, W (4, 3), b (4,)

    def linear_logits(theta, inputs):
        return inputs @ theta[:12].reshape(4, OBSERVATIONS).T + theta[12:]

    actions = jnp.asarray(rng.integers(0, 4, size=TRANSITIONS))
    log_probs = policy_distribution(params, linear_logits, observations, True).log_prob(actions)
    batch = Batch(observations, actions, log_probs, jnp.asarray(rng.normal(size=TRANSITIONS)),
                  jnp.asarray(rng.normal(size=TRANSITIONS)))
    new, info = trpo_step(params, batch, linear_logits, TRPOSettings())
    assert 0 < float(info["kl"]) <= 0.015 and float(info["improvement"]) >= 0
    settings = PPOSettings(nminibatches=4, noptepochs=2)
    state = ppo_init(params, jnp.zeros(OBSERVATIONS + 1), settings)
    *_, ppo_info = ppo_update(params, jnp.zeros(OBSERVATIONS + 1), state, batch, linear_logits, linear_value,
                              jax.random.key(1), settings)
    assert all(np.isfinite(float(ppo_info[name])) for name in ("policy_loss", "value_loss", "approx_kl"))


def test_fit_value_reduces_the_squared_error():
    rng = np.random.default_rng(6)
    observations = jnp.asarray(rng.normal(size=(200, OBSERVATIONS)))
    returns = jnp.sin(observations[:, 0]) + observations[:, 1]
    network = MLP((OBSERVATIONS, 32, 32, 1))
    weights = network.init(jax.random.key(2))
    assert weights.shape == (network.size,) == (3 * 32 + 32 + 32 * 32 + 32 + 32 + 1,)
    state = value_optimizer().init(weights)  # as the training loop keeps it: one compilation for both calls
    new, state, info = fit_value(weights, network.values, observations, returns, jax.random.key(3), TRPOSettings(),
                                 state)
    assert float(info["loss_after"]) < 0.75 * float(info["loss_before"])
    _, _, again = fit_value(new, network.values, observations, returns, jax.random.key(4), TRPOSettings(), state)
    assert float(again["loss_before"]) == pytest.approx(float(info["loss_after"]), rel=1e-12)
    assert float(again["loss_after"]) < float(again["loss_before"])
    with pytest.raises(ValueError, match="at least 64"):
        fit_value(weights, network.values, observations[:63], returns[:63], jax.random.key(3), TRPOSettings())


# ---- PPO ----------------------------------------------------------------------------------------

PPO_SMALL = PPOSettings(nminibatches=4)  # minibatches of 16 from the 64 transitions


def _ppo_once(settings, learning_rate_fraction=1.0):
    params, batch = gaussian_batch()
    value_params = jnp.asarray([0.1, -0.2, 0.3, 0.0])
    state = ppo_init(params, value_params, settings)
    return params, value_params, batch, ppo_update(params, value_params, state, batch, linear_mean, linear_value,
                                                   jax.random.key(7), settings, learning_rate_fraction)


def test_one_ppo_update_decreases_the_clipped_loss():
    params, value_params, batch, (new, new_value_params, _, info) = _ppo_once(PPO_SMALL)
    before, before_statistics = ppo_losses(params, value_params, batch, linear_mean, linear_value, PPO_SMALL)
    after, after_statistics = ppo_losses(new, new_value_params, batch, linear_mean, linear_value, PPO_SMALL)
    assert float(after) < float(before)
    assert float(after_statistics["policy_loss"]) < float(before_statistics["policy_loss"])
    assert float(after_statistics["value_loss"]) < float(before_statistics["value_loss"])
    assert info["per_minibatch"]["clip_fraction"].shape == (PPO_SMALL.noptepochs, PPO_SMALL.nminibatches)
    # The ratios start at 1: nothing is clipped and the approximate KL is 0 on the first minibatch.
    assert float(info["per_minibatch"]["clip_fraction"][0, 0]) == 0.0
    assert float(info["per_minibatch"]["approx_kl"][0, 0]) < 1e-20
    assert math.isfinite(float(info["approx_kl"])) and float(info["approx_kl"]) > 0


@pytest.mark.parametrize("lr, fraction", [(0.0, 1.0), (PPO_SMALL.lr, 0.0)], ids=["lr-0", "annealed-to-0"])
def test_a_ppo_update_at_learning_rate_zero_changes_nothing(lr, fraction):
    params, value_params, _, (new, new_value_params, _, _) = _ppo_once(dataclasses.replace(PPO_SMALL, lr=lr), fraction)
    np.testing.assert_array_equal(np.asarray(new["theta"]), np.asarray(params["theta"]))
    np.testing.assert_array_equal(np.asarray(new["log_std"]), np.asarray(params["log_std"]))
    np.testing.assert_array_equal(np.asarray(new_value_params), np.asarray(value_params))


def test_ppo_rejects_a_batch_that_does_not_split_into_minibatches():
    params, batch = gaussian_batch()
    with pytest.raises(ValueError, match="minibatches"):
        ppo_update(params, jnp.zeros(4), ppo_init(params, jnp.zeros(4)), batch, linear_mean, linear_value,
                   jax.random.key(0), PPOSettings(nminibatches=5))
