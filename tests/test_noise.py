"""The shared noise table and its offsets: perturbations must still be standard normal."""

import jax
import jax.numpy as jnp
import numpy as np
from scipy import stats

from sigmascope.optimizers import OpenES, noise


def test_table_is_standard_normal_and_fixed():
    table = noise.noise_table(1 << 16)
    assert table.dtype == np.float32 and not table.flags.writeable
    assert stats.kstest(table, "norm").pvalue > 0.01
    np.testing.assert_array_equal(table, np.random.default_rng(noise.TABLE_SEED).standard_normal(1 << 16, dtype=np.float32))


def test_offsets_are_uniform_distinct_per_iteration_and_reproducible():
    key = jax.random.key(7)
    limit = 1000
    draws = np.concatenate([np.asarray(noise.offsets(key, t, 500, limit)) for t in range(40)])
    assert draws.min() >= 0 and draws.max() < limit
    counts = np.bincount(draws, minlength=limit)
    assert stats.chisquare(counts).pvalue > 0.001
    a, b = noise.offsets(key, 3, 50, limit), noise.offsets(key, 4, 50, limit)
    assert not np.array_equal(np.asarray(a), np.asarray(b))
    np.testing.assert_array_equal(np.asarray(a), np.asarray(noise.offsets(jax.random.key(7), 3, 50, limit)))
    assert not np.array_equal(np.asarray(a), np.asarray(noise.offsets(jax.random.key(8), 3, 50, limit)))


def test_es_perturbations_have_identity_covariance():
    es = OpenES(sigma=0.5, population_size=20_000)
    state = es.init(jnp.zeros(3), 0)
    candidates, state = es.ask(state)
    eps = np.asarray(candidates) / 0.5
    np.testing.assert_allclose(np.cov(eps[:10_000].T), np.eye(3), atol=0.05)
    for column in eps[:10_000].T:
        assert stats.kstest(column, "norm").pvalue > 0.001
