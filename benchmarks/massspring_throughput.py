"""Benchmark: simulations per second of the mass-spring robot (681 steps, 14 masses, 30 springs,
a 68-32-30 controller), a whole population at once.

    .venv/bin/python benchmarks/massspring_throughput.py [--repeats N] [--populations 20,200]

In one process, float64 (as the CLI runs), after a warm-up call, the median of ``--repeats``
calls of:

- **sigmascope**: the registered landscape's fitness, ``jax.jit`` of ``vmap`` over the
  population of ``lax.scan`` over the steps (what the recipe's ES runs evaluate);
- **the peer**: ``massspring.simulate_numpy``, the same simulator in plain numpy: a Python loop
  over the steps, numpy over population, masses and springs. The distances must agree (1e-9);
- **the gradient**: ``jax.grad`` of one episode (Guided-ES's and gradient descent's surrogate),
  jitted, for the cost of a differentiated simulation against a plain one.

It prints the ratio of simulations per second, sigmascope over the peer, per population size.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import harness
import numpy as np


def median_seconds(call, repeats: int) -> float:
    call()  # warm-up: compilation, caches
    times = []
    for _ in range(repeats):
        began = time.perf_counter()
        call()
        times.append(time.perf_counter() - began)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--populations", default="20,200")
    args = parser.parse_args()

    jax = harness.start_jax(x64=True)
    import jax.numpy as jnp

    from sigmascope.landscapes import massspring

    task = massspring.make("naive")
    controller = massspring.Controller.for_robot(massspring.robot_b())
    fitness = jax.jit(task.fitness_fn)
    rows = []
    for population in [int(p) for p in args.populations.split(",")]:
        thetas = np.stack([controller.initial(seed) for seed in range(population)])
        batch = jnp.asarray(thetas)
        ours = np.asarray(fitness(batch, None))
        peer = massspring.simulate_numpy(thetas)[:, massspring.HEAD, 0] - massspring.robot_b().positions[0, 0]
        agree = float(np.max(np.abs(ours - peer)))
        assert agree < 1e-9, agree
        jax_s = median_seconds(lambda batch=batch: fitness(batch, None).block_until_ready(), args.repeats)
        numpy_s = median_seconds(lambda thetas=thetas: massspring.simulate_numpy(thetas), max(3, args.repeats // 2))
        rows.append({"population": population, "jax_seconds": jax_s, "numpy_seconds": numpy_s,
                     "jax_simulations_per_s": population / jax_s, "numpy_simulations_per_s": population / numpy_s,
                     "ratio": numpy_s / jax_s, "max_difference": agree})
    gradient = jax.jit(jax.grad(task.surrogate))
    theta = jnp.asarray(controller.initial(0))
    gradient_s = median_seconds(lambda: gradient(theta).block_until_ready(), args.repeats)
    one = jax.jit(lambda t: task.surrogate(t))
    forward_s = median_seconds(lambda: one(theta).block_until_ready(), args.repeats)
    for row in rows:
        print(json.dumps(row))
        print(f"population {row['population']:4d}: sigmascope {row['jax_simulations_per_s']:8.0f} simulations/s, "
              f"numpy {row['numpy_simulations_per_s']:6.0f} simulations/s, ratio {row['ratio']:.1f}x "
              f"(medians of {args.repeats} and {max(3, args.repeats // 2)} calls)")
    print(json.dumps({"gradient_seconds": gradient_s, "forward_seconds": forward_s, "ratio": gradient_s / forward_s}))
    print(f"one episode: forward {forward_s * 1e3:.1f} ms, forward and gradient {gradient_s * 1e3:.1f} ms "
          f"({gradient_s / forward_s:.1f}x)")


if __name__ == "__main__":
    main()
