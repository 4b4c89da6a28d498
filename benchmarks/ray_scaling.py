"""Benchmark: the Ray backend on Humanoid-v5 populations, against the local backend.

    .venv/bin/python benchmarks/ray_scaling.py [--repeats N] [--generations G] [--population P]

Part 1, scaling. OpenES (sigma 0.02, Adam) on Humanoid-v5 with a linear policy (5933
parameters), P candidates plus the mean per generation, G generations from seed 0, run by
``optimizers.run`` four ways in one process and one local Ray of 2 CPUs:

- **local, 1 thread**: the humanoid's own batching with one physics thread (one CPU);
- **local, 2 threads**: the default local backend on this 2-core machine;
- **Ray, 1 worker** and **Ray, 2 workers**: ``RayBackend`` with that many one-CPU actors.

The four runs must give the same record (wall times aside): the script fails otherwise. Each
generation's time is the record's wall-time step (ask, evaluation, tell); the first generation
of each run is left out (actors warming up). The parts take turns across repetitions. Reported:
median seconds per generation, the speed-up of 2 workers over 1 (target: at least 1.7x), and
the per-generation overhead of Ray against the local backend on the same CPUs (Ray 1 worker
minus local 1 thread, and Ray 2 workers minus local 2 threads).

Part 2, bytes per generation, for linear-with-one-hidden-layer policies of 9,899 and 99,935
parameters (hidden widths 27 and 273): one generation each on 2 workers, OpenES's candidates
sent as noise-table offsets and, for comparison, the same candidates sent whole (what any
non-noise-table optimizer does). Bytes are counted by the backend (``traffic``): put once in
the object store (the mean; the whole batch when candidates are sent), the tasks' arguments
(object references included) and what the tasks return. Target: beyond the one broadcast of
the mean, the bytes do not depend on the parameter count.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import functools
import json
import statistics
import sys

from harness import peak_rss_mib, start_jax


def humanoid(hidden=(), threads=None):
    from sigmascope.landscapes.mujoco import humanoid as task

    make = functools.partial(task.make, hidden=hidden, threads=threads)
    return dataclasses.replace(make(), rebuild=make)


def same(a, b) -> bool:
    import numpy as np

    return all(np.array_equal(a.arrays[k], b.arrays[k]) for k in a.arrays if k != "wall_time") and \
        (a.final_fitness, a.landscape_state) == (b.final_fitness, b.landscape_state)


def scaling(args, jax):
    import numpy as np

    from sigmascope import optimizers
    from sigmascope.optimizers.ray_backend import RayBackend

    es = optimizers.OpenES(sigma=0.02, population_size=args.population, learning_rate=0.01, update="adam")
    parts = ("local, 1 thread", "local, 2 threads", "Ray, 1 worker", "Ray, 2 workers")
    seconds = {part: [] for part in parts}
    records = {}
    # (workers, threads): a Ray backend of that many actors, else local with that many threads.
    setups = {"local, 1 thread": (0, 1), "local, 2 threads": (0, 2), "Ray, 1 worker": (1, None),
              "Ray, 2 workers": (2, None)}
    with RayBackend(workers=2):  # starts the local Ray; each part makes (and ends) its own actors
        for repeat in range(args.repeats):
            order = parts[repeat % 4:] + parts[:repeat % 4]
            for part in order:
                workers, threads = setups[part]
                with RayBackend(workers=workers) if workers else contextlib.nullcontext() as backend:
                    record = optimizers.run(es, humanoid(threads=threads), args.generations, seed=0,
                                            backend=backend)
                per_generation = np.diff(np.concatenate([[0.0], record.arrays["wall_time"]]))[1:]
                seconds[part].append(float(np.median(per_generation)))
                records.setdefault(part, record)
                if not same(next(iter(records.values())), record):  # the first run's, whichever way
                    sys.exit(f"{part} gave another record than the local backend")
                steps = int(record.arrays["evaluations"][-1])
                print(f"  repeat {repeat}  {part:18s} {seconds[part][-1]:.3f} s per generation "
                      f"({steps} evaluations)", flush=True)
    medians = {part: statistics.median(values) for part, values in seconds.items()}
    return {
        "seconds_per_generation": medians,
        "all": seconds,
        "speedup_2_over_1_workers": medians["Ray, 1 worker"] / medians["Ray, 2 workers"],
        "speedup_per_repeat": [a / b for a, b in zip(seconds["Ray, 1 worker"], seconds["Ray, 2 workers"])],
        "ray_overhead_1": medians["Ray, 1 worker"] - medians["local, 1 thread"],
        "ray_overhead_2": medians["Ray, 2 workers"] - medians["local, 2 threads"],
        "ray_2_over_local_2": medians["local, 2 threads"] / medians["Ray, 2 workers"],
    }


def traffic(args, jax):
    import numpy as np

    from sigmascope import optimizers
    from sigmascope.optimizers.ray_backend import RayBackend

    @dataclasses.dataclass(frozen=True)
    class WholeCandidates(optimizers.OpenES):
        """OpenES whose candidates travel whole, as any other optimizer's do."""

        def noise_draws(self, state):
            return None

    rows = {}
    with RayBackend(workers=2) as backend:
        for width in (27, 273):
            landscape = humanoid(hidden=(width,))
            for label, cls in (("offsets", optimizers.OpenES), ("whole", WholeCandidates)):
                es = cls(sigma=0.02, population_size=args.population)
                evaluator = backend.evaluator(landscape, jax.random.key(0), es)
                state = es.init(np.asarray(landscape.start), 0)
                candidates, state = jax.jit(es.ask)(state)
                evaluator(state, candidates, 0)
                rows[(landscape.dimension, label)] = dict(evaluator.traffic)
                print(f"  {landscape.dimension:6d} parameters, candidates as {label:7s}: {evaluator.traffic}",
                      flush=True)
    return {f"{n} {label}": row for (n, label), row in rows.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--generations", type=int, default=6)
    parser.add_argument("--population", type=int, default=100)
    args = parser.parse_args()
    jax = start_jax(x64=True)
    print(f"scaling: population {args.population} + the mean, {args.generations} generations, {args.repeats} repeats")
    result = {"scaling": scaling(args, jax)}
    s = result["scaling"]
    for part, value in s["seconds_per_generation"].items():
        print(f"  {part:18s} median {value:.3f} s per generation")
    print(f"  speed-up, 2 Ray workers over 1: {s['speedup_2_over_1_workers']:.2f}x (target >= 1.7x; per repeat "
          + ", ".join(f"{x:.2f}" for x in s["speedup_per_repeat"]) + ")")
    print(f"  Ray's overhead per generation: {1000 * s['ray_overhead_1']:.0f} ms on 1 CPU, "
          f"{1000 * s['ray_overhead_2']:.0f} ms on 2; local 2 threads / Ray 2 workers = {s['ray_2_over_local_2']:.2f}x")
    print("bytes per generation, 2 workers:")
    result["traffic"] = traffic(args, jax)
    result["peak_rss_mib"] = peak_rss_mib()
    print(json.dumps(result))


if __name__ == "__main__":
    main()
