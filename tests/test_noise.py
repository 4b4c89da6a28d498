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
    np.testing.assert_array_equal(table,
                                  np.random.default_rng(noise.TABLE_SEED).standard_normal(1 << 16, dtype=np.float32))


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


def test_the_table_grows_with_the_policy_so_a_big_policys_perturbations_do_not_repeat():
    """A 256-256 policy on the humanoid (166,673 parameters, Salimans et al.'s) in a generation
    of 2000 antithetic pairs, ten generations: with the old fixed 2^20 table (880k offsets)
    about 23 pairs would share an offset and so a whole perturbation; the table sized from the
    parameter count (2^26) leaves a pair of twins about once in three such runs. And the slices
    it gives are as uncorrelated as independent Gaussian vectors of that length."""
    dimension, pairs = 166_673, 2000
    es = OpenES(population_size=2 * pairs)
    size = es.table_size(dimension)
    assert size == 1 << 26 and size >= noise.PER_PARAMETER * dimension  # 256 MiB of float32
    key = jax.random.key(0)

    def twins(limit):
        count = 0
        for iteration in range(10):
            starts, _ = noise.draws(key, iteration, 2 * pairs, limit, True)
            starts = np.asarray(starts[:pairs])
            count += starts.size - np.unique(starts).size
        return count

    assert twins((1 << 20) - dimension + 1) >= 10  # what the fixed table did
    assert twins(size - dimension + 1) <= 2
    table = noise.noise_table(size)
    starts, _ = noise.draws(key, 0, 200, size - dimension + 1, False)
    eps = np.stack([table[s:s + dimension] for s in np.asarray(starts)]).astype(np.float64)
    unit = eps / np.linalg.norm(eps, axis=1, keepdims=True)
    correlations = (unit @ unit.T)[np.triu_indices(200, 1)]
    assert np.abs(correlations).max() < 6 / np.sqrt(dimension)  # independent vectors: sd 1/sqrt(n)
    assert abs(correlations.mean()) < 4 / np.sqrt(dimension * correlations.size)
    noise.noise_table.cache_clear()  # 256 MiB: not for the rest of the session
