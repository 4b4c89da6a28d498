"""The five 2-D landscapes of Lehman, Chen, Clune & Stanley (2018), "ES Is More Than Just a
Traditional Finite-Difference Approximator", section 3.1 and Figure 1.

The paper publishes no formulas, only pictures and behaviours; these are sigmascope's own
designs, chosen so that every behaviour of its Figures 2 to 6 appears (docs/landscapes.md
derives the numbers). All five are deterministic, dimensionless, and maximized.

Shared pieces, with theta = (x, y):

- x-profile ``p(x)``: 0 for x < -1, the ramp (x + 1) / 2 on [-1, 1], and beyond x = 1 a
  Gaussian roll-off exp(-(x - 1)^2 / (2 * 0.1^2)). The roll-off replaces a hard border: a
  border step would give a finite-difference follower (epsilon 1e-7) a 10^7 gradient, and a
  momentum follower that overshoots x = 1 would coast off into a zero plateau forever.
- y-envelope ``e(y) = exp(-y^2 / (2 * 0.5^2))``.
- ramp ``R(x, y) = p(x) e(y)``: fitness rises to the right, maximal at (1, 0).

Every formula is written once against an array namespace ``xp`` (``jax.numpy`` for the
landscapes, plain ``numpy`` for the benchmark's reference loop), so both evaluate the same maths.
Finite differences with epsilon 1e-7 need float64: enable ``jax_enable_x64``.
"""

from __future__ import annotations

from functools import partial

import jax.numpy as jnp

from sigmascope.landscapes.base import Landscape
from sigmascope.landscapes.catalog import BUILT_IN

BOX = ((-1.0, 1.2), (-1.0, 1.0))
START = (-0.9, 0.0)

RAMP_WIDTH_Y = 0.5  # y-envelope standard deviation
ROLLOFF_WIDTH = 0.1  # Gaussian fall-off beyond x = 1

DONUT_WIDTH = 0.35  # standard deviation s of the donut's Gaussian peak at the origin
DONUT_HOLE = 0.05  # radius h of the zero-fitness hole around the peak

PATH_WIDTH_SLOPE = 0.15  # path half-width w(x) = 0.15 (1 - x) ...
PATH_MIN_WIDTH = 1e-3  # ... never below this, so the formula stays finite at x >= 1

PEAK_POSITIONS = (-0.6, -0.4, -0.2, 0.0)  # x of the fleeting peaks, all at y = 0
PEAK_HEIGHTS = (0.12, 0.12, 0.12, 0.3)
PEAK_WIDTH = 0.03  # isotropic standard deviation of each peak

GAP = (0.0, 0.1)  # x-interval of zero fitness in the Gradient Gap
CLIFF_X = 0.0  # Gradient Cliff: zero fitness for x >= CLIFF_X


def _profile(x, xp):
    ramp = (x + 1.0) / 2.0
    rolloff = xp.exp(-((x - 1.0) ** 2) / (2.0 * ROLLOFF_WIDTH**2))
    return xp.where(x < -1.0, 0.0, xp.where(x > 1.0, rolloff, ramp))


def _envelope(y, xp):
    return xp.exp(-(y**2) / (2.0 * RAMP_WIDTH_Y**2))


def ramp(theta, xp=jnp):
    """R(x, y) = p(x) e(y): the smooth rising ramp the other landscapes are built on."""
    return _profile(theta[..., 0], xp) * _envelope(theta[..., 1], xp)


def donut(theta, xp=jnp):
    """Donut: exp(-r^2 / (2 s^2)) with s = 0.35, and exactly 0 for r < h = 0.05.

    A single Gaussian peak at the origin whose small neighbourhood, peak included, has zero
    fitness. The hole is narrow enough that an ES of sigma 0.16 gains more from the peak's
    shoulders than it loses in the hole, so its mean settles in the hole (Figure 2a).
    """
    r2 = theta[..., 0] ** 2 + theta[..., 1] ** 2
    peak = xp.exp(-r2 / (2.0 * DONUT_WIDTH**2))
    return xp.where(r2 < DONUT_HOLE**2, 0.0, peak)


def narrowing_path(theta, xp=jnp):
    """Narrowing Path: p(x) exp(-y^2 / (2 w(x)^2)) with w(x) = max(0.15 (1 - x), 1e-3).

    Fitness rises to the right along y = 0 while the path's width shrinks linearly to nothing
    at x = 1, so a search distribution of spread sigma stops where the path becomes narrower
    than about sigma (for small w the Gaussian-smoothed height is about w / sqrt(w^2 + sigma^2)).
    """
    x, y = theta[..., 0], theta[..., 1]
    width = xp.maximum(PATH_WIDTH_SLOPE * (1.0 - x), PATH_MIN_WIDTH)
    return _profile(x, xp) * xp.exp(-(y**2) / (2.0 * width**2))


def fleeting_peaks(theta, xp=jnp):
    """Fleeting Peaks: R(x, y) + sum_k h_k exp(-((x - x_k)^2 + y^2) / (2 * 0.03^2)).

    Peaks at x_k = -0.6, -0.4, -0.2, 0.0 (y = 0) with heights 0.12, 0.12, 0.12, 0.3. Each is
    a local optimum of the fitness itself (its slope, up to h / 0.03 * 0.61 = 2.4, beats the
    ramp's 0.5). Smoothed by sigma 0.048 a 2-D peak shrinks by 0.03^2 / (0.03^2 + sigma^2):
    the three low ones stop being optima (they only slow the mean down) while the tall last
    one still traps it; smoothed by sigma 0.16 none of them matters.
    """
    x, y = theta[..., 0], theta[..., 1]
    total = ramp(theta, xp)
    for position, height in zip(PEAK_POSITIONS, PEAK_HEIGHTS):
        total = total + height * xp.exp(-((x - position) ** 2 + y**2) / (2.0 * PEAK_WIDTH**2))
    return total


def gradient_gap(theta, xp=jnp):
    """Gradient Gap: R(x, y), but exactly 0 for 0 <= x <= 0.1.

    A flat, gradient-free valley across the ramp: a follower of the local gradient stops at
    its left edge; an ES whose distribution reaches across (sigma 0.18) sees the higher side.
    """
    x = theta[..., 0]
    in_gap = (x >= GAP[0]) & (x <= GAP[1])
    return xp.where(in_gap, 0.0, ramp(theta, xp))


def gradient_cliff(theta, xp=jnp):
    """Gradient Cliff (the control for the gap): R(x, y) for x < 0, and 0 for all x >= 0.

    Nothing good lies beyond the edge: an ES that looks across stays on the high side, while
    momentum carries a finite-difference follower into the zero region.
    """
    return xp.where(theta[..., 0] >= CLIFF_X, 0.0, ramp(theta, xp))


FORMULAS = {
    "donut": donut,
    "narrowing-path": narrowing_path,
    "fleeting-peaks": fleeting_peaks,
    "gradient-gap": gradient_gap,
    "gradient-cliff": gradient_cliff,
}

_CONSTANTS = {
    "donut": {"width": DONUT_WIDTH, "hole_radius": DONUT_HOLE},
    "narrowing-path": {"width_slope": PATH_WIDTH_SLOPE, "min_width": PATH_MIN_WIDTH},
    "fleeting-peaks": {
        "peak_positions": list(PEAK_POSITIONS),
        "peak_heights": list(PEAK_HEIGHTS),
        "peak_width": PEAK_WIDTH,
    },
    "gradient-gap": {"gap": list(GAP)},
    "gradient-cliff": {"cliff_x": CLIFF_X},
}

def _fitness(formula, thetas, key=None):
    del key  # deterministic
    return formula(jnp.asarray(thetas), jnp)


def _surrogate(formula, theta):
    return formula(theta, jnp)


def make(name: str) -> Landscape:
    """The Lehman landscape ``name`` (its description is the catalog's)."""
    formula = FORMULAS[name]
    constants = {
        "ramp_width_y": RAMP_WIDTH_Y,
        "rolloff_width": ROLLOFF_WIDTH,
        **_CONSTANTS[name],
    }
    return Landscape(
        name=name,
        description=BUILT_IN[name].description,
        dimension=2,
        start=START,
        box=BOX,
        deterministic=True,
        fitness_fn=partial(_fitness, formula),
        pure_jax=True,
        # The exact formula is its own surrogate; its gradient is zero on the flat parts,
        # which is exactly what misleads gradient followers here.
        surrogate=partial(_surrogate, formula),
        constants=constants,
    )
