"""Benchmark: sigmascope's CMA-ES (``optimizers.CMAES``, pycma behind our ask/tell) per
iteration at n = 4801, against raw pycma driven the way a pycma user drives it.

    .venv/bin/python benchmarks/cma_es_overhead.py [--repeats N] [--quick]
        [--variants separable,full] [--separable-iterations T] [--full-iterations T] [--parts ...]

Target (from the issue): CMA-ES overhead per iteration at n = 4801 against raw pycma within 10 %.

The problem: a 4801-dimensional sphere, fitness -sum((theta - 0.5)^2) (maximized; pycma is
told the cost sum((theta - 0.5)^2)), start at theta = 0, initial sigma 0.1, population
pycma's default 4 + floor(3 ln 4801) = 29, float64 everywhere (JAX's x64 mode on, as the CLI
does). Two variants: separable CMA-ES (pycma's ``CMA_diagonal=True``, the variant meant for
large n; 400 iterations) and full covariance (``CMA_diagonal=False``; 34 iterations, since each
iteration updates a 4801 x 4801 covariance: enough for exactly one of pycma's
eigendecompositions in every part's timed window, see below).

What is timed (wall clock, ``time.perf_counter``), per part:

- ``ours run``: ``optimizers.run(CMAES(sigma=0.1, diagonal=...), sphere, T, seed=0)``, the
  whole call as a user makes it: ``CMAES.init`` (which builds pycma's object), the T ask/tell
  iterations with the runner's work (each iteration evaluates the mean in one batch with the
  candidates in one compiled call per iteration, keeps the per-iteration traces), the runner's
  extra step at t = T (one more ask and evaluation, no tell, for the final fitness and the final
  expected fitness) and building the run record. All of its JAX compilation (the runner's keys,
  the compiled evaluation step) is included (persistent compilation cache off)
  and reported on its own. ``ours run, numpy fitness`` (separable only) is the same call on the
  same sphere written in numpy (``pure_jax=False``), which the runner calls as it is.
- ``ours ask/tell``: a bare loop over our wrapper, ``state = CMAES(...).init(zeros, key)``, then
  T times ``X, state = ask(state); state, _ = tell(state, X, [f(x) for x in X])`` with the same
  numpy fitness as the raw pycma loop and the runner's optimizer key, so the wrapper's own cost
  is seen without the runner's.
- ``pycma``: raw pycma, ``es = cma.CMAEvolutionStrategy(zeros, 0.1, options)`` then T times
  ``X = es.ask(); es.tell(X, [f(x) for x in X])``, with exactly the options our wrapper passes:
  popsize 29, ``CMA_diagonal``, logging off, and pycma's ``randn`` option set to a numpy
  ``Generator`` seeded with the runner's optimizer key (our wrapper's generator; ``seed`` NaN).
  It samples the same numbers as ours, so its final mean must equal ours bit for bit, and it
  is the baseline of the ratios.
- ``pycma + runner work`` (separable only): the same loop plus the work the runner does for its
  record, done the plain numpy way: each iteration also evaluates the mean and keeps the mean, sigma, the fitness
  at the mean and the population's mean fitness; after the loop one more ``ask`` around the
  final mean, evaluated (for the final expected fitness) but not told.
- ``pycma seed 1`` (separable only): raw pycma as its documentation shows it, options
  ``{'popsize': 29, 'CMA_diagonal': ..., 'seed': 1, 'verbose': -9, 'verb_log': 0,
  'verb_disp': 0}``, so pycma draws from numpy's legacy global ``np.random.randn``. Different
  random numbers, so its result is only compared loosely. The last two are left out of the
  full-covariance variant, where one iteration costs ~0.3 s of O(n^2) work and the runner's
  per-iteration bookkeeping and the random generator are immaterial.

"ms per iteration" is each part's whole timed call divided by T (construction and, for ours,
the extra step, the record and every JAX compilation included: what a user waits for, in a
fresh process); "loop ms/it" is the time from after construction to the end of the T-th tell,
divided by T (for ``ours run``: the run record's own last ``wall_time``); "step" is the median
iteration (from the per-iteration clock: the record's ``wall_time`` for ``ours run``), the
steady per-iteration cost, which neither the one-off compilations nor a noisy neighbour's
bursts move much. Each ratio is printed on all three measures; the verdict is given for the
whole call and for the median step. The raw parts do not import JAX; ours must (the
optimizers package does).

Every part runs ``--repeats`` times, each time in a fresh subprocess, in an order rotated
between repetitions (the machine is shared and noisy); the tables give medians and each
repetition's ratios. Starting the interpreter and importing the libraries is not timed.
pycma's eigendecompositions of the covariance (full variant; ``GaussFullSampler._decompose_C``,
wrapped to count and time them) are counted in every part and reported with pycma's count of
tells when they happened. pycma does them lazily in ``ask``, once at least
1 / (c1 + cmu) / n / 10 tells (31.07 at n = 4801) have passed since the last one: the first at
the 33rd ask (after 32 tells), then after 64 tells. One takes about 10 s here (50 s when the
machine is busy). T = 33 to 63 puts exactly one in every part's window. Beware T = 32 (and 64):
the runner's extra step at t = T asks once more, after 32 tells, so ours then does an
eigendecomposition that raw pycma's 32 iterations never do; ``--full-iterations 32`` shows it.

Peak memory is the peak resident set size (``ru_maxrss``) of each part's process, with the
same peak right after the imports beside it.

Agreement (the script exits 1 if it fails): within each variant, the final means of ``ours
run`` (both), ``ours ask/tell``, ``pycma`` and ``pycma + runner work`` must be bitwise equal, in
every repetition. ``pycma seed 1``'s final cost is printed beside ours as a sanity check only.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

from harness import take_turns

STARTED = time.perf_counter()  # in a worker: before any library is imported
ROOT = Path(__file__).resolve().parent.parent
N = 4801
SIGMA = 0.1
OPTIMUM = 0.5
SEED = 0
TARGET = 1.10  # ours / pycma per iteration must not exceed this
VARIANTS = {  # name: (CMA_diagonal, default iterations, quick iterations, parts)
    "separable": (True, 400, 100, ("ours run", "ours run, numpy fitness", "ours ask/tell", "pycma",
                                   "pycma + runner work", "pycma seed 1")),
    "full": (False, 34, 5, ("ours run", "ours ask/tell", "pycma")),
}
TWINS = ("ours run", "ours run, numpy fitness", "ours ask/tell", "pycma", "pycma + runner work")  # bit for bit


def peak_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB on Linux


def cost(x):
    """What pycma minimizes; our fitness is its negative (negation is exact)."""
    import numpy as np

    return float(np.sum((x - OPTIMUM) ** 2))


def count_eigendecompositions():
    """Wrap pycma's covariance eigendecomposition to count and time it (outermost calls only:
    it calls itself again after a failed decomposition)."""
    from cma import sampler

    tally = {"count": 0, "seconds": 0.0, "at_tell": [], "depth": 0}
    original = sampler.GaussFullSampler._decompose_C

    def decompose(self):
        tally["depth"] += 1
        began = time.perf_counter()
        try:
            return original(self)
        finally:
            tally["depth"] -= 1
            if tally["depth"] == 0:
                tally["count"] += 1
                tally["seconds"] += time.perf_counter() - began
                tally["at_tell"].append(int(self.count_tell))

    sampler.GaussFullSampler._decompose_C = decompose
    return tally


def start_jax():
    """JAX with x64 (as the CLI) and no on-disk cache of compiled programs."""
    import jax

    jax.config.update("jax_enable_x64", True)
    jax.config.update("jax_enable_compilation_cache", False)
    jax.devices()  # start the CPU backend now, outside the timings
    return jax


def optimizer_key(jax):
    """The key ``optimizers.run(..., seed=SEED)`` gives the optimizer: split(key(seed), 3)[0]."""
    return jax.random.split(jax.random.key(SEED), 3)[0]


def result(began, stamps, ended, final_mean, sigma, tally, imported, imports, **more):
    """``stamps``: the clock when the loop began and after each tell."""
    steps = [b - a for a, b in itertools.pairwise(stamps)]
    return {
        "seconds": ended - began,
        "loop": stamps[-1] - stamps[0],
        "step": statistics.median(steps),  # the median iteration: robust to the first one's compiles and to noise
        "first_step": steps[0],
        "eigen": {k: tally[k] for k in ("count", "seconds", "at_tell")},
        "imports": imports,
        "peak_imported": imported,
        "peak": peak_rss_mib(),
        "final_mean": [float(v) for v in final_mean],
        "final_sigma": float(sigma),
        **more,
    }


# -- the parts (each runs in its own process) -------------------------------------------------


def work_ours_run(diagonal, iterations, words, numpy_fitness=False):
    jax = start_jax()
    import jax.numpy as jnp
    import numpy as np

    from sigmascope import optimizers
    from sigmascope.landscapes.base import Landscape

    tally = count_eigendecompositions()
    imported, imports = peak_rss_mib(), time.perf_counter() - STARTED
    compiled = {"seconds": 0.0}
    events = (
        "/jax/core/compile/jaxpr_trace_duration",
        "/jax/core/compile/jaxpr_to_mlir_module_duration",
        "/jax/core/compile/backend_compile_duration",
    )

    def listen(event, duration, **_):
        if event in events:
            compiled["seconds"] += duration

    jax.monitoring.register_event_duration_secs_listener(listen)
    if numpy_fitness:  # not pure JAX: the runner calls it as it is, on the batch
        sphere = Landscape(
            name="sphere-4801", description="-|theta - 0.5|^2", dimension=N, start=(0.0,) * N, pure_jax=False,
            fitness_fn=lambda thetas, key: -np.sum((np.asarray(thetas) - OPTIMUM) ** 2, axis=-1),
        )
    else:
        sphere = Landscape(
            name="sphere-4801", description="-|theta - 0.5|^2", dimension=N, start=(0.0,) * N,
            fitness_fn=lambda thetas, key: -jnp.sum((thetas - OPTIMUM) ** 2, axis=-1),
        )
    began = time.perf_counter()
    record = optimizers.run(optimizers.CMAES(sigma=SIGMA, diagonal=diagonal), sphere, iterations, seed=SEED)
    ended = time.perf_counter()
    stamps = [0.0, *map(float, record.wall_time)]  # the runner's clock: after init, then after each tell
    return result(began, stamps, ended, record.final_mean, record.sigma[-1], tally, imported, imports,
                  compile=compiled["seconds"], dtype=str(record.final_mean.dtype),
                  source=str(Path(optimizers.__file__).resolve().parent.parent))


def work_ours_run_numpy(diagonal, iterations, words):
    return work_ours_run(diagonal, iterations, words, numpy_fitness=True)


def work_ours_asktell(diagonal, iterations, words):
    jax = start_jax()
    import numpy as np

    from sigmascope import optimizers

    tally = count_eigendecompositions()
    imported, imports = peak_rss_mib(), time.perf_counter() - STARTED
    key = optimizer_key(jax)
    opt = optimizers.CMAES(sigma=SIGMA, diagonal=diagonal)

    began = time.perf_counter()
    state = opt.init(np.zeros(N), key)
    stamps = [time.perf_counter()]
    for _ in range(iterations):
        candidates, state = opt.ask(state)
        state, _ = opt.tell(state, candidates, [-cost(x) for x in candidates])
        stamps.append(time.perf_counter())
    ended = time.perf_counter()
    return result(began, stamps, ended, state.mean, opt.sigma_of(state), tally, imported, imports)


def raw_strategy(diagonal, words, twin):
    import cma
    import numpy as np

    if twin:  # exactly the options CMAES.init passes
        generator = np.random.default_rng(words)
        options = {"seed": np.nan, "randn": lambda count, dimension: generator.standard_normal((count, dimension))}
    else:  # as pycma's documentation shows it
        options = {"seed": 1}
    options.update({"popsize": 29, "CMA_diagonal": diagonal, "verbose": -9, "verb_log": 0, "verb_disp": 0})
    return cma.CMAEvolutionStrategy(np.zeros(N), SIGMA, options)


def work_pycma(diagonal, iterations, words, twin=True):
    import cma  # noqa: F401
    import numpy as np  # noqa: F401

    tally = count_eigendecompositions()
    imported, imports = peak_rss_mib(), time.perf_counter() - STARTED
    began = time.perf_counter()
    es = raw_strategy(diagonal, words, twin)
    stamps = [time.perf_counter()]
    for _ in range(iterations):
        X = es.ask()
        es.tell(X, [cost(x) for x in X])
        stamps.append(time.perf_counter())
    ended = time.perf_counter()
    return result(began, stamps, ended, es.mean, es.sigma, tally, imported, imports)


def work_pycma_seed1(diagonal, iterations, words):
    return work_pycma(diagonal, iterations, words, twin=False)


def work_pycma_runner_work(diagonal, iterations, words):
    import cma  # noqa: F401
    import numpy as np

    tally = count_eigendecompositions()
    imported, imports = peak_rss_mib(), time.perf_counter() - STARTED
    trace = {"mean": [], "sigma": [], "fitness": [], "expected_fitness": [], "wall_time": []}
    began = time.perf_counter()
    es = raw_strategy(diagonal, words, twin=True)
    stamps = [time.perf_counter()]
    for _ in range(iterations):
        X = es.ask()
        trace["mean"].append(es.mean.copy())
        trace["sigma"].append(es.sigma)
        trace["fitness"].append(-cost(es.mean))
        costs = [cost(x) for x in X]
        es.tell(X, costs)
        trace["expected_fitness"].append(-float(np.mean(costs)))
        stamps.append(time.perf_counter())
        trace["wall_time"].append(stamps[-1] - stamps[0])
    final_mean = es.mean.copy()
    final_fitness = -cost(final_mean)
    final_expected = -float(np.mean([cost(x) for x in es.ask()]))  # a population around the final mean
    arrays = {k: np.asarray(v) for k, v in trace.items()}
    ended = time.perf_counter()
    assert arrays["mean"].shape == (iterations, N) and np.isfinite(final_fitness + final_expected)
    return result(began, stamps, ended, final_mean, es.sigma, tally, imported, imports)


WORKERS = {
    "ours run": work_ours_run,
    "ours run, numpy fitness": work_ours_run_numpy,
    "ours ask/tell": work_ours_asktell,
    "pycma": work_pycma,
    "pycma + runner work": work_pycma_runner_work,
    "pycma seed 1": work_pycma_seed1,
}
SHORT = {"run": "ours run", "run-numpy": "ours run, numpy fitness", "asktell": "ours ask/tell", "pycma": "pycma",
         "pycma-runner": "pycma + runner work", "pycma-seed1": "pycma seed 1"}  # for --parts


# -- the driver -------------------------------------------------------------------------------


def run_worker(part, diagonal, iterations, words):
    command = [sys.executable, __file__, "--worker", part, "--diagonal", str(int(diagonal)),
               "--iterations", str(iterations), "--words", ",".join(map(str, words))]
    began = time.perf_counter()
    done = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, check=False)
    if done.returncode:
        sys.exit(f"the {part!r} worker failed:\n{done.stderr}")
    out = json.loads(done.stdout.splitlines()[-1])
    out["startup"] = time.perf_counter() - began - out["seconds"]  # interpreter, imports, exit
    return out


def seed_words():
    """Our wrapper's generator seed for the runner's optimizer key, as integers (so the raw
    pycma workers need no JAX)."""
    import jax
    import numpy as np

    return [int(w) for w in np.asarray(jax.random.key_data(optimizer_key(jax))).reshape(-1)]


def check_agreement(name, runs, parts):
    import numpy as np

    failures = []
    twins = [p for p in parts if p in TWINS]
    reference = np.asarray(runs[twins[0]][0]["final_mean"]) if twins else None
    for part in parts:
        for i, r in enumerate(runs[part]):
            mean = np.asarray(r["final_mean"])
            if part in TWINS and not np.array_equal(mean, reference):
                failures.append(f"{name}: {part} repetition {i + 1}: final mean differs from {twins[0]}'s "
                                f"(max |diff| {np.max(np.abs(mean - reference)):.3g})")
    cells = []
    for part in parts:
        r = runs[part][0]
        sigma = "" if part.startswith("ours run") else f", final sigma {r['final_sigma']:.6g}"
        cells.append(f"{part}: cost {cost(np.asarray(r['final_mean'])):.6g}{sigma}")
    print(f"  final mean, first repetition (cost = |mean - 0.5|^2, from {N * OPTIMUM**2:g} at the start):")
    for cell in cells:
        print(f"    {cell}")
    if not failures and len(twins) > 1:
        print(f"  bitwise equal final means across {', '.join(twins)} (every repetition)")
    return failures


def report(name, runs, parts, iterations):
    def med(part, pick):
        return statistics.median(pick(r) for r in runs[part])

    def per_it(r):
        return 1e3 * r["seconds"] / iterations

    def loop_it(r):
        return 1e3 * r["loop"] / iterations

    def step(r):
        return 1e3 * r["step"]

    print(f"\n  {'part':23s} {'ms/it':>8s} {'min':>8s} {'max':>8s} {'loop ms/it':>10s} {'step ms':>8s} "
          f"{'1st ms':>7s} {'outside s':>9s} {'eigh':>4s} {'eigh s':>6s} {'RSS MiB':>13s}")
    for part in parts:
        times = [per_it(r) for r in runs[part]]
        eig = runs[part][0]["eigen"]
        print(f"  {part:23s} {statistics.median(times):8.2f} {min(times):8.2f} {max(times):8.2f} "
              f"{med(part, loop_it):10.2f} {med(part, step):8.2f} {med(part, lambda r: 1e3 * r['first_step']):7.1f} "
              f"{med(part, lambda r: r['seconds'] - r['loop']):9.3f} "
              f"{eig['count']:4d} {med(part, lambda r: r['eigen']['seconds']):6.1f} "
              f"{med(part, lambda r: r['peak_imported']):6.0f}/{med(part, lambda r: r['peak']):<6.0f}")
    print("  (ms/it = the whole timed call / T, min and max over repetitions; loop = from after construction\n"
          "   to the T-th tell, / T; step = the median iteration; 1st = the first iteration; outside = the\n"
          "   call minus the loop: construction, and for ours run the extra step at t = T and the record;\n"
          "   eigh = pycma's eigendecompositions in the timed call, count and seconds; RSS = peak after the\n"
          "   imports / after the part; every column is a median over repetitions)")
    if any(runs[p][0]["eigen"]["count"] for p in parts):
        print("  eigendecompositions happened when pycma's count of tells was: "
              + "; ".join(f"{p} {runs[p][0]['eigen']['at_tell']}" for p in parts))
    else:
        print("  no eigendecomposition in the timed window" + (" (separable: pycma keeps only a diagonal)"
                                                                 if name == "separable" else ""))
    for p in parts:
        if "compile" in runs[p][0]:
            print(f"  {p}: JAX compile {med(p, lambda r: r['compile']):.3f} s (median), "
                  f"parameters {runs[p][0]['dtype']}, sigmascope from {runs[p][0]['source']}")
    print("  process start, imports and exit (not timed): "
          + ", ".join(f"{p} {med(p, lambda r: r['startup']):.2f} s" for p in parts))

    pairs = [("ours run", "pycma"), ("ours run, numpy fitness", "pycma"), ("ours ask/tell", "pycma"),
             ("ours run", "pycma + runner work"), ("pycma + runner work", "pycma"),
             ("ours run", "pycma seed 1"), ("pycma seed 1", "pycma")]
    pairs = [(a, b) for a, b in pairs if a in parts and b in parts]
    print("\n  ratios of medians, ms per iteration (whole call / T):  [loop only] [median step]")
    headline = None
    for a, b in pairs:
        ratio = med(a, per_it) / med(b, per_it)
        loop_ratio = med(a, loop_it) / med(b, loop_it)
        step_ratio = med(a, step) / med(b, step)
        each = [per_it(x) / per_it(y) for x, y in zip(runs[a], runs[b])]
        verdict = ""
        if (a, b) == ("ours run", "pycma"):
            headline = (ratio, step_ratio)
            verdict = (f"  target <= {TARGET:.2f}: whole call {'met' if ratio <= TARGET else 'NOT met'}, "
                       f"median step {'met' if step_ratio <= TARGET else 'NOT met'}")
        print(f"  {a + ' / ' + b:38s} {ratio:6.3f}x  [{loop_ratio:6.3f}x] [{step_ratio:6.3f}x]{verdict}")
        print("    per repetition: " + ", ".join(f"{v:.3f}" for v in each)
              + f"  (min {min(each):.3f}, max {max(each):.3f})")
    return headline


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, help="timings per part (default 3; 1 with --quick)")
    parser.add_argument("--quick", action="store_true",
                        help="100 separable and 5 full iterations (no eigendecomposition), to try it out")
    parser.add_argument("--variants", default="separable,full", help="comma-separated: separable, full")
    parser.add_argument("--separable-iterations", type=int, help="T for the separable variant (default 400)")
    parser.add_argument("--full-iterations", type=int,
                        help="T for full covariance (default 34: one eigendecomposition in the window; 32 shows "
                        "the runner's extra step doing one that pycma does not)")
    parser.add_argument("--parts", help="comma-separated subset of the parts (default: all of each variant): "
                        + ", ".join(f"{k} ({v})" for k, v in SHORT.items()))
    parser.add_argument("--worker", choices=list(WORKERS), help=argparse.SUPPRESS)
    parser.add_argument("--diagonal", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--iterations", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--words", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)

    if args.worker:
        words = [int(w) for w in args.words.split(",")]
        print(json.dumps(WORKERS[args.worker](bool(args.diagonal), args.iterations, words)))
        return

    repeats = args.repeats or (1 if args.quick else 3)
    variants = [v.strip() for v in args.variants.split(",") if v.strip()]
    for v in variants:
        if v not in VARIANTS:
            parser.error(f"unknown variant {v!r}; valid: {', '.join(VARIANTS)}")
    chosen = {"separable": args.separable_iterations, "full": args.full_iterations}
    words = seed_words()
    import cma
    import numpy as np

    print(f"CMA-ES at n = {N}, popsize 29, sigma0 {SIGMA}, start 0, cost |theta - {OPTIMUM}|^2; "
          f"{repeats} repetition(s) per part, each in a fresh process")
    print(f"versions: Python {sys.version.split()[0]}, numpy {np.__version__}, cma {cma.__version__}; "
          f"{os.cpu_count()} CPUs; load average before: {', '.join(f'{v:.2f}' for v in os.getloadavg())}")
    failures, headlines = [], {}
    for name in variants:
        diagonal, default, quick, parts = VARIANTS[name]
        if args.parts:
            wanted = [p.strip() for p in args.parts.split(",")]
            for p in wanted:
                if p not in SHORT:
                    parser.error(f"unknown part {p!r}; valid: {', '.join(SHORT)}")
            parts = tuple(p for p in parts if p in {SHORT[w] for w in wanted})
        iterations = chosen[name] or (quick if args.quick else default)
        print(f"\n{name} (CMA_diagonal={diagonal}), {iterations} iterations", flush=True)

        def one(part, diagonal=diagonal, iterations=iterations):
            return run_worker(part, diagonal, iterations, words)

        runs = take_turns(parts, repeats, one)
        failures += check_agreement(name, runs, parts)
        headlines[name] = report(name, runs, parts, iterations)
    print(f"\nload average after: {', '.join(f'{v:.2f}' for v in os.getloadavg())}")
    for name, ratios in headlines.items():
        if ratios is not None:
            print(f"ours run / pycma, {name}: whole call per iteration {ratios[0]:.3f}x "
                  f"({'within' if ratios[0] <= TARGET else 'NOT within'} 10 %), median step {ratios[1]:.3f}x "
                  f"({'within' if ratios[1] <= TARGET else 'NOT within'} 10 %)")
    if failures:
        print("\nthe implementations disagree:\n  " + "\n  ".join(failures))
        sys.exit(1)


if __name__ == "__main__":
    main()
