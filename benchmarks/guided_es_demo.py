"""Benchmark: the Guided-ES paper's least-squares demo (``sigmascope reproduce
maheswaranathan2019``'s two ES methods), sigmascope against evosax's ``GuidedES``.

    .venv/bin/python benchmarks/guided_es_demo.py [--repeats N] [--seeds S] [--quick]

The problem is sigmascope's registered ``least-squares`` landscape (n = 1000, m = 2000, the
biased surrogate gradient with fresh noise each step; Maheswaranathan et al. 2019). Both sides
run the recipe's two ES configurations on it, from x = 0, for 10,000 iterations, for the same
seeds, in float32 (JAX's default, as evosax's users run it):

- Guided-ES: sigma 0.1, alpha 0.5, beta 2, k 1, one antithetic pair, SGD at 0.2;
- vanilla ES: the same with alpha 1 and beta 1 (the reference notebooks' vanilla ES).

What is timed (wall clock, ``time.perf_counter``, compilation included: each timing runs in a
fresh process with JAX's persistent compilation cache off):

- sigmascope: the recipe's own call for those two configurations,
  ``maheswaranathan2019.run_together``: one ``run_fused`` call over both configurations and
  every seed (alpha and beta per run), run records built (means kept every 100th iteration, as
  the recipe keeps them). Each iteration then computes every run's surrogate gradient and
  evaluates every run's candidates in one matrix product each.
- sigmascope-apart: one ``run_fused`` call per configuration, as the recipe ran them before;
  the difference from the above is what running the two together buys.
- evosax: ``GuidedES(population_size=2, subspace_dims=1, optimizer=optax.sgd(0.2),
  std_schedule=constant(0.1))`` with ``alpha``/``beta`` set in its params, one compiled
  ``jit(vmap over seeds (lax.scan over iterations))`` per configuration. The loop does what
  sigmascope's runner does: each step computes the surrogate gradient at the mean (the
  landscape's own oracle, with its own key per step) and hands it to evosax through
  ``state.replace(grad=...)`` as its docs say, evaluates the mean in the same batch as the
  candidates, keeps the fitness at the mean each iteration and the mean every 100th, and one
  last step evaluates the final mean. evosax minimizes: it is told the loss, -fitness, and
  given the loss gradient.

The two sides estimate the gradient with the same formula (beta / (2 sigma^2) times the
antithetic difference times the perturbation, with P = 1) but draw their own random numbers,
so final losses are compared as medians over seeds. The table is loss - loss* = f* - fitness
at the final mean; the target is "equal or better", which the script reads as: sigmascope's
median no worse than evosax's by more than the seeds' spread allows (four standard errors of
a difference of two medians). sigmascope's third method, gradient descent on the surrogate,
has no evosax counterpart and is not timed; its final gap is printed from the same seeds.

Each iteration reads the 8 MB matrix A three times (the candidates' product, and the
surrogate's A x and A^T r, each for all runs at once); the script prints what that comes to
in GB/s over the execution time (the part's time less its compilation), beside what numpy
reads per second from an array of A's size (which fits in this machine's L3 cache) and
from one of 256 MB (which does not), as a BLAS dot product of the array with itself.
It also prints the arithmetic rate (five products of 2 m n flops per run and iteration) beside
numpy's on a wide matrix product. Target (issue 25): sigmascope at least 2x evosax.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time

from harness import CompileClock, peak_rss_mib, run_worker, start_jax, take_turns

STARTED = time.perf_counter()  # in a worker: before any library is imported
PARTS = ("sigmascope", "sigmascope-apart", "evosax")
ES_SLUGS = ("guided-es", "vanilla-es")
TARGET = 2.0  # sigmascope at least this many times faster than evosax


def work_sigmascope(seeds, iterations, together=True):
    jax = start_jax(x64=False)
    from sigmascope import landscapes
    from sigmascope.optimizers import run_fused
    from sigmascope.recipes import maheswaranathan2019 as recipe

    imported, imports = peak_rss_mib(), time.perf_counter() - STARTED
    clock = CompileClock(jax)
    clock.phase = "es"
    problem = landscapes.get("least-squares")
    configs = {c.slug: c for c in recipe.configurations()}

    began = time.perf_counter()
    gaps, seconds = {}, {}
    if together:  # exactly the recipe's call (run_all makes it for these two)
        for config, record in recipe.run_together([configs[s] for s in ES_SLUGS], problem, seeds, iterations):
            gaps.setdefault(config.slug, []).append(float(recipe.gap(record)[-1]))
    else:
        for slug in ES_SLUGS:
            started = time.perf_counter()
            records = run_fused(configs[slug].optimizer(), problem, iterations, seeds=list(seeds),
                                dtype="float32", mean_every=recipe.MEAN_EVERY)
            seconds[slug] = time.perf_counter() - started
            gaps[slug] = [float(recipe.gap(r)[-1]) for r in records]
    ended = time.perf_counter()
    clock.phase = None  # not timed, nor counted as compilation: the baseline, for the f - f* table
    records = run_fused(configs["surrogate-descent"].optimizer(), problem, iterations, seeds=list(seeds),
                        dtype="float32", mean_every=recipe.MEAN_EVERY)
    gaps["surrogate-descent"] = [float(recipe.gap(r)[-1]) for r in records]
    return {
        "seconds": ended - began,
        "per_config": seconds,
        "compile": clock.seconds.get("es", 0.0),
        "imports": imports,
        "peak_imported": imported,
        "peak": peak_rss_mib(),
        "gaps": gaps,
        "dtype": str(records[0].final_mean.dtype),
        "phases": {"baseline": time.perf_counter() - ended},
        "extra_phases": ["baseline"],
    }


def work_evosax(seeds, iterations):
    jax = start_jax(x64=False)  # JAX's default: float32, as evosax's users run it
    import jax.numpy as jnp
    import optax
    from evosax.algorithms import GuidedES

    from sigmascope import landscapes
    from sigmascope.recipes import maheswaranathan2019 as recipe

    imported, imports = peak_rss_mib(), time.perf_counter() - STARTED
    clock = CompileClock(jax)
    clock.phase = "es"
    problem = landscapes.get("least-squares")
    optimum = problem.constants["optimum_fitness"]
    every = recipe.MEAN_EVERY
    kept = -(-iterations // every)
    start = jnp.zeros(problem.dimension, jnp.float32)
    # (alpha, beta) as the recipe has them
    settings = {"guided-es": (0.5, 2.0), "vanilla-es": (1.0, 1.0)}

    began = time.perf_counter()
    gaps, seconds = {}, {}
    for slug in ES_SLUGS:
        started = time.perf_counter()
        es = GuidedES(population_size=2, solution=start, subspace_dims=1, optimizer=optax.sgd(0.2),
                      std_schedule=optax.constant_schedule(0.1))
        params = es.default_params.replace(alpha=settings[slug][0], beta=settings[slug][1])

        def one_run(seed, es=es, params=params):
            key, init_key = jax.random.split(jax.random.key(seed))
            state = es.init(init_key, start, params)
            means = jnp.zeros((kept, problem.dimension), start.dtype)

            def step(carry, t):
                key, state, means = carry
                key, guide_key, ask_key, tell_key = jax.random.split(key, 4)
                # The landscape's oracle returns the fitness gradient; evosax minimizes the loss.
                guide = -problem.surrogate_gradient(state.mean, guide_key)
                population, state = es.ask(ask_key, state.replace(grad=guide), params)
                values = problem.fitness_fn(jnp.concatenate([state.mean[None], population]), None)
                at_mean, fitness = values[0], values[1:]
                slot = t // every
                means = means.at[slot].set(jnp.where(t % every == 0, state.mean, means[slot]))
                state, _ = es.tell(tell_key, population, -fitness, state, params)
                return (key, state, means), (at_mean, jnp.mean(fitness))

            (_, state, means), trace = jax.lax.scan(step, (key, state, means), jnp.arange(iterations))
            final = problem.fitness_fn(state.mean[None], None)[0]
            return state.mean, final, trace, means

        outputs = jax.jit(jax.vmap(one_run))(jnp.asarray(seeds))
        jax.block_until_ready(outputs)
        seconds[slug] = time.perf_counter() - started
        gaps[slug] = [float(optimum - f) for f in outputs[1]]
    ended = time.perf_counter()
    return {
        "seconds": ended - began,
        "per_config": seconds,
        "compile": clock.seconds.get("es", 0.0),
        "imports": imports,
        "peak_imported": imported,
        "peak": peak_rss_mib(),
        "gaps": gaps,
        "dtype": str(outputs[0].dtype),
    }


WORKERS = {"sigmascope": work_sigmascope, "sigmascope-apart": lambda *a: work_sigmascope(*a, together=False),
           "evosax": work_evosax}


def read_rates() -> dict[str, float]:
    """GB/s that numpy reads from a float32 array of A's size (8 MB) and of 256 MB, as the
    array's dot product with itself (BLAS: one pass), best of 20 and of 5."""
    import numpy as np

    rates = {}
    for label, count, repeats in (("8 MB (A's size)", 2_000_000, 20), ("256 MB", 64_000_000, 5)):
        values = np.ones(count, np.float32)
        values @ values
        best = min(_timed(lambda v=values: v @ v) for _ in range(repeats))
        rates[label] = values.nbytes / best / 1e9
    return rates


def matmul_rate() -> float:
    """GFLOP/s of numpy's float32 product of A's shape with 512 columns, best of 10: what the
    machine's BLAS reaches on a product too wide to wait on memory."""
    import numpy as np

    a, x = np.ones((2000, 1000), np.float32), np.ones((1000, 512), np.float32)
    a @ x
    return 2 * 2000 * 1000 * 512 / min(_timed(lambda: a @ x) for _ in range(10)) / 1e9


def _timed(function) -> float:
    began = time.perf_counter()
    function()
    return time.perf_counter() - began


def compare_gaps(first):
    """Print the final loss - loss* per method (first repetition); return the failures of
    "sigmascope equal or better" beyond four standard errors of a difference of medians."""
    import numpy as np

    print("\nfinal loss - loss* (f* - fitness at the final mean), first repetition")
    print(f"{'method':34s} {'sigmascope median':>18s} {'evosax median':>14s}  {'allowed excess':>14s}  "
          "per seed (sigmascope | evosax)")
    failures = []
    for slug in (*ES_SLUGS, "surrogate-descent"):
        ours = np.asarray(first["sigmascope"]["gaps"][slug])
        theirs = first["evosax"]["gaps"].get(slug)
        seeds = " ".join(f"{g:.4g}" for g in ours)
        if theirs is None:
            print(f"{slug:34s} {np.median(ours):18.4g} {'-':>14s}  {'-':>14s}  {seeds} | (no evosax counterpart)")
            continue
        theirs = np.asarray(theirs)
        spread = np.sqrt(ours.var() + theirs.var())
        allowed = 4 * 1.25 * spread / np.sqrt(len(ours))
        excess = float(np.median(ours) - np.median(theirs))
        print(f"{slug:34s} {np.median(ours):18.4g} {np.median(theirs):14.4g}  {allowed:14.3g}  "
              f"{seeds} | {' '.join(f'{g:.4g}' for g in theirs)}")
        if excess > allowed:
            failures.append(f"{slug}: sigmascope's median gap exceeds evosax's by {excess:.3g} > {allowed:.3g}")
    return failures


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=5, help="timings per part (default 5)")
    parser.add_argument("--seeds", type=int, default=5, help="seeds 0..S-1 per configuration (default 5)")
    parser.add_argument("--quick", action="store_true", help="2 seeds and 500 iterations, to try it out")
    parser.add_argument("--worker", choices=PARTS, help=argparse.SUPPRESS)
    parser.add_argument("--iterations", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)

    if args.worker:
        print(json.dumps(WORKERS[args.worker](list(range(args.seeds)), args.iterations)))
        return

    from sigmascope.recipes import maheswaranathan2019 as recipe

    seeds, iterations = (2, 500) if args.quick else (args.seeds, recipe.ITERATIONS)
    print(f"Guided-ES demo: {len(ES_SLUGS)} configurations x {seeds} seeds x {iterations} iterations, "
          f"{args.repeats} repetitions per part, each in a fresh process")
    runs = take_turns(PARTS, args.repeats,
                      lambda part: run_worker(__file__, part, "--seeds", str(seeds), "--iterations", str(iterations)))

    failures = compare_gaps({part: results[0] for part, results in runs.items()})
    print(f"dtypes: sigmascope {runs['sigmascope'][0]['dtype']}, evosax {runs['evosax'][0]['dtype']}")

    def med(part, pick):
        return statistics.median(pick(r) for r in runs[part])

    print(f"\n{'part':34s} {'median s':>9s} {'min s':>7s} {'max s':>7s} {'compile s':>10s} "
          + " ".join(f"{slug + ' s':>13s}" for slug in ES_SLUGS))
    for part in PARTS:
        times = [r["seconds"] for r in runs[part]]
        per = " ".join(f"{med(part, lambda r, s=slug: r['per_config'][s]):13.2f}" if runs[part][0]["per_config"]
                       else f"{'(together)':>13s}" for slug in ES_SLUGS)
        print(f"{part:34s} {statistics.median(times):9.2f} {min(times):7.2f} {max(times):7.2f} "
              f"{med(part, lambda r: r['compile']):10.2f} {per}")
    print(f"\n{'peak RSS, MiB (median)':34s} {'after imports':>14s} {'after the part':>15s}")
    for part in PARTS:
        print(f"{part:34s} {med(part, lambda r: r['peak_imported']):14.0f} {med(part, lambda r: r['peak']):15.0f}")
    print("process start, imports and exit (not timed above): "
          + ", ".join(f"{part} {med(part, lambda r: r['startup']):.2f} s" for part in PARTS))

    read_bytes = 3 * 8e6 * iterations  # A (m x n float32) three times an iteration, for all runs
    print(f"\nA read 3 times an iteration: {read_bytes / 1e9:.0f} GB over the whole part; over its execution time:")
    for part in PARTS:
        rate = read_bytes / med(part, lambda r: r["seconds"] - r["compile"]) / 1e9 * (1 if part == "sigmascope" else 2)
        print(f"  {part:18s} {rate:6.1f} GB/s" + ("" if part == "sigmascope" else "  (its two calls each read A)"))
    for label, rate in read_rates().items():
        print(f"  numpy, reading {label}: {rate:.1f} GB/s")
    # Each run's iteration: A times 3 vectors (mean and 2 candidates), A x and A^T r: 5 of 2 m n.
    flops = 5 * 2 * 2000 * 1000 * iterations * seeds * len(ES_SLUGS)
    print("the same parts' arithmetic, 5 products of 2 m n flops per run and iteration:")
    for part in PARTS:
        print(f"  {part:18s} {flops / med(part, lambda r: r['seconds'] - r['compile']) / 1e9:6.0f} GFLOP/s")
    print(f"  numpy's matrix product (2000 x 1000) (1000 x 512), float32: {matmul_rate():.0f} GFLOP/s")

    ratio = med("evosax", lambda r: r["seconds"]) / med("sigmascope", lambda r: r["seconds"])
    apart = med("evosax", lambda r: r["seconds"]) / med("sigmascope-apart", lambda r: r["seconds"])
    warm = (med("evosax", lambda r: r["seconds"] - r["compile"])
            / med("sigmascope", lambda r: r["seconds"] - r["compile"]))
    each = [e["seconds"] / s["seconds"] for e, s in zip(runs["evosax"], runs["sigmascope"])]
    print("\nratio of medians, evosax / sigmascope (how many times faster sigmascope is), compilation included:")
    print(f"  {ratio:.2f}x  (target >= {TARGET:g}x: {'met' if ratio >= TARGET else 'NOT met'})")
    print(f"  one call per method (sigmascope-apart): {apart:.2f}x")
    print(f"  without compilation: {warm:.2f}x")
    print("  per repetition: " + ", ".join(f"{v:.2f}x" for v in each)
          + f"  (min {min(each):.2f}x, max {max(each):.2f}x)")
    if failures:
        print("\nfinal loss - loss*: sigmascope is worse than evosax:\n  " + "\n  ".join(failures))
        sys.exit(1)
    print("\nfinal loss - loss*: sigmascope's medians equal to or better than evosax's (within the seeds' spread)")


if __name__ == "__main__":
    main()
