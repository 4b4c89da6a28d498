"""Benchmark: DGS-ES and OpenAI-ES on Pendulum-v1 with a 3-16-1 tanh MLP policy, sigmascope's fused
JAX episodes against the DGS-ES paper's setting in one process and against evosax + gymnax.

    .venv/bin/python benchmarks/pendulum_dgs.py [--repeats N] [--peer-python PATH] [--quick]

The task (the same on every side): Pendulum-v1, 200-step episodes, one episode per evaluation,
the policy a tanh MLP 3-16-1 (81 parameters) with a linear output y and torque clip(2 y, -2, 2):
``jax:Pendulum-v1`` with ``{"hidden": [16], "squash": False}``, whose Box action map is
centre + half-width * y = 2 y, then clipped to [-2, 2] (not clip(y, -2, 2)). Every run starts from
``landscape.task.policy.initial_uniform(seed=0)`` (PyTorch's nn.Linear default). Float32 on the
JAX sides (x64 off); the loop's policy is float32 numpy, its dynamics gymnasium's own.

Parts, each timed (``time.perf_counter``) in a fresh process, JAX's persistent compilation cache
off, JAX's compile events summed so that times with and without compilation are reported:

- ``dgs``: ``optimizers.run_fused(DGSES(), landscape, 50, seeds=[0..4], starts=[start] * 5)``,
  the paper's defaults (M 7, r 1, beta 0.2, alpha 2, gamma 0.01, Adam 0.1): per iteration
  M d = 567 candidate episodes and the mean's, one compiled call for the 5 runs. Reported as
  iterations per second of a run: 5 runs x iterations / seconds.
- ``loop``: the paper (Zhang, Tran & Zhang 2020, Algorithm 1) ran DGS-ES in PyTorch with Ray
  workers stepping gym episodes one at a time; here that in one process: numpy DGS-ES
  (``numpy.polynomial.hermite.hermgauss(7)``; candidates theta + sqrt(2) sigma_i v_m xi_i;
  D_i = 1 / (sqrt(pi) sigma_i) sum_m w_m J(...) sqrt(2) v_m; gradient Xi^T D; Adam at 0.1 with
  optax's constants; the random rotation and radii redrawn when |grad| < gamma, as sigmascope
  does), every one of the 567 candidates and the mean (as sigmascope's runner evaluates it) one
  episode of ``gymnasium.make("Pendulum-v1")`` stepped in a Python loop, the MLP a numpy forward
  pass (per layer W (out, in) row-major then b, ``landscapes/mujoco/policy.py``). One run of
  ``--loop-iterations`` (default 2): the loop costs per env step, and every iteration takes the
  same 568 x 200 steps. Ratio: sigmascope's per-run iterations/s over the loop's.
- ``es``: sigmascope ``OpenES(sigma=0.1, population_size=100, learning_rate=0.05,
  shaping="centered_ranks", update="sgd")`` fused on the same landscape, 200 iterations, 5 seeds.
- ``evosax``: in another virtualenv's interpreter (``--peer-python``, default
  ``.venv-gymnax/bin/python``; gymnax needs gymnasium < 1.4), evosax ``Open_ES`` (population 100,
  antithetic, ``optax.sgd(0.05)``, constant std 0.1, its centered ranks) on
  ``GymnaxProblem("Pendulum-v1", MLP((16, 1), output_fn=clip(2 y, -2, 2)), episode_length=200,
  num_rollouts=1, use_normalize_obs=False)``, ask / eval (the mean in the batch) / tell of -return
  in ``lax.scan``, ``jit(vmap)`` over the 5 seeds, as ``cartpole_es.py`` runs it. The start is
  sigmascope's vector in flax's layout (kernel = W^T). Noise and reset draws differ between sides
  (sigmascope's noise table, evosax's ``jax.random.normal``); the formulas are the same.

Every part runs ``--repeats`` times (default 3), in an order rotated between repetitions;
reported numbers are medians, ratios of medians. Process start and imports are not timed.

Agreement (untimed): every ES run's final mean, from both sides (first repetition), is scored on
the same 100 episodes of ``jax:Pendulum-v1`` (one key for all policies). The medians over seeds
must agree within four standard errors of a difference of medians (1.25 s / sqrt(n) each, s the
seeds' spread) and never less than 50: Pendulum's 200-step returns span about -1600 (never
swinging up) to -150 (swinging up at once), so 50 is about 3 % of that span, and seeds that do or
do not learn the swing-up within the budget make the spread large, which the 4-s.e. term covers.
DGS-ES's final means are scored on the same episodes (their median printed beside the start's);
and since DGS-ES's first candidates are deterministic (Xi = I, every sigma_i = 1), the loop's and
sigmascope's mean return of those 567 at iteration 0 should agree up to reset sampling (printed).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

from evosax_peer import flax_params, open_es_runs, ours_layout
from harness import CompileClock, peak_rss_mib, run_worker, start_jax, take_turns

STARTED = time.perf_counter()  # in a worker: before any library is imported
ROOT = Path(__file__).resolve().parent.parent
PARTS = ("dgs", "loop", "es", "evosax")
DEFAULT_PEER = ROOT / ".venv-gymnax" / "bin" / "python"
SPEC, ARGS, SIZES = "jax:Pendulum-v1", {"hidden": [16], "squash": False}, (3, 16, 1)
POPULATION, SIGMA, LEARNING_RATE = 100, 0.1, 0.05  # ES, both sides
ORDER, RADIUS, BETA, ALPHA, GAMMA, ADAM_RATE = 7, 1.0, 0.2, 2.0, 0.01, 0.1  # DGS-ES, the paper's
TARGETS = {"loop": 50.0, "evosax": 1.0}  # sigmascope at least this many times faster
CHECK_EPISODES, CHECK_KEY, CHECK_FLOOR = 100, 20261216, 50.0


def _fused(seeds, iterations, start, make):
    """Time ``run_fused(make(optimizers), ...)`` of the runs ``seeds``, compilation counted apart."""
    jax = start_jax(x64=False)
    import numpy as np

    from sigmascope import landscapes, optimizers

    landscape = landscapes.get(SPEC, ARGS)
    imported, imports = peak_rss_mib(), time.perf_counter() - STARTED
    clock = CompileClock(jax)
    clock.phase = "run"
    began = time.perf_counter()
    records = optimizers.run_fused(make(optimizers), landscape, iterations, seeds=list(seeds),
                                   starts=[np.asarray(start)] * len(seeds))
    seconds = time.perf_counter() - began
    clock.phase = None
    return {"seconds": seconds, "compile": clock.seconds.get("run", 0.0), "imports": imports,
            "peak_imported": imported, "peak": peak_rss_mib(),
            "final_means": [np.asarray(r.arrays["final_mean"], float).tolist() for r in records],
            "final_returns": [float(r.final_fitness) for r in records],
            "first_expected": [float(r.arrays["expected_fitness"][0]) for r in records],
            "dtype": str(records[0].arrays["final_mean"].dtype)}


def work_dgs(seeds, iterations, start):
    return _fused(seeds, iterations, start, lambda o: o.DGSES())


def work_es(seeds, iterations, start):
    return _fused(seeds, iterations, start, lambda o: o.OpenES(
        sigma=SIGMA, population_size=POPULATION, learning_rate=LEARNING_RATE, shaping="centered_ranks", update="sgd"))


def work_loop(seeds, iterations, start):
    """DGS-ES in numpy, one gymnasium episode at a time (no JAX, no sigmascope imported)."""
    import gymnasium
    import numpy as np

    imported, imports = peak_rss_mib(), time.perf_counter() - STARTED
    began = time.perf_counter()
    env = gymnasium.make("Pendulum-v1")
    rng = np.random.default_rng(seeds[0])
    env.reset(seed=seeds[0])

    def episode(theta):
        (w1, b1), (w2, b2) = [(theta[o:o + i * n].reshape(n, i), theta[o + i * n:o + i * n + n])
                              for o, i, n in ((0, 3, 16), (3 * 16 + 16, 16, 1))]
        obs, _ = env.reset()
        total, done = 0.0, False
        while not done:
            y = w2 @ np.tanh(w1 @ obs + b1) + b2
            obs, reward, terminated, truncated, _ = env.step(np.clip(2.0 * y, -2.0, 2.0))
            total, done = total + float(reward), terminated or truncated
        return total

    nodes, weights = np.polynomial.hermite.hermgauss(ORDER)
    theta = np.asarray(start, np.float32)
    d = theta.size
    xi, sigma = np.eye(d), np.full(d, RADIUS)
    m, v, mean_returns, first = np.zeros(d), np.zeros(d), [], None
    for t in range(1, iterations + 1):
        candidates = theta + (np.sqrt(2) * sigma[:, None] * nodes)[:, :, None] * xi[:, None, :]  # row i * M + m
        returns = np.array([episode(c) for c in candidates.reshape(-1, d).astype(np.float32)]).reshape(d, ORDER)
        mean_returns.append(episode(theta))
        first = first or (float(returns.mean()), float(returns.std()))
        gradient = xi.T @ ((returns * weights * np.sqrt(2) * nodes).sum(axis=1) / (np.sqrt(np.pi) * sigma))
        m, v = 0.9 * m + 0.1 * gradient, 0.999 * v + 0.001 * gradient**2  # Adam (optax's b1, b2, eps)
        theta = (theta + ADAM_RATE * (m / (1 - 0.9**t)) / (np.sqrt(v / (1 - 0.999**t)) + 1e-8)).astype(np.float32)
        if np.linalg.norm(gradient) < GAMMA:  # random exploration: a random rotation, radii redrawn
            upper = np.triu(rng.uniform(-1, 1, (d, d)), 1)
            xi = np.linalg.qr(np.eye(d) + ALPHA * (upper - upper.T))[0].T
            sigma = rng.uniform(RADIUS - BETA, RADIUS + BETA, d)
    seconds = time.perf_counter() - began
    return {"seconds": seconds, "compile": 0.0, "imports": imports, "peak_imported": imported,
            "peak": peak_rss_mib(), "final_means": [theta.astype(float).tolist()], "final_returns": [mean_returns[-1]],
            "first_expected": [first[0]], "first_std": first[1], "mean_returns": mean_returns}


def work_evosax(seeds, iterations, start):
    """Runs in the peer interpreter (evosax + gymnax): imports neither sigmascope nor gymnasium."""
    jax = start_jax(x64=False)
    import jax.numpy as jnp
    import numpy as np
    from evosax.problems import GymnaxProblem
    from evosax.problems.networks import MLP

    imported, imports = peak_rss_mib(), time.perf_counter() - STARTED
    clock = CompileClock(jax)
    clock.phase = "run"
    began = time.perf_counter()

    def torque(y, key=None):  # sigmascope's Box map: 2 y clipped to the action space
        return jnp.clip(2.0 * y, -2.0, 2.0)

    problem = GymnaxProblem(env_name="Pendulum-v1", policy=MLP(layer_sizes=SIZES[1:], output_fn=torque),
                            episode_length=200, num_rollouts=1, use_normalize_obs=False)
    solution = flax_params(np.asarray(start, np.float32), SIZES)
    means, finals, (_, expected) = open_es_runs(problem, solution, POPULATION, LEARNING_RATE, SIGMA, seeds, iterations)
    first = expected[:, 0]
    seconds = time.perf_counter() - began
    clock.phase = None
    return {"seconds": seconds, "compile": clock.seconds.get("run", 0.0), "imports": imports,
            "peak_imported": imported, "peak": peak_rss_mib(),
            "final_means": [ours_layout(jax.tree.map(lambda leaf, i=i: leaf[i], means)).tolist()
                            for i in range(len(seeds))],
            "final_returns": [float(f) for f in finals], "first_expected": [float(f) for f in first],
            "dtype": str(jax.tree.leaves(means)[0].dtype)}


WORKERS = {"dgs": work_dgs, "loop": work_loop, "es": work_es, "evosax": work_evosax}


def run_part(part, python, seeds, iterations, start, timeout):
    """One part in a fresh process of ``python`` (this script's ``--worker``), bounded by ``timeout``."""
    return run_worker(__file__, part, "--seed-list", ",".join(map(str, seeds)), "--iterations", str(iterations),
                      "--start", json.dumps(start), python=python, timeout=timeout)


def check_returns(runs, start):
    """Score final means on the same episodes of jax:Pendulum-v1; print them; return the ES
    disagreements (module docstring)."""
    jax = start_jax(x64=False)
    import numpy as np

    from sigmascope import landscapes

    landscape = landscapes.get(SPEC, {**ARGS, "episodes": CHECK_EPISODES})
    score = jax.jit(jax.vmap(landscape.fitness_fn, in_axes=(0, None)))  # one key: every policy meets the same starts

    def scored(thetas):
        return np.asarray(score(np.asarray(thetas, np.float32), jax.random.key(CHECK_KEY)), float)

    print(f"\nfinal returns (first repetition), mean over the same {CHECK_EPISODES} episodes of {SPEC} | in-run "
          f"(one episode); the start scores {scored([start])[0]:.1f}")
    failures, ours = [], None
    for part in ("dgs", "loop", "es", "evosax"):
        if part not in runs:
            continue
        values, own = scored(runs[part][0]["final_means"]), runs[part][0]["final_returns"]
        tolerance = "-"
        if part == "es":
            ours = values
        elif part == "evosax":
            allowed = max(CHECK_FLOOR, 5.0 * float(np.sqrt(ours.var() / len(ours) + values.var() / len(values))))
            gap = abs(float(np.median(values) - np.median(ours)))
            tolerance = f"{allowed:.0f}"
            if gap > allowed:
                failures.append(f"evosax: median {np.median(values):.1f} against sigmascope ES's "
                                f"{np.median(ours):.1f} (off by {gap:.0f} > {allowed:.0f})")
        print(f"  {part:7s} median {np.median(values):8.1f}  tolerance {tolerance:>4s}  per seed "
              f"{' '.join(f'{v:.0f}' for v in values)} | {' '.join(f'{v:.0f}' for v in own)}")
    if "loop" in runs:
        loop, dgs = runs["loop"][0], runs["dgs"][0]["first_expected"]
        print("DGS-ES iteration 0, mean return of the 567 deterministic candidates: loop "
              f"{loop['first_expected'][0]:.1f}"
              f" (s.e. {loop['first_std'] / 567 ** 0.5:.1f}), sigmascope per seed {' '.join(f'{v:.1f}' for v in dgs)}"
              f"; the loop's mean per iteration {' '.join(f'{v:.0f}' for v in loop['mean_returns'])}")
    return failures


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=3, help="timings per part, each a fresh process (default 3)")
    parser.add_argument("--seeds", type=int, default=5, help="runs of the fused and evosax parts (default 5)")
    parser.add_argument("--dgs-iterations", type=int, default=50, help="DGS-ES iterations, sigmascope (default 50)")
    parser.add_argument("--loop-iterations", type=int, default=2, help="DGS-ES iterations, the loop (default 2)")
    parser.add_argument("--es-iterations", type=int, default=200, help="ES iterations, both sides (default 200)")
    parser.add_argument("--peer-python", default=str(DEFAULT_PEER), help="interpreter with evosax and gymnax "
                        "(default .venv-gymnax/bin/python); 'none' skips the evosax part")
    parser.add_argument("--timeout", type=float, default=900, help="seconds per worker (default 900)")
    parser.add_argument("--quick", action="store_true", help="2 seeds, few iterations, 1 repetition: a smoke test")
    parser.add_argument("--worker", choices=PARTS, help=argparse.SUPPRESS)
    parser.add_argument("--iterations", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--start", help=argparse.SUPPRESS)
    parser.add_argument("--seed-list", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        seeds = [int(s) for s in args.seed_list.split(",")]
        print(json.dumps(WORKERS[args.worker](seeds, args.iterations, json.loads(args.start))))
        return
    if args.quick:
        args.seeds, args.dgs_iterations, args.loop_iterations, args.es_iterations, args.repeats = 2, 5, 1, 20, 1
    iterations = {"dgs": args.dgs_iterations, "loop": args.loop_iterations, "es": args.es_iterations,
                  "evosax": args.es_iterations}
    seeds, parts = list(range(args.seeds)), list(PARTS)
    from importlib.metadata import version

    peer = None if args.peer_python.lower() == "none" else Path(args.peer_python)
    code = "import evosax, gymnax, flax, optax; from importlib.metadata import version as v; " \
           "print(*(f'{p} {v(p)}' for p in ('jax', 'evosax', 'gymnax', 'gymnasium', 'flax')), sep=', ')"
    probe = None if peer is None or not peer.exists() else subprocess.run(
        [str(peer), "-c", code], capture_output=True, text=True, timeout=120, check=False)
    if probe is None or probe.returncode:
        why = "--peer-python none" if peer is None else f"no interpreter at {peer}" if probe is None else \
            f"{peer} cannot import evosax + gymnax:\n{probe.stderr.strip()}"
        print(f"evosax + gymnax part SKIPPED ({why})")
        parts.remove("evosax")

    from sigmascope import landscapes

    start = [float(v) for v in landscapes.get(SPEC, ARGS).task.policy.initial_uniform(seed=0)]
    print(f"Pendulum-v1, policy 3-16-1 ({len(start)} parameters, torque clip(2 y, -2, 2)), start initial_uniform(0); "
          f"DGS-ES {args.dgs_iterations} iterations (loop: {args.loop_iterations}, one run), ES {args.es_iterations} "
          f"iterations, seeds {seeds}, {args.repeats} repetitions per part")
    print(f"versions here: jax {version('jax')}, gymnasium {version('gymnasium')}, numpy {version('numpy')}")
    if "evosax" in parts:
        print(f"versions of {peer}: {probe.stdout.strip()}")

    def one(part):
        python = peer if part == "evosax" else sys.executable
        return run_part(part, python, seeds[:1] if part == "loop" else seeds, iterations[part], start, args.timeout)

    runs = take_turns(tuple(parts), args.repeats, one)
    failures = check_returns(runs, start)

    def med(part, pick=lambda r: r["seconds"]):
        return statistics.median(pick(r) for r in runs[part])

    def warm(r):
        return r["seconds"] - r["compile"]

    print(f"\n{'part':7s} {'median s':>9s} {'min s':>7s} {'max s':>7s} {'compile s':>9s} {'it/s per run':>12s} "
          f"{'warm it/s':>9s} {'peak MiB':>8s} {'startup s':>9s}")
    rate = {}
    for part in parts:
        times, work = [r["seconds"] for r in runs[part]], iterations[part] * (1 if part == "loop" else len(seeds))
        rate[part] = (work / med(part), work / med(part, warm))
        print(f"{part:7s} {med(part):9.2f} {min(times):7.2f} {max(times):7.2f} {med(part, lambda r: r['compile']):9.2f}"
              f" {rate[part][0]:12.3f} {rate[part][1]:9.3f} {med(part, lambda r: r['peak']):8.0f} "
              f"{med(part, lambda r: r['startup']):9.2f}")
    ratio, warm_ratio = rate["dgs"][0] / rate["loop"][0], rate["dgs"][1] / rate["loop"][0]
    print(f"\nDGS-ES, sigmascope per-run iterations/s over the loop's: {ratio:.1f}x (target >= {TARGETS['loop']:g}x: "
          f"{'met' if ratio >= TARGETS['loop'] else 'NOT met'}); without compilation {warm_ratio:.1f}x")
    if "evosax" in parts:
        ratio = med("evosax") / med("es")
        each = ", ".join(f"{o['seconds'] / s['seconds']:.2f}x" for o, s in zip(runs["evosax"], runs["es"]))
        print(f"ES, evosax + gymnax time over sigmascope's: {ratio:.2f}x (target >= {TARGETS['evosax']:g}x: "
              f"{'met' if ratio >= TARGETS['evosax'] else 'NOT met'}); without compilation "
              f"{med('evosax', warm) / med('es', warm):.2f}x; per repetition {each}")
    else:
        print("ES against evosax + gymnax: skipped")
    if failures:
        print("\nfinal returns disagree:\n  " + "\n  ".join(failures))
        sys.exit(1)


if __name__ == "__main__":
    main()
