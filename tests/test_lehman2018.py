"""The qualitative results of Lehman et al. 2018, Figures 2 to 6, with the recipe's settings.

Every seed (0-4) must show the behaviour, not just the median.
"""

import numpy as np
import pytest

from sigmascope import landscapes, optimizers
from sigmascope.landscapes import synthetic
from sigmascope.recipes import lehman2018


def runs(results, figure, method, sigma=None, momentum=0.0):
    chosen = [
        r for c, r in results
        if c.figure == figure and c.method == method and (sigma is None or c.sigma == sigma)
        and (method == "es" or c.momentum == momentum)
    ]
    assert len(chosen) == 5
    return chosen


def final_x(records):
    return np.array([r.final_mean[0] for r in records])


def radius(records):
    return np.array([np.linalg.norm(r.final_mean) for r in records])


def test_every_configuration_ran_for_every_seed(lehman_results):
    assert len(lehman_results) == len(lehman2018.configurations()) * 5
    assert all(r.iterations == lehman2018.ITERATIONS for _, r in lehman_results)
    assert all(r.arrays["nonfinite"].sum() == 0 for _, r in lehman_results)


def test_figure2_donut(lehman_results):
    hole = synthetic.DONUT_HOLE
    high = runs(lehman_results, "fig2", "es", 0.16)
    # High sigma sits in the hole: fitness at the mean is the landscape's minimum, 0 ...
    assert np.all(radius(high) < hole)
    assert all(r.final_fitness == 0.0 for r in high)
    # ... while the expected fitness of its distribution is high (Figure 3a).
    # (One population of 100 is a noisy estimate: average the last 100 iterations.)
    assert all(np.mean(r.expected_fitness[-100:]) > 0.7 for r in high)
    assert all(r.final_expected_fitness > 0.6 for r in high)
    # sigma 0.04 keeps its tail out of the hole; 0.002 and FD end at the hole's edge.
    middle = radius(runs(lehman_results, "fig2", "es", 0.04))
    low = radius(runs(lehman_results, "fig2", "es", 0.002))
    fd = radius(runs(lehman_results, "fig2", "fd"))
    assert np.all((middle > hole + 1.5 * 0.04) & (middle < hole + 3.5 * 0.04))
    assert np.all(np.abs(low - hole) < 0.04)
    assert np.all(np.abs(fd - hole) < 0.01)
    assert np.all(low < middle)


def test_figure4_narrowing_path(lehman_results):
    fd = final_x(runs(lehman_results, "fig4", "fd"))
    low = final_x(runs(lehman_results, "fig4", "es", 0.0005))
    middle = final_x(runs(lehman_results, "fig4", "es", 0.03))
    high = final_x(runs(lehman_results, "fig4", "es", 0.12))
    # FD traverses the whole path, then low sigma, middle, and high sigma stops earliest.
    assert np.all(fd > 0.99)
    assert fd.min() > low.max() and low.min() > middle.max() and middle.min() > high.max()
    assert all(r.final_fitness > 0.5 for r in runs(lehman_results, "fig4", "es", 0.0005))


def test_figure5_fleeting_peaks(lehman_results):
    first, last = synthetic.PEAK_POSITIONS[0], synthetic.PEAK_POSITIONS[-1]
    assert np.all(final_x(runs(lehman_results, "fig5", "es", 0.16)) > last + 0.5)  # passes every peak
    assert np.all(np.abs(final_x(runs(lehman_results, "fig5", "es", 0.048)) - last) < 0.05)
    assert np.all(np.abs(final_x(runs(lehman_results, "fig5", "es", 0.002)) - first) < 0.03)
    assert np.all(np.abs(final_x(runs(lehman_results, "fig5", "fd")) - first) < 0.03)


def test_figure6_gradient_gap(lehman_results):
    lo, hi = synthetic.GAP
    assert np.all(final_x(runs(lehman_results, "fig6-gap", "es", 0.18)) > hi + 0.3)
    plain = runs(lehman_results, "fig6-gap", "fd")
    assert np.all(final_x(plain) <= hi) and all(r.mean[:, 0].max() <= hi for r in plain)
    momentum = runs(lehman_results, "fig6-gap", "fd", momentum=0.9)
    assert np.all(final_x(momentum) > hi + 0.3) and all(r.final_fitness > 0.5 for r in momentum)


def test_figure6_gradient_cliff(lehman_results):
    es = runs(lehman_results, "fig6-cliff", "es", 0.18)
    assert np.all(final_x(es) < synthetic.CLIFF_X) and all(r.final_fitness > 0.2 for r in es)
    glide = runs(lehman_results, "fig6-cliff", "fd", momentum=0.9)
    assert np.all(final_x(glide) > synthetic.CLIFF_X + 0.1) and all(r.final_fitness == 0.0 for r in glide)


def test_figure3_expected_fitness_differs_from_fitness_at_the_mean(lehman_results):
    for figure, sigma in lehman2018.FIGURE3:
        record = runs(lehman_results, figure, "es", sigma)[0]
        late = slice(record.iterations // 2, None)
        gap = record.expected_fitness[late] - record.fitness[late]
        assert abs(np.mean(gap)) > 0.05, figure


@pytest.mark.parametrize("momentum, crosses", [(0.0, False), (0.7, False), (0.9, True), (0.95, True)])
def test_momentum_threshold_for_crossing_the_gap(momentum, crosses):
    """The paper: finite differences cross the gap with momentum of about 0.8 or more."""
    fd = lehman2018.fd_optimizer()
    record = optimizers.run_fused(
        fd, landscapes.get("gradient-gap"), 600, learning_rate=lehman2018.FD_LEARNING_RATE, momentum=momentum
    )[0]
    assert (record.final_mean[0] > synthetic.GAP[1]) == crosses
