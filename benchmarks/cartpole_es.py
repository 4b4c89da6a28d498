"""Benchmark: OpenAI-ES on CartPole-v1 with a 4-16-2 tanh MLP policy, sigmascope's fused JAX
episodes against evosax + gymnax (as evosax's own examples run it) and a plain gymnasium loop.

    .venv/bin/python benchmarks/cartpole_es.py [--repeats N] [--peer-python PATH] [--quick]

The workload (the same on every side): population 100 in 50 antithetic pairs, sigma 0.1,
centered ranks, plain SGD at learning rate 0.05 (no momentum, no weight decay), 200
iterations, seeds 0-4, one episode of at most 500 steps per candidate (CartPole-v1's limit),
every run starting from the same policy (``jax:CartPole-v1``'s start point: weights
N(0, 1 / fan_in), the output layer's times 0.01, biases zero). The policy is a tanh MLP
4-16-2 (114 parameters) whose two linear outputs are scored and the action is their argmax
(CartPole has 2 discrete actions; a 4-16-1 policy with a threshold would be the other way).
Each iteration evaluates the mean in the same batch as the 100 candidates (101 episodes), as
sigmascope's runners do. Everything is float32 (JAX's default; x64 off on every side).

What is timed (wall clock, ``time.perf_counter``, in a fresh process per timing, JAX's
persistent compilation cache off, so compilation is always included; JAX's compile events are
summed so the report says how much of it was compilation):

- sigmascope: ``optimizers.run_fused(OpenES(...), landscapes.get("jax:CartPole-v1",
  {"hidden": [16]}), 200, seeds=[0, 1, 2, 3, 4])``: one compiled call for the 5 seeds
  (``lax.scan`` over iterations, ``vmap`` over runs and episodes), run records built. Noise from
  sigmascope's shared noise table, reset states from ``jax.random``.
- evosax: run by the interpreter of another virtualenv (``--peer-python``, default
  ``.venv-gymnax/bin/python``: gymnax requires gymnasium < 1.4, which sigmascope's environment
  cannot have), evosax and JAX at the versions of this one. As evosax's ``examples/02_rl.ipynb``
  runs it: ``evosax.problems.GymnaxProblem("CartPole-v1", MLP(...), num_rollouts=1)`` and
  ``evosax.algorithms.Open_ES(population_size=100, use_antithetic_sampling=True,
  optimizer=optax.sgd(0.05), std_schedule=optax.constant_schedule(0.1))`` with its default
  centered-rank shaping, a ``step`` of ask / ``problem.eval`` / tell (told -return: evosax
  minimizes) in ``lax.scan``, here ``jit(vmap over seeds)`` of it: one compiled call for the 5
  seeds. Differences, on purpose or forced: the example's MLP samples its action from a
  categorical over the outputs (``categorical_output_fn``), here the argmax (``output_fn``) so
  that the policy is sigmascope's; the example normalizes observations, here
  ``use_normalize_obs=False`` (sigmascope's landscape does not); the start is sigmascope's
  vector in flax's layout (kernel = W^T), not ``problem.sample``; the mean joins the evaluated
  batch. gymnax's episode auto-resets inside ``env.step`` (a reset drawn every step, selected
  where done) and its scan always runs 500 steps, as sigmascope's does (done-masked).
  evosax's noise is ``jax.random.normal`` per iteration; its rank shaping (average ranks / (P-1)
  - 0.5) and gradient (sum_i w_i eps_i / (P sigma)) are sigmascope's, so with the same noise
  the two would take the same steps.
- gymnasium: ``optimizers.run`` (ask/tell) of the same optimizer on ``gym:CartPole-v1`` (the same
  policy, action map and fitness through gymnasium 1.4's own ``CartPoleEnv``, the 101 episodes of
  an iteration stepped in lockstep, one env per episode) for ``--gym-seeds`` seeds (default 1,
  seed 0), its time scaled to 5 seeds (times 5 / gym-seeds): such a loop costs per env step, and
  runs whose policies balance all 500 steps from early on cost about the same per seed (the
  script prints the env steps each side's episodes took).

Every part runs ``--repeats`` times (default 3), each in a fresh process, in an order rotated
between repetitions. Ratios are of medians. Process start and imports are not timed.

Agreement (untimed, after the timings): every run's final mean, from every side, is evaluated
on 100 episodes of ``jax:CartPole-v1`` with one fixed key, so all methods are scored on the
same starts; the median over seeds of those mean returns must agree with sigmascope's within
four standard errors of a difference of medians (1.25 s / sqrt(n) each, s the seeds' spread),
and never less than 5 (of 500). Each side's own in-run return of its final mean (one episode)
is printed beside it.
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
PARTS = ("sigmascope", "evosax", "gymnasium")
DEFAULT_PEER = ROOT / ".venv-gymnax" / "bin" / "python"
POPULATION, SIGMA, LEARNING_RATE, HIDDEN, EPISODE_STEPS = 100, 0.1, 0.05, 16, 500
TARGETS = {"evosax": 1.0, "gymnasium": 20.0}  # sigmascope at least this many times faster
CHECK_EPISODES, CHECK_KEY = 100, 20261217


def sigmascope_es():
    from sigmascope import optimizers

    return optimizers.OpenES(sigma=SIGMA, population_size=POPULATION, learning_rate=LEARNING_RATE,
                             shaping="centered_ranks", update="sgd")


def steps_of(fitness, expected):
    """Env steps of a run's episodes: CartPole pays 1 per step, so an episode's return is its
    length; each iteration ran the mean's episode and P candidates'."""
    import numpy as np

    return float(np.sum(np.asarray(fitness) + POPULATION * np.asarray(expected)))


def _sigmascope_runs(spec: str, run) -> dict:
    """Time ``run(optimizers, landscape, es)`` (a list of records) on ``spec``, compilation
    counted apart; sigmascope is imported after JAX is configured."""
    jax = start_jax(x64=False)
    import numpy as np

    from sigmascope import landscapes, optimizers

    imported, imports = peak_rss_mib(), time.perf_counter() - STARTED
    clock = CompileClock(jax)
    clock.phase = "run"
    began = time.perf_counter()
    records = run(optimizers, landscapes.get(spec, {"hidden": [HIDDEN]}), sigmascope_es())
    seconds = time.perf_counter() - began
    clock.phase = None
    return {
        "seconds": seconds,
        "compile": clock.seconds.get("run", 0.0),
        "imports": imports, "peak_imported": imported, "peak": peak_rss_mib(),
        "final_means": [np.asarray(r.arrays["final_mean"], float).tolist() for r in records],
        "final_returns": [float(r.final_fitness) for r in records],
        "env_steps": [steps_of(r.arrays["fitness"], r.arrays["expected_fitness"]) for r in records],
        "dtype": str(records[0].arrays["final_mean"].dtype),
    }


def work_sigmascope(seeds, iterations, start):
    return _sigmascope_runs("jax:CartPole-v1", lambda optimizers, landscape, es: optimizers.run_fused(
        es, landscape, iterations, seeds=list(seeds)))


def work_gymnasium(seeds, iterations, start):
    return _sigmascope_runs("gym:CartPole-v1", lambda optimizers, landscape, es: [
        optimizers.run(es, landscape, iterations, seed=seed) for seed in seeds])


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

    def argmax_output_fn(x, key=None):  # instead of the example's categorical_output_fn
        return jnp.argmax(x, axis=-1)

    policy = MLP(layer_sizes=(HIDDEN, 2), output_fn=argmax_output_fn)  # tanh hidden layer, evosax's default
    problem = GymnaxProblem(env_name="CartPole-v1", policy=policy, episode_length=EPISODE_STEPS,
                            num_rollouts=1, use_normalize_obs=False)
    solution = flax_params(np.asarray(start, np.float32), (4, HIDDEN, 2))
    means, finals, (at_mean, expected) = open_es_runs(problem, solution, POPULATION, LEARNING_RATE, SIGMA, seeds,
                                                      iterations)
    seconds = time.perf_counter() - began
    clock.phase = None
    return {
        "seconds": seconds,
        "compile": clock.seconds.get("run", 0.0),
        "imports": imports, "peak_imported": imported, "peak": peak_rss_mib(),
        "final_means": [ours_layout(jax.tree.map(lambda leaf, i=i: leaf[i], means)).tolist()
                        for i in range(len(seeds))],
        "final_returns": [float(f) for f in finals],
        "env_steps": [steps_of(a, e) for a, e in zip(at_mean, expected)],
        "dtype": str(jax.tree.leaves(means)[0].dtype),
    }


WORKERS = {"sigmascope": work_sigmascope, "evosax": work_evosax, "gymnasium": work_gymnasium}


def run_part(part, python, seeds, iterations, start, timeout):
    """One part in a fresh process of ``python`` (this script's ``--worker``), bounded by ``timeout``."""
    return run_worker(__file__, part, "--seed-list", ",".join(map(str, seeds)), "--iterations", str(iterations),
                      "--start", json.dumps(start), python=python, timeout=timeout)


def check_returns(runs, seeds):
    """Score every final mean on the same 100 episodes of jax:CartPole-v1; print the returns per
    method and return the disagreements with sigmascope (module docstring)."""
    jax = start_jax(x64=False)
    import numpy as np

    from sigmascope import landscapes

    landscape = landscapes.get("jax:CartPole-v1", {"hidden": [HIDDEN], "episodes": CHECK_EPISODES})
    # one policy per call of the fitness, all with the same key: every policy meets the same starts
    score = jax.jit(jax.vmap(landscape.fitness_fn, in_axes=(0, None)))
    scored = {part: np.asarray(score(np.asarray(results[0]["final_means"], np.float32), jax.random.key(CHECK_KEY)))
              for part, results in runs.items()}

    print(f"\nfinal returns (first repetition): each final mean's mean return over the same {CHECK_EPISODES} "
          "episodes of jax:CartPole-v1 | its own in-run return (one episode)")
    print(f"{'method':12s} {'seeds':>5s} {'median':>7s} {'min':>7s} {'max':>7s} {'tolerance':>9s}  "
          "per seed (scored | in-run)")
    ours = scored["sigmascope"]
    failures = []
    for part, values in scored.items():
        own = runs[part][0]["final_returns"]
        if part == "sigmascope":
            tolerance = "-"
        else:
            allowed = max(5.0, 4 * 1.25 * float(np.sqrt(ours.var() / len(ours) + values.var() / len(values))))
            gap = abs(float(np.median(values) - np.median(ours)))
            tolerance = f"{allowed:.3g}"
            if gap > allowed:
                failures.append(f"{part}: median final return {np.median(values):.1f} against sigmascope's "
                                f"{np.median(ours):.1f} (off by {gap:.3g} > {allowed:.3g})")
        print(f"{part:12s} {len(values):5d} {np.median(values):7.1f} {values.min():7.1f} {values.max():7.1f} "
              f"{tolerance:>9s}  {' '.join(f'{v:.1f}' for v in values)} | {' '.join(f'{v:.0f}' for v in own)}")
    print("env steps of the episodes per run (returns summed: 1 per step), median over runs, first repetition: "
          + ", ".join(f"{part} {statistics.median(runs[part][0]['env_steps']):,.0f}" for part in runs)
          + f" (at most {(POPULATION + 1) * EPISODE_STEPS:,} per iteration)")
    return failures


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=3, help="timings per part, each a fresh process (default 3)")
    parser.add_argument("--seeds", type=int, default=5, help="seeds 0..S-1 for sigmascope and evosax (default 5)")
    parser.add_argument("--iterations", type=int, default=200, help="ES iterations per run (default 200)")
    parser.add_argument("--gym-seeds", type=int, default=1, help="seeds of the gymnasium loop, its time scaled "
                        "to --seeds (default 1)")
    parser.add_argument("--peer-python", default=str(DEFAULT_PEER), help="interpreter of a virtualenv with evosax "
                        "and gymnax (default .venv-gymnax/bin/python); 'none' skips the evosax part")
    parser.add_argument("--timeout", type=float, default=1800, help="seconds a worker may take before it is "
                        "stopped (default 1800)")
    parser.add_argument("--quick", action="store_true", help="2 seeds, 20 iterations, 1 repetition: a smoke test")
    parser.add_argument("--worker", choices=PARTS, help=argparse.SUPPRESS)
    parser.add_argument("--start", help=argparse.SUPPRESS)
    parser.add_argument("--seed-list", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)

    if args.worker:
        seeds = [int(s) for s in args.seed_list.split(",")]
        print(json.dumps(WORKERS[args.worker](seeds, args.iterations, json.loads(args.start))))
        return

    if args.quick:
        args.seeds, args.iterations, args.repeats = 2, 20, 1
    seeds, gym_seeds = list(range(args.seeds)), list(range(args.gym_seeds))
    peer = None if args.peer_python.lower() == "none" else Path(args.peer_python)
    parts = list(PARTS)
    from importlib.metadata import version

    if peer is None:
        print("evosax + gymnax part skipped (--peer-python none)")
        parts.remove("evosax")
    elif not peer.exists():
        pins = " ".join(f"'{p}=={version(p)}'" for p in ("jax", "jaxlib", "evosax"))
        print(f"evosax + gymnax part SKIPPED: no interpreter at {args.peer_python}. Make one with\n"
              f"  python3.11 -m venv .venv-gymnax && .venv-gymnax/bin/pip install gymnax {pins}\n"
              "or give --peer-python PATH (or none).")
        parts.remove("evosax")

    from sigmascope import landscapes

    start = [float(v) for v in landscapes.get("jax:CartPole-v1", {"hidden": [HIDDEN]}).start]
    print(f"CartPole-v1 OpenAI-ES: policy 4-{HIDDEN}-2 ({len(start)} parameters, argmax of 2 outputs), "
          f"population {POPULATION}, sigma {SIGMA}, SGD {LEARNING_RATE}, {args.iterations} iterations, "
          f"seeds {seeds} (gymnasium loop: {gym_seeds}, scaled), {args.repeats} repetitions per part")
    print(f"versions here: jax {version('jax')}, evosax {version('evosax')}, gymnasium {version('gymnasium')}")
    if "evosax" in parts:
        code = ("from importlib.metadata import version as v; "
                "print(*(f'{p} {v(p)}' for p in ('jax', 'evosax', 'gymnax', 'gymnasium')), sep=', ')")
        probe = subprocess.run([str(peer), "-c", code],
                               capture_output=True, text=True, timeout=120, check=False)
        print(f"versions of {peer}: {probe.stdout.strip() or probe.stderr.strip()}")

    def one(part):
        python = peer if part == "evosax" else sys.executable
        return run_part(part, python, gym_seeds if part == "gymnasium" else seeds, args.iterations, start,
                        args.timeout)

    runs = take_turns(tuple(parts), args.repeats, one)
    scale = {part: len(seeds) / len(gym_seeds) if part == "gymnasium" else 1.0 for part in parts}
    failures = check_returns(runs, seeds)

    def med(part, pick):
        return statistics.median(pick(r) for r in runs[part])

    print(f"\n{'part':12s} {'median s':>9s} {'min s':>7s} {'max s':>7s} {'compile s':>10s} "
          f"{'scaled to ' + str(len(seeds)) + ' seeds':>18s} {'peak MiB':>9s} {'startup s':>9s}")
    for part in parts:
        times = [r["seconds"] for r in runs[part]]
        print(f"{part:12s} {statistics.median(times):9.2f} {min(times):7.2f} {max(times):7.2f} "
              f"{med(part, lambda r: r['compile']):10.2f} {statistics.median(times) * scale[part]:18.2f} "
              f"{med(part, lambda r: r['peak']):9.0f} {med(part, lambda r: r['startup']):9.2f}")
    ours = med("sigmascope", lambda r: r["seconds"])
    compile_share = med("sigmascope", lambda r: r["compile"])
    print(f"\nsigmascope: {ours:.2f} s, of which compilation {compile_share:.2f} s "
          f"({100 * compile_share / ours:.0f} %); without it {ours - compile_share:.2f} s")
    print("ratio of medians, other / sigmascope (how many times faster sigmascope is), compilation included:")
    for part in parts[1:]:
        ratio = med(part, lambda r: r["seconds"]) * scale[part] / ours
        warm = (med(part, lambda r: r["seconds"] - r["compile"]) * scale[part]
                / med("sigmascope", lambda r: r["seconds"] - r["compile"]))
        each = [o["seconds"] * scale[part] / s["seconds"] for o, s in zip(runs[part], runs["sigmascope"])]
        verdict = "met" if ratio >= TARGETS[part] else "NOT met"
        print(f"  {part}: {ratio:.2f}x (target >= {TARGETS[part]:g}x: {verdict}); without compilation {warm:.2f}x; "
              "per repetition " + ", ".join(f"{v:.2f}x" for v in each))
    if failures:
        print("\nfinal returns disagree:\n  " + "\n  ".join(failures))
        sys.exit(1)
    print("\nfinal returns: every method's median within the seeds' spread of sigmascope's")


if __name__ == "__main__":
    main()
