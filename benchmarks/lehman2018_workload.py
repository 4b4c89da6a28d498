"""Benchmark: the whole ``sigmascope reproduce lehman2018`` workload, end to end, against
(a) a plain numpy loop of the same algorithms and (b) evosax's Open_ES run once per
configuration.

    .venv/bin/python benchmarks/lehman2018_workload.py [--repeats N] [--quick]

What is timed (wall clock, ``time.perf_counter``):

- sigmascope: ``lehman2018.run_all(seeds)`` exactly as the CLI calls it: all 18 configurations
  (11 ES, 7 finite differences), every seed, the recipe's iterations, as the recipe's two fused
  calls (ES in float32 with perturbations from sigmascope's shared noise table; FD in float64),
  run records built. Compilation is included: each timing runs in a fresh process (so nothing
  compiled can be reused) with JAX's persistent compilation cache switched off, and the JAX
  compile events of each phase are summed so the report can say how much of each phase is
  compilation (trace + lowering + XLA compile) and how much is the rest. The ES and FD phases
  are split by ``run_all``'s progress messages. ``lehman2018.write`` (the records on disk and
  the PNG pictures, as the CLI does) is timed separately after it.
  With ``--warm-cache`` sigmascope and evosax each get a persistent compile cache instead,
  filled by one untimed run of the same part: what the CLI's users get from their second run
  on (the CLI keeps a cache by default; evosax's users have one only if they configure JAX for
  it, so this is the generous comparison for evosax).
- numpy: the same 180 runs with the recipe's maths (population 100 in antithetic pairs, raw
  fitness, Adam with optax's defaults at the recipe's learning rate; central differences with
  plain or heavy-ball steps), fitness from ``landscapes.synthetic.FORMULAS`` with ``xp=numpy``,
  one plain Python loop over runs and iterations. It does the runner's work too: each
  iteration evaluates the mean in the same batch as the candidates and keeps the per-iteration
  trace (mean, fitness at the mean, the population's mean fitness), ES runs keep every 50th
  population, and one last step evaluates the final mean with a population around it (as the
  runner's extra step at t = T, for the final and final expected fitness). Differences from
  sigmascope, on purpose: everything is float64 (numpy's default; float32 would not make this
  overhead-bound loop faster), and the ES noise comes from each run's own
  ``np.random.default_rng(seed)``, not from sigmascope's noise table. It does not implement
  the non-finite-fitness policy (these landscapes are finite everywhere).
- evosax: ``Open_ES`` as its users run it: JAX's defaults (x64 off, so float32, like
  sigmascope's ES phase), noise drawn by evosax's own ``ask`` with ``jax.random``, raw fitness
  (``identity_fitness_shaping_fn``), antithetic, optax.adam at the recipe's learning rate
  (evosax minimizes, so it is told -fitness), one compiled call per ES configuration:
  ``jit(vmap over seeds (lax.scan over iterations))``. The loop around it does the same work as
  sigmascope's runner (mean evaluated with the candidates, the same trace, every 50th
  population kept in a carried buffer, a last ``ask`` around the final mean evaluated with
  it). evosax has no finite differences, so it is compared with sigmascope's ES phase only.

Every part runs ``--repeats`` times, each time in a fresh subprocess, in an order rotated
between repetitions (the machine is shared and noisy); the tables give medians. The time to
start the interpreter, import the libraries and start JAX's CPU backend is not part of any
timing; it is reported on its own.

Peak memory is the peak resident set size (``ru_maxrss``) of each part's process, which
includes the interpreter and the imported libraries; the same peak measured right after the
imports is shown beside it, so the difference is what the part itself added.

Before the timings are believed, the implementations' results are compared per configuration.
The three draw different random numbers, so ES runs are compared statistically: the median
final mean over seeds must agree with sigmascope's within a tolerance set by the
seed-to-seed spread of both sides. Finite differences are deterministic and must agree with
the numpy loop to 1e-9.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

from harness import CompileClock, peak_rss_mib, start_jax, take_turns
from harness import run_worker as run_part

STARTED = time.perf_counter()  # in a worker: before any library is imported
PARTS = ("sigmascope", "numpy", "evosax")
FD_TOLERANCE = 1e-9
TARGETS = {"numpy": 3.0, "evosax": 10.0}  # sigmascope must be at least this many times faster


# -- the three workers (each runs in its own process) ------------------------------------------


def work_sigmascope(seeds, iterations, cache=None):
    jax = start_jax(x64=True, cache=cache)  # as the CLI does; the recipe picks float32 for its ES runs
    from sigmascope.recipes import lehman2018

    imported, imports = peak_rss_mib(), time.perf_counter() - STARTED
    clock = CompileClock(jax)
    marks = {}

    def progress(message, *_):
        # run_all announces each phase ("110 ES runs ...", "70 finite-difference runs ...") as
        # it starts; its other progress calls (work done so far) change nothing here.
        for phase, words in (("es", " ES runs"), ("fd", " finite-difference runs")):
            if words in message:
                clock.phase = phase
                marks[phase] = time.perf_counter()

    clock.phase = "es"  # the ES phase counts from the start of run_all
    began = time.perf_counter()
    results = lehman2018.run_all(seeds=seeds, iterations=iterations, progress=progress)
    ended = time.perf_counter()
    computed = peak_rss_mib()
    clock.phase = "write"
    with tempfile.TemporaryDirectory() as out:
        lehman2018.write(results, Path(out))
        written = time.perf_counter()
    finals, fused, dtypes = {}, {}, {}
    for config, record in results:
        finals.setdefault(key_of(config), []).append(record.final_mean.tolist())
        # run_fused times its compiled call (compilation included) and records it.
        fused[config.method] = record.run["fused_seconds"]
        dtypes[config.method] = str(record.final_mean.dtype)
    return {
        "seconds": ended - began,
        "phases": {"es": marks["fd"] - began, "fd": ended - marks["fd"], "write": written - ended},
        "extra_phases": ["write"],  # timed after ``seconds``, so not part of the start-up
        "compile": clock.seconds,
        "fused": fused,
        "dtypes": dtypes,
        "imports": imports,
        "peak_imported": imported,
        "peak": computed,
        "peak_written": peak_rss_mib(),
        "finals": finals,
    }


def work_numpy(seeds, iterations, cache=None):  # noqa: ARG001 (nothing compiles)
    import numpy as np

    from sigmascope.landscapes import synthetic
    from sigmascope.recipes import lehman2018

    imported, imports = peak_rss_mib(), time.perf_counter() - STARTED
    P = lehman2018.POPULATION
    every = lehman2018.POPULATION_EVERY
    eps = lehman2018.FD_EPSILON
    b1, b2, adam_eps = 0.9, 0.999, 1e-8  # optax.adam's defaults, as sigmascope's "adam" rule
    # Rows evaluated per iteration, the mean first as in sigmascope's runner. FD: the mean, then
    # mean + eps e_i, then mean - eps e_i (central differences).
    fd_offsets = eps * np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
    zero_row = np.zeros((1, 2))

    began = time.perf_counter()
    finals = {}
    for config in lehman2018.configurations():
        formula = synthetic.FORMULAS[config.landscape]
        lr = config.learning_rate
        es = config.method == "es"
        for seed in seeds:
            rng = np.random.default_rng(seed)
            theta = np.array(synthetic.START, dtype=np.float64)
            # What a run record keeps, so the loop does the runner's work.
            means = np.empty((iterations, 2))
            at_mean = np.empty(iterations)
            expected = np.empty(iterations)
            kept = -(-iterations // every) if es else 0
            population = np.empty((kept, P, 2))
            population_fitness = np.empty((kept, P))
            m = np.zeros(2)  # Adam's moments, or the heavy-ball velocity for FD
            v = np.zeros(2)
            for t in range(iterations):
                means[t] = theta
                if es:
                    half = rng.standard_normal((P // 2, 2))
                    noise = np.concatenate([zero_row, half, -half])  # antithetic pairs
                    values = formula(theta + config.sigma * noise, xp=np)
                    fitness = values[1:]
                    g = fitness @ noise[1:] / (P * config.sigma)  # raw-fitness OpenAI-ES
                    m = b1 * m + (1 - b1) * g
                    v = b2 * v + (1 - b2) * g**2
                    m_hat = m / (1 - b1 ** (t + 1))
                    v_hat = v / (1 - b2 ** (t + 1))
                    if t % every == 0:
                        population[t // every] = theta + config.sigma * noise[1:]
                        population_fitness[t // every] = fitness
                    theta = theta + lr * m_hat / (np.sqrt(v_hat) + adam_eps)
                else:
                    values = formula(theta + fd_offsets, xp=np)
                    fitness = values[1:]
                    g = (fitness[:2] - fitness[2:]) / (2 * eps)
                    m = g + config.momentum * m  # heavy ball: v <- mu v + g; theta += lr v
                    theta = theta + lr * m
                at_mean[t] = values[0]
                expected[t] = fitness.mean()
            # The runner's extra step at t = T: the final mean and a population around it.
            if es:
                half = rng.standard_normal((P // 2, 2))
                last = theta + config.sigma * np.concatenate([zero_row, half, -half])
            else:
                last = theta + fd_offsets
            values = formula(last, xp=np)
            _final_fitness, _final_expected = values[0], values[1:].mean()
            finals.setdefault(key_of(config), []).append(theta.tolist())
    ended = time.perf_counter()
    return {
        "seconds": ended - began,
        "imports": imports,
        "peak_imported": imported,
        "peak": peak_rss_mib(),
        "finals": finals,
    }


def work_evosax(seeds, iterations, cache=None):
    jax = start_jax(x64=False, cache=cache)  # JAX's default: evosax in float32, as its users run it
    import jax.numpy as jnp
    import optax
    from evosax.algorithms import Open_ES
    from evosax.core.fitness_shaping import identity_fitness_shaping_fn

    from sigmascope import landscapes
    from sigmascope.recipes import lehman2018

    imported, imports = peak_rss_mib(), time.perf_counter() - STARTED
    clock = CompileClock(jax)
    clock.phase = "es"
    es_configs = [c for c in lehman2018.configurations() if c.method == "es"]
    P, every = lehman2018.POPULATION, lehman2018.POPULATION_EVERY
    kept = -(-iterations // every)

    began = time.perf_counter()
    finals, dtype = {}, None
    for config in es_configs:
        landscape = landscapes.get(config.landscape)
        fitness_fn = landscape.fitness_fn
        start = jnp.asarray(landscape.start)
        es = Open_ES(
            population_size=P,
            solution=start,
            use_antithetic_sampling=True,
            optimizer=optax.adam(config.learning_rate),
            std_schedule=optax.constant_schedule(config.sigma),
            fitness_shaping_fn=identity_fitness_shaping_fn,
        )
        params = es.default_params

        def one_run(seed, es=es, params=params, fitness_fn=fitness_fn, start=start):
            key, init_key = jax.random.split(jax.random.key(seed))
            state = es.init(init_key, start, params)
            buffer = (jnp.zeros((kept, P, 2), start.dtype), jnp.zeros((kept, P), start.dtype))

            def step(carry, t):
                key, state, buffer = carry
                key, ask_key, tell_key = jax.random.split(key, 3)
                population, state = es.ask(ask_key, state, params)
                # The mean in the same batch as the candidates, as sigmascope's runner does.
                values = fitness_fn(jnp.concatenate([state.mean[None], population]), None)
                at_mean, fitness = values[0], values[1:]
                trace = (state.mean, at_mean, jnp.mean(fitness))
                slot, keep = t // every, t % every == 0
                buffer = tuple(
                    b.at[slot].set(jnp.where(keep, new, b[slot]))
                    for b, new in zip(buffer, (population, fitness))
                )
                state, _ = es.tell(tell_key, population, -fitness, state, params)  # minimizes
                return (key, state, buffer), trace

            (_, state, buffer), trace = jax.lax.scan(
                step, (key, state, buffer), jnp.arange(iterations)
            )
            # The runner's extra step at t = T: the final mean and a population around it.
            population, _ = es.ask(key, state, params)
            values = fitness_fn(jnp.concatenate([state.mean[None], population]), None)
            final_fitness, final_expected = values[0], jnp.mean(values[1:])
            return state.mean, final_fitness, final_expected, trace, buffer

        outputs = jax.jit(jax.vmap(one_run))(jnp.asarray(seeds))
        jax.block_until_ready(outputs)
        finals[key_of(config)] = outputs[0].tolist()
        dtype = str(outputs[0].dtype)
    ended = time.perf_counter()
    return {
        "seconds": ended - began,
        "compile": clock.seconds,
        "dtypes": {"es": dtype},
        "imports": imports,
        "peak_imported": imported,
        "peak": peak_rss_mib(),
        "finals": finals,
    }


WORKERS = {"sigmascope": work_sigmascope, "numpy": work_numpy, "evosax": work_evosax}


def key_of(config) -> str:
    return f"{config.figure} {config.slug}"


# -- the driver -------------------------------------------------------------------------------


def run_worker(part, seeds, iterations, caches=None):
    cache = ["--cache", caches[part]] if caches and part in caches else []
    return run_part(__file__, part, "--seeds", str(seeds), "--iterations", str(iterations), *cache)


def check_agreement(runs):
    """Print each configuration's median final mean per implementation; return the failures.

    ES: the implementations draw different random numbers, so their median final means over
    seeds are compared within four standard errors of a difference of two medians (a median's
    is about 1.25 sigma / sqrt(n)), sigma being the seeds' spread on both sides, and never less
    than 0.01 (two of Adam's largest steps). FD: deterministic, to ``FD_TOLERANCE``.
    """
    import numpy as np

    from sigmascope.recipes import lehman2018

    print("\nmedian final mean (x, y) per configuration, first repetition; tolerance against sigmascope")
    print(f"{'configuration':26s} {'sigmascope':>19s} {'numpy':>19s} {'evosax':>19s}  "
          f"{'tol numpy':>9s} {'tol evosax':>10s}")
    failures = []
    for config in lehman2018.configurations():
        key = key_of(config)
        ours = np.asarray(runs["sigmascope"]["finals"][key])
        reference = np.median(ours, axis=0)
        cells, tolerances = [f"({reference[0]:8.4f},{reference[1]:8.4f})"], []
        for part in PARTS[1:]:
            finals = runs[part]["finals"].get(key)
            if finals is None:
                cells.append(f"{'-':>19s}")
                tolerances.append(f"{'-':>9s}")
                continue
            theirs = np.asarray(finals)
            point = np.median(theirs, axis=0)
            if config.method == "es":
                spread = np.sqrt(np.sum(ours.var(axis=0)) + np.sum(theirs.var(axis=0)))
                tolerance = max(0.01, 4 * 1.25 * spread / np.sqrt(len(ours)))
                gap = float(np.linalg.norm(point - reference))
            else:
                tolerance = FD_TOLERANCE
                gap = float(np.max(np.abs(theirs - ours)))  # run by run: the same seeds, no noise
            cells.append(f"({point[0]:8.4f},{point[1]:8.4f})")
            tolerances.append(f"{tolerance:9.2g}")
            if gap > tolerance:
                failures.append(f"{part} {key}: final means off by {gap:.3g} > {tolerance:.3g}")
        print(f"{key:26s} {' '.join(cells)}  {tolerances[0]} {tolerances[1]:>10s}")
    return failures


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=5, help="timings per part (default 5)")
    parser.add_argument("--quick", action="store_true", help="3 seeds and 300 iterations, to try it out")
    parser.add_argument("--worker", choices=PARTS, help=argparse.SUPPRESS)
    parser.add_argument("--seeds", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--iterations", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--warm-cache", action="store_true",
                        help="sigmascope and evosax each with a persistent compile cache that one untimed run "
                             "filled (as the CLI's users get it), instead of none")
    parser.add_argument("--cache", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)

    if args.worker:
        print(json.dumps(WORKERS[args.worker](list(range(args.seeds)), args.iterations, args.cache)))
        return

    from sigmascope.recipes import lehman2018

    seeds, iterations = (3, 300) if args.quick else (len(lehman2018.DEFAULT_SEEDS), lehman2018.ITERATIONS)
    print(f"lehman2018 workload: {len(lehman2018.configurations())} configurations x {seeds} seeds x "
          f"{iterations} iterations, {args.repeats} repetitions per part, each in a fresh process"
          + (", sigmascope and evosax with a warm persistent compile cache" if args.warm_cache else ""))
    with tempfile.TemporaryDirectory() as scratch:
        caches = None
        if args.warm_cache:
            caches = {part: str(Path(scratch) / part) for part in ("sigmascope", "evosax")}
            for part in caches:  # the untimed run that fills each cache
                run_worker(part, seeds, iterations, caches)
        runs = take_turns(PARTS, args.repeats, lambda part: run_worker(part, seeds, iterations, caches))

    failures = check_agreement({part: results[0] for part, results in runs.items()})
    print(f"final-mean dtypes: sigmascope {runs['sigmascope'][0]['dtypes']}, numpy float64, "
          f"evosax {runs['evosax'][0]['dtypes']}")

    def med(part, pick):
        return statistics.median(pick(r) for r in runs[part])

    def compiled(*phases):
        return lambda r: sum(r.get("compile", {}).get(p, 0.0) for p in phases)

    def phase(name):
        return lambda r: r["phases"][name]

    def total(r):
        return r["seconds"]

    rows = [  # label, part, time of a run, compile time of a run
        ("sigmascope run_all (18 configs)", "sigmascope", total, compiled("es", "fd")),
        ("  ES phase (11 configs)", "sigmascope", phase("es"), compiled("es")),
        ("  FD phase (7 configs)", "sigmascope", phase("fd"), compiled("fd")),
        ("  then write records + PNGs", "sigmascope", phase("write"), compiled("write")),
        ("numpy loop (18 configs)", "numpy", total, compiled()),
        ("evosax Open_ES (11 ES configs)", "evosax", total, compiled("es")),
    ]
    print(f"\n{'part':34s} {'median s':>9s} {'min s':>7s} {'max s':>7s} {'compile s':>10s} {'rest s':>7s}")
    for label, part, pick, compile_time in rows:
        times = [pick(r) for r in runs[part]]
        print(f"{label:34s} {statistics.median(times):9.2f} {min(times):7.2f} {max(times):7.2f} "
              f"{med(part, compile_time):10.2f} {med(part, lambda r, pick=pick, c=compile_time: pick(r) - c(r)):7.2f}")
    print("  (compile = JAX's compile events; rest = the remainder; each column is its own median)")

    print(f"\nsigmascope by phase, medians (s): {'fused call':>10s} {'compile':>8s} {'execute':>8s} {'outside':>8s}")
    for name in ("es", "fd"):
        print(f"{name.upper() + ' phase':33s}  "
              f"{med('sigmascope', lambda r, n=name: r['fused'][n]):10.2f} "
              f"{med('sigmascope', lambda r, n=name: r['compile'][n]):8.2f} "
              f"{med('sigmascope', lambda r, n=name: r['fused'][n] - r['compile'][n]):8.2f} "
              f"{med('sigmascope', lambda r, n=name: r['phases'][n] - r['fused'][n]):8.2f}")
    print("  (execute = fused call - compile; outside = the phase's time outside the fused call)")

    print(f"\n{'peak RSS, MiB (median)':34s} {'after imports':>14s} {'after the part':>15s}")
    for part in PARTS:
        print(f"{part:34s} {med(part, lambda r: r['peak_imported']):14.0f} {med(part, lambda r: r['peak']):15.0f}")
    print(f"{'sigmascope, after write':34s} {'':14s} {med('sigmascope', lambda r: r['peak_written']):15.0f}")
    startup = ", ".join(f"{part} {med(part, lambda r: r['startup']):.2f} s" for part in PARTS)
    imports = ", ".join(f"{part} {med(part, lambda r: r['imports']):.2f} s" for part in PARTS)
    print(f"process start, imports and exit (not timed above): {startup}")
    print(f"  of which importing the libraries and starting JAX's backend: {imports}")

    ours, ours_es = med("sigmascope", total), med("sigmascope", phase("es"))
    ratios = {"numpy": med("numpy", total) / ours, "evosax": med("evosax", total) / ours_es}
    # The same ratios with every implementation's compilation taken out, to show what it costs.
    warm = {
        "numpy": med("numpy", total) / med("sigmascope", lambda r: total(r) - compiled("es", "fd")(r)),
        "evosax": med("evosax", lambda r: total(r) - compiled("es")(r))
        / med("sigmascope", lambda r: phase("es")(r) - compiled("es")(r)),
    }
    print("\nratios of medians (how many times faster sigmascope is), compilation included:")
    print(f"  numpy loop / sigmascope run_all         {ratios['numpy']:6.2f}x  (target >= {TARGETS['numpy']:g}x: "
          f"{'met' if ratios['numpy'] >= TARGETS['numpy'] else 'NOT met'})")
    print(f"  evosax per config / sigmascope ES phase {ratios['evosax']:6.2f}x  (target >= {TARGETS['evosax']:g}x: "
          f"{'met' if ratios['evosax'] >= TARGETS['evosax'] else 'NOT met'}; evosax has no finite differences)")
    print(f"  the same without compilation: numpy {warm['numpy']:.2f}x, evosax {warm['evosax']:.2f}x")
    # Repetition i of one part against repetition i of the other: how much the ratios move.
    each = {
        "numpy": [n["seconds"] / s["seconds"] for n, s in zip(runs["numpy"], runs["sigmascope"])],
        "evosax": [e["seconds"] / s["phases"]["es"] for e, s in zip(runs["evosax"], runs["sigmascope"])],
    }
    for part, values in each.items():
        print(f"  per repetition, {part:6s}: " + ", ".join(f"{v:.2f}x" for v in values)
              + f"  (min {min(values):.2f}x, max {max(values):.2f}x)")
    if failures:
        print("\nthe implementations disagree:\n  " + "\n  ".join(failures))
        sys.exit(1)
    print("\nall three implementations agree (ES: median final means within tolerance; FD: to 1e-9)")


if __name__ == "__main__":
    main()
