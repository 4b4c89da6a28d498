"""The first iterations of every recipe, pinned: what tests/test_recipe_pins.py compares against.

Each recipe of ``sigmascope.recipes.RECIPES`` that runs here in seconds is run through its own
``run_all`` for seed 0 with a budget of a few iterations per method (``BUDGETS``), and each of
its records is reduced to a few small arrays (``digest``): the fitness of the mean per
iteration, the final fitness, the step sizes, the evaluation counts, and the kept means as
their first coordinates and four fixed projections. ``tests/data/recipe_pins/NAME.npz`` holds
them. A change that moves a recipe's numbers then fails the test in the commit that makes it,
whose message must say why; after it, the pins are written again:

    .venv/bin/python tests/recipe_pins.py --write [NAME ...]   # every recipe, or those named
    .venv/bin/python tests/recipe_pins.py --check [NAME ...]   # what the test does, with timings

Integers (evaluation counts, iteration counts) must match exactly. Floats must match within
``RTOL``: the same code rounds differently on another CPU, because OpenBLAS picks its kernels
by CPU (numpy's float32 products in the MuJoCo pendulum's policy) and XLA compiles for the
CPU's vector units. A few iterations keep that rounding from growing: the kurenkov2021 CMA-ES
runs of benchmarks/RESULTS.md ("The kurenkov2021 CMA-ES drift") moved by a whole trajectory
after tens of iterations, from rounding differences of 1e-15 at the first.
"""

from __future__ import annotations

import argparse
import re
import sys
import time
from pathlib import Path

import numpy as np

PINS = Path(__file__).parent / "data" / "recipe_pins"
SEED = 0
# rtol: two CPUs' roundings differ in the last bits of an operation (float32: 6e-8 relative), and
# chaotic episodes amplify that each iteration. Within these budgets OpenBLAS's SkylakeX kernels
# (OPENBLAS_CORETYPE=SkylakeX) moved no pinned float by more than 8e-9 relative against the
# Haswell kernels the pins were written with (kurenkov2021, lehman2018-humanoid). XLA's own
# choice of vector units could not be varied here (--xla_cpu_max_isa changed no result), so its
# margin is the float32 one. atol: a fitness that is zero.
RTOL, ATOL = 1e-6, 1e-9
COORDINATES = 8  # the kept means' first coordinates that the pins hold
PROJECTIONS = 4  # and their projections onto this many fixed random directions

# Each recipe's run_all budget (its own unit: real episodes for kurenkov2021, simulations for
# the mass-spring recipe, iterations for the others), chosen for a few iterations per method.
BUDGETS = {
    # Guided-ES 3 iterations (3 episodes each), vanilla ES 1 (11), CMA-ES 1 (7): CMA-ES's candidates
    # (sigma 0.92) are chaotic swing-ups, whose costs differ by 5e-5 between OpenBLAS kernels at
    # its second iteration and by 1e-3 at its third.
    "kurenkov2021": 9,
    "kurenkov2021-massspring": 42,  # gradient descent 42 (one simulation each), the ES methods 2
    "kurenkov2021-rig": 9,  # the same, on the emulated rig in lock-step
    "lehman2018": 3,
    "lehman2018-humanoid": 2,
    "maheswaranathan2019": 3,
    "zhang2020": 2,
    "zhang2020-mujoco": 2,
}


def run(name: str):
    """``name``'s (configuration, record) pairs for seed ``SEED`` within ``BUDGETS[name]``."""
    import jax

    jax.config.update("jax_enable_x64", True)  # as the command line runs every recipe
    from sigmascope import recipes

    recipe = recipes.get(name)
    return recipe.run_all(seeds=[SEED], iterations=BUDGETS[name])


def _projections(size: int) -> np.ndarray:
    return np.random.default_rng(12345).standard_normal((size, PROJECTIONS)) / np.sqrt(size)


def digest(results) -> dict[str, np.ndarray]:
    """Each record's small arrays, under ``<index>-<slug>/<what>`` in ``run_all``'s order."""
    pinned: dict[str, np.ndarray] = {}
    for index, (_, record) in enumerate(results):
        tag = f"{index:02d}-" + re.sub(r"[^a-z0-9]+", "-", str(record.run.get("slug", record.label)).lower())
        if "task" in record.run:
            tag += f"-{record.run['task']}"
        pinned[f"{tag}/fitness"] = np.asarray(record.fitness, dtype=float)
        # Not final_expected_fitness: the candidates around the final mean are a generation ahead
        # (kurenkov2021's CMA-ES: 5e-5 apart between OpenBLAS kernels after one iteration).
        pinned[f"{tag}/final"] = np.array([record.final_fitness], dtype=float)
        for name in ("sigma", "expected_fitness", "best_fitness"):
            if name in record.arrays:
                pinned[f"{tag}/{name}"] = np.asarray(record.arrays[name], dtype=float)
        if "evaluations" in record.arrays:
            pinned[f"{tag}/evaluations"] = np.asarray(record.arrays["evaluations"], dtype=np.int64)
        means = np.asarray(record.mean_trajectory, dtype=float)
        pinned[f"{tag}/mean_coordinates"] = means[:, :COORDINATES]
        pinned[f"{tag}/mean_projections"] = means @ _projections(means.shape[1])
    return pinned


def differences(expected: dict[str, np.ndarray], actual: dict[str, np.ndarray]) -> list[str]:
    """What differs: keys, shapes, integers at all, floats beyond ``RTOL``."""
    found = [f"{key}: missing now" for key in sorted(set(expected) - set(actual))]
    found += [f"{key}: new" for key in sorted(set(actual) - set(expected))]
    for key in sorted(set(expected) & set(actual)):
        old, new = expected[key], actual[key]
        if old.shape != new.shape:
            found.append(f"{key}: shape {old.shape} -> {new.shape}")
        elif np.issubdtype(old.dtype, np.integer):
            if not np.array_equal(old, new):
                found.append(f"{key}: {old.tolist()} -> {new.tolist()}")
        elif not np.allclose(new, old, rtol=RTOL, atol=ATOL, equal_nan=True):
            with np.errstate(divide="ignore", invalid="ignore"):
                relative = np.nanmax(np.abs(new - old) / np.maximum(np.abs(old), ATOL))
            found.append(f"{key}: relative difference up to {relative:.3g} (allowed {RTOL:g})")
    return found


def path(name: str) -> Path:
    return PINS / f"{name}.npz"


def load(name: str) -> dict[str, np.ndarray]:
    with np.load(path(name), allow_pickle=False) as stored:
        return {key: stored[key] for key in stored.files}


def write(name: str) -> Path:
    PINS.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path(name), **digest(run(name)))
    return path(name)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--write", action="store_true", help="write the pins (default: check them)")
    parser.add_argument("--check", action="store_true", help="compare fresh runs with the pins")
    parser.add_argument("names", nargs="*", help=f"recipes (default: {', '.join(BUDGETS)})")
    args = parser.parse_args(argv)
    failed = 0
    for name in args.names or list(BUDGETS):
        began = time.perf_counter()
        if args.write:
            print(f"{name}: wrote {write(name)} in {time.perf_counter() - began:.1f} s")
            continue
        found = differences(load(name), digest(run(name)))
        failed += bool(found)
        print(f"{name}: {'differs' if found else 'same'} ({time.perf_counter() - began:.1f} s)")
        for line in found:
            print(f"  {line}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
