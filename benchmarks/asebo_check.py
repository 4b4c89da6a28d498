"""Check: sigmascope's ASEBO (``sigmascope.optimizers.ASEBO``) against evosax's ASEBO, and the
ASEBO paper's claim (Choromanski et al. 2019) of fewer evaluations where the gradients live in
a low-dimensional subspace. Not a timing; the wall time of the whole script is printed anyway.

    .venv/bin/python benchmarks/asebo_check.py

Everything runs in float64 (x64 on, as the tests run it), compilation included.

(a) Final costs against evosax 0.3.2's ``evosax.algorithms.ASEBO``: 20 dimensions, 20
candidates (10 antithetic pairs), sigma 0.05 per coordinate, Adam, from the origin, seeds 0-9:

- the sphere sum (x - 1)^2 with Adam 0.05 for 200 generations;
- the Rosenbrock function with Adam 0.02 for 300 generations.

evosax minimizes the raw cost; its fixed subspace has 5 dimensions (a buffer of 6 gradients, so
6 warm-up generations), and its std is the whole perturbation's length (its covariance has
trace 1), so it is given sigma sqrt(20). sigmascope maximizes -cost with raw fitness
(``shaping="none"``), the estimate rescaled to length n before Adam (``normalize=True``), as
evosax does, a subspace chosen by explained variance 0.995 from its 20 stored gradients after
the same 6 warm-up iterations, all seeds in one ``run_fused`` call. Each side draws its own
noise, so the final costs are compared as distributions over the seeds: median, 25th and 75th
percentiles, and a two-sided Mann-Whitney U test (scipy; final costs are skewed, hence ranks).

(b) The paper's claim: f = -|A theta|^2 in n = 100, A of rank 5 (a random 5-dimensional subspace
from ``numpy.random.default_rng(0)``, row scales 1 to 3, the start 3 N(0, I) from the same
generator). ASEBO and OpenAI-ES (``OpenES``) with the same sigma 0.05, population 50, learning
rate 0.05 and the ``normalized`` step (length lr), 300 iterations: the evaluations until the
fitness at the mean first reaches 1e-3 of its start (iteration index times 50), median over seeds
0-4, and over seeds 0-9 to show the spread.
"""

from __future__ import annotations

import time

import numpy as np
from harness import start_jax

STARTED = time.perf_counter()
jax = start_jax(x64=True)
import jax.numpy as jnp  # noqa: E402
import optax  # noqa: E402
from evosax.algorithms import ASEBO as EvosaxASEBO  # noqa: E402
from scipy.stats import mannwhitneyu  # noqa: E402

from sigmascope import landscapes  # noqa: E402
from sigmascope.optimizers import ASEBO, OpenES, run_fused  # noqa: E402

DIMENSION, POPULATION, SIGMA, SEEDS = 20, 20, 0.05, list(range(10))


def sphere(x):
    return jnp.sum((x - 1.0) ** 2, axis=-1)


def rosenbrock(x):
    return jnp.sum(100.0 * (x[..., 1:] - x[..., :-1] ** 2) ** 2 + (1.0 - x[..., :-1]) ** 2, axis=-1)


def evosax_costs(cost, learning_rate, generations):
    """evosax's ASEBO from the origin, one compiled call over the seeds: the cost at its final mean."""
    strategy = EvosaxASEBO(population_size=POPULATION, solution=jnp.zeros(DIMENSION), subspace_dims=5,
                           optimizer=optax.adam(learning_rate),
                           std_schedule=optax.constant_schedule(SIGMA * np.sqrt(DIMENSION)))
    params = strategy.default_params

    def one_run(seed):
        def step(state, key):
            ask_key, tell_key = jax.random.split(key)
            candidates, state = strategy.ask(ask_key, state, params)
            state, _ = strategy.tell(tell_key, candidates, cost(candidates), state, params)
            return state, None

        state = strategy.init(jax.random.key(seed), jnp.zeros(DIMENSION), params)
        keys = jax.random.split(jax.random.key(1000 + seed), generations)
        return cost(jax.lax.scan(step, state, keys)[0].mean)

    return np.asarray(jax.jit(jax.vmap(one_run))(jnp.asarray(SEEDS)))


def sigmascope_costs(cost, learning_rate, generations):
    """sigmascope's ASEBO on -cost from the origin, all seeds in one fused call: the final cost."""
    landscape = landscapes.Landscape(name="asebo-check", description="-cost", dimension=DIMENSION,
                                     start=(0.0,) * DIMENSION, fitness_fn=lambda thetas, key: -cost(thetas))
    asebo = ASEBO(sigma=SIGMA, population_size=POPULATION, learning_rate=learning_rate, update="adam",
                  shaping="none", normalize=True, warmup=6)
    return np.array([-record.final_fitness for record in run_fused(asebo, landscape, generations, seeds=SEEDS)])


def quartiles(values):
    low, median, high = np.percentile(values, [25, 50, 75])
    return f"{median:.4g} [{low:.4g}, {high:.4g}]"


def part_a():
    print("(a) final cost, median [25th, 75th percentile] over seeds 0-9")
    print("| function | start | sigmascope | evosax | Mann-Whitney U p |")
    print("|---|---:|---:|---:|---:|")
    for name, cost, learning_rate, generations in (("sphere, Adam 0.05, 200 gen.", sphere, 0.05, 200),
                                                   ("Rosenbrock, Adam 0.02, 300 gen.", rosenbrock, 0.02, 300)):
        ours = sigmascope_costs(cost, learning_rate, generations)
        theirs = evosax_costs(cost, learning_rate, generations)
        p = mannwhitneyu(ours, theirs, alternative="two-sided").pvalue
        start = float(cost(jnp.zeros(DIMENSION)))
        print(f"| {name} | {start:.4g} | {quartiles(ours)} | {quartiles(theirs)} | {p:.3f} |")
        print(f"|   per seed | | {' '.join(f'{v:.3g}' for v in ours)} | {' '.join(f'{v:.3g}' for v in theirs)} | |")


def low_rank_quadratic(dimension=100, rank=5):
    rng = np.random.default_rng(0)
    rows = np.linalg.qr(rng.standard_normal((dimension, rank)))[0].T
    matrix = jnp.asarray(rows * np.linspace(1.0, 3.0, rank)[:, None])
    start = 3.0 * rng.standard_normal(dimension)
    return landscapes.Landscape(name="low-rank-quadratic", description="-|A theta|^2, A of rank 5",
                                dimension=dimension, start=tuple(start),
                                fitness_fn=lambda thetas, key: -jnp.sum((thetas @ matrix.T) ** 2, axis=-1))


def evaluations_to_target(optimizer, landscape, seeds, iterations=300):
    """Per seed, the evaluations until the fitness at the mean reaches 1e-3 of its start (None: never)."""
    target = 1e-3 * float(landscape.fitness(jnp.asarray(landscape.start)[None])[0])
    counts = []
    for record in run_fused(optimizer, landscape, iterations, seeds=seeds):
        fitness = np.append(record.fitness, record.final_fitness)
        hit = fitness >= target
        counts.append(int(np.argmax(hit)) * optimizer.population_size if hit.any() else None)
    return counts


def part_b():
    quadratic = low_rank_quadratic()
    shared = dict(sigma=0.05, population_size=50, learning_rate=0.05, update="normalized")
    print("\n(b) evaluations to reach 1e-3 of the start, n = 100, rank 5, 300 iterations")
    print("| seeds | ASEBO median | OpenAI-ES median | ratio | ASEBO per seed | OpenAI-ES per seed |")
    print("|---|---:|---:|---:|---|---|")
    for seeds in (range(5), range(10)):
        found = {name: evaluations_to_target(optimizer, quadratic, seeds)
                 for name, optimizer in (("asebo", ASEBO(**shared)), ("openai-es", OpenES(**shared)))}
        if any(None in counts for counts in found.values()):
            print(f"| 0-{seeds[-1]} | some run never reached the target: {found} |")
            continue
        medians = {name: float(np.median(counts)) for name, counts in found.items()}
        print(f"| 0-{seeds[-1]} | {medians['asebo']:.0f} | {medians['openai-es']:.0f} | "
              f"{medians['asebo'] / medians['openai-es']:.3f} | {' '.join(map(str, found['asebo']))} | "
              f"{' '.join(map(str, found['openai-es']))} |")


if __name__ == "__main__":
    part_a()
    part_b()
    print(f"\nwall time of the whole script: {time.perf_counter() - STARTED:.1f} s")
