"""Perturbation studies, scores, fresh expected fitness and method comparisons, checked against
closed forms and scipy."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from sigmascope import robustness
from sigmascope.landscapes import Landscape
from sigmascope.optimizers import FiniteDifference, OpenES, run_fused
from sigmascope.robustness import RobustnessError, perturbation_studies, perturbation_study, score


def bump(dimension=5, width=1.0):
    """exp(-|theta|^2 / (2 width^2)): at theta = 0, f(sigma z) = exp(-sigma^2 chi2_n / (2 width^2))."""
    return Landscape(
        name="test-bump", description="Gaussian bump", dimension=dimension, start=(0.0,) * dimension,
        fitness_fn=lambda thetas, key=None: jnp.exp(-jnp.sum(jnp.asarray(thetas) ** 2, axis=-1) / (2 * width**2)),
    )


def bowl(dimension=3):
    return Landscape(
        name="test-bowl", description="-|theta|^2", dimension=dimension, start=(1.0,) * dimension,
        fitness_fn=lambda thetas, key=None: -jnp.sum(jnp.asarray(thetas) ** 2, axis=-1),
    )


def test_median_score_and_quantiles_match_the_chi_square_closed_form():
    n, sigma = 5, 0.4
    study = perturbation_study(bump(n), np.zeros(n), sigma, perturbations=20_000, seed=3)
    result = score(study)
    assert study.unperturbed == pytest.approx(1.0)
    expected_median = np.exp(-(sigma**2) * stats.chi2.median(n) / 2)
    assert result.score == pytest.approx(expected_median, abs=0.005)
    # f is decreasing in chi2, so its q-quantile is at chi2's (1 - q)-quantile.
    for q in (0.05, 0.25, 0.75):
        assert result.quantiles[f"{q:g}"] == pytest.approx(np.exp(-(sigma**2) * stats.chi2.ppf(1 - q, n) / 2), abs=0.01)
    # Keeping at least half: chi2 <= 2 ln 2 / sigma^2.
    assert result.keeping["0.5"] == pytest.approx(stats.chi2.cdf(2 * np.log(2) / sigma**2, n), abs=0.01)


def test_studies_are_reproducible_and_batching_changes_nothing():
    landscape = bump(4)
    theta = np.array([0.1, -0.2, 0.3, 0.0])
    first = perturbation_study(landscape, theta, 0.2, perturbations=300, seed=7)
    again = perturbation_study(landscape, theta, 0.2, perturbations=300, seed=7)
    other = perturbation_study(landscape, theta, 0.2, perturbations=300, seed=8)
    assert np.array_equal(first.values, again.values)
    assert not np.allclose(first.values, other.values)
    batch = perturbation_studies(landscape, [np.zeros(4), theta, theta], [0.2, 0.2, 0.5], perturbations=300, seed=7)
    assert np.array_equal(batch[1].values, first.values)
    # The same directions at every scale: a sweep differs only by the scale.
    assert batch[2].sigma == 0.5 and not np.allclose(batch[2].values, first.values)
    sweep = robustness.sigma_sweep(landscape, theta, [0.2, 0.5], perturbations=300, seed=7)
    assert np.array_equal(sweep[0].values, first.values) and np.array_equal(sweep[1].values, batch[2].values)


def test_repeats_average_a_stochastic_landscape_and_a_deterministic_one_is_evaluated_once():
    noisy = Landscape(
        name="test-noisy", description="bowl plus noise", dimension=2, start=(0.0, 0.0), deterministic=False,
        fitness_fn=lambda thetas, key: -jnp.sum(thetas**2, axis=-1) + 0.1 * jax.random.normal(key, thetas.shape[:-1]),
    )
    study = perturbation_study(noisy, np.zeros(2), 0.1, perturbations=200, repeats=50, seed=0)
    assert study.values.shape == (200, 50) and study.unperturbed_values.shape == (50,)
    assert np.std(study.unperturbed_values) == pytest.approx(0.1, rel=0.3)  # independent draws per repeat
    assert np.std(study.perturbed - (-np.mean(study.values, axis=1))) > 0  # averaged per perturbation
    assert abs(study.unperturbed) < 4 * 0.1 / np.sqrt(50)
    assert perturbation_study(bowl(), np.ones(3), 0.1, perturbations=10, repeats=5).repeats == 1


def test_per_layer_relative_scale():
    # f = theta_0 (layer 1) or theta_3 (layer 2): the perturbed values' spread is that layer's scale.
    def pick(index):
        return Landscape(name="test-linear", description="one coordinate", dimension=5, start=(0.0,) * 5,
                         fitness_fn=lambda thetas, key=None: jnp.asarray(thetas)[..., index])

    theta = np.array([10.0, -10.0, 10.0, 0.0, 0.0])  # layer 1 has rms 10; layer 2 is all zero
    for index, expected in ((0, 0.1 * 10.0), (3, 0.1 * 1.0)):
        study = perturbation_study(pick(index), theta, 0.1, perturbations=20_000, layers=[3, 2])
        assert study.scale == "per-layer"
        assert np.std(study.perturbed) == pytest.approx(expected, rel=0.03)
    with pytest.raises(RobustnessError, match="sum to n"):
        perturbation_study(pick(0), theta, 0.1, layers=[2, 2])


def test_bad_input_gives_clear_errors():
    landscape = bowl()
    for sigma in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(RobustnessError, match="sigma"):
            perturbation_study(landscape, np.ones(3), sigma)
    with pytest.raises(RobustnessError, match="perturbations"):
        perturbation_study(landscape, np.ones(3), 0.1, perturbations=0)
    with pytest.raises(RobustnessError, match="shape"):
        perturbation_study(landscape, np.ones(2), 0.1)
    edge = Landscape(name="test-edge", description="NaN beyond 0", dimension=1, start=(0.0,),
                     fitness_fn=lambda thetas, key=None: jnp.where(thetas[..., 0] > 0, jnp.nan, 1.0))
    with pytest.raises(RobustnessError, match=r"non-finite .* first at perturbation"):
        perturbation_study(edge, np.array([-0.05]), 0.1, perturbations=100)


def test_score_is_undefined_rather_than_nonsense_for_costs():
    study = perturbation_study(bowl(), np.ones(3), 0.1, perturbations=500)  # fitness -3: a cost
    lehman = score(study)
    assert lehman.score is None and "baseline" in lehman.note and lehman.keeping["0.5"] is None
    start = -12.0  # the fitness of a worse point, e.g. a run's start
    against = score(study, baseline=start)
    expected = (np.median(study.perturbed) - start) / (study.unperturbed - start)
    assert against.score == pytest.approx(expected)
    at_optimum = perturbation_study(bowl(), np.zeros(3), 0.1, perturbations=500)  # every perturbation is worse
    assert score(at_optimum).score is None  # unperturbed 0: no fraction of anything
    assert 0 < score(at_optimum, baseline=start).score < 1
    assert score(study, baseline=-1.0).score is None  # unperturbed -3 is not above -1
    assert robustness.robustness_score([1.0, 2.0], 0.0)[0] is None


def test_fresh_expected_fitness_matches_the_closed_form_of_a_bowl():
    # E f(theta + s z) = -|theta|^2 - n s^2 for f = -|theta|^2.
    landscape, sigma = bowl(3), 0.3
    (record,) = run_fused(OpenES(sigma=sigma, learning_rate=0.05, population_size=20), landscape, 40, seeds=[0])
    along = robustness.expected_fitness_along(record, landscape, samples=20_000, points=10)
    at_mean = np.asarray(along["fitness_at_mean"])
    assert along["iterations"][-1] == 40 and len(along["iterations"]) == 11
    np.testing.assert_allclose(along["expected_fitness"], at_mean - 3 * sigma**2, atol=0.03)
    (fd,) = run_fused(FiniteDifference(learning_rate=0.1), landscape, 10, seeds=[0])
    assert robustness.expected_fitness_along(fd, landscape)["expected_fitness"] is None


def test_compare_agrees_with_scipy_and_brute_force():
    rng = np.random.default_rng(0)
    a, b = rng.normal(1.0, 1.0, 12), rng.normal(0.0, 2.0, 9)
    result = robustness.compare(a, b, seed=1)
    assert result["mann_whitney_p"] == pytest.approx(stats.mannwhitneyu(a, b, alternative="two-sided").pvalue)
    assert result["welch_p"] == pytest.approx(stats.ttest_ind(a, b, equal_var=False).pvalue)
    assert result["cliffs_delta"] == pytest.approx(np.mean(np.sign(a[:, None] - b[None, :])))
    pooled = np.sqrt(((12 - 1) * a.var(ddof=1) + (9 - 1) * b.var(ddof=1)) / 19)
    assert result["hedges_g"] == pytest.approx((a.mean() - b.mean()) / pooled * (1 - 3 / (4 * 21 - 9)))
    reference = stats.bootstrap((a, b), lambda x, y, axis: np.median(x, axis=axis) - np.median(y, axis=axis),
                                method="percentile", n_resamples=10_000, random_state=2, vectorized=True)
    low, high = result["median_difference_ci"]
    width = high - low
    assert low == pytest.approx(reference.confidence_interval.low, abs=0.15 * width)
    assert high == pytest.approx(reference.confidence_interval.high, abs=0.15 * width)
    assert low < result["median_difference"] < high


@pytest.mark.parametrize("sizes, tied", [((3, 7), False), ((8, 30), False), ((5, 6), True), ((9, 12), False),
                                         ((10, 10), True), ((2, 2), False)])
def test_the_tests_written_on_scipy_special_are_scipy_stats_own(sizes, tied):
    # Each of scipy's branches: the exact null distribution (a side of at most 8, no ties), the
    # normal approximation with the tie correction, and with none.
    from sigmascope.robustness.stats import mann_whitney, welch

    rng = np.random.default_rng(sum(sizes) + tied)
    for _ in range(20):
        if tied:
            a, b = (rng.integers(0, 4, n).astype(float) for n in sizes)
        else:
            a, b = rng.normal(0.0, 1.0, sizes[0]), rng.normal(0.7, 2.0, sizes[1])
        u, p = mann_whitney(a, b)
        reference = stats.mannwhitneyu(a, b, alternative="two-sided")
        assert u == reference.statistic and p == pytest.approx(reference.pvalue, rel=1e-12)
        if a.var() + b.var() > 0:
            t, p = welch(a, b)
            reference = stats.ttest_ind(a, b, equal_var=False)
            assert t == pytest.approx(reference.statistic, rel=1e-12)
            assert p == pytest.approx(reference.pvalue, rel=1e-12)


def test_compare_says_why_when_it_cannot_test():
    assert robustness.compare([1.0], [2.0, 3.0])["mann_whitney_p"] is None
    flat = robustness.compare([1.0, 1.0, 1.0], [1.0, 1.0])
    assert flat["welch_p"] is None and flat["hedges_g"] is None and flat["notes"]
    with pytest.raises(ValueError, match="finite"):
        robustness.compare([1.0, np.nan], [1.0, 2.0])


def test_chunked_evaluation_changes_no_number(monkeypatch):
    from sigmascope.robustness import perturb

    landscape, thetas = bump(3), np.random.default_rng(0).normal(size=(7, 3))
    whole = perturbation_studies(landscape, thetas, [0.1] * 7, perturbations=50, seed=2)
    monkeypatch.setattr(perturb, "CHUNK_ELEMENTS", 2 * 51 * 3)  # two thetas per chunk, the last one padded
    chunked = perturbation_studies(landscape, thetas, [0.1] * 7, perturbations=50, seed=2)
    for a, b in zip(whole, chunked):
        assert np.array_equal(a.values, b.values) and np.array_equal(a.unperturbed_values, b.unperturbed_values)
