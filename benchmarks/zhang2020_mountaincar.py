"""Benchmark: why Zhang et al. 2020's MountainCarContinuous contrast (DGS-ES at 90 in about 50
iterations, ES and ASEBO near 0 after more than 3000) does not reproduce in ``reproduce zhang2020``.

    .venv/bin/python benchmarks/zhang2020_mountaincar.py long --method es --reading raw \\
        --iterations 3000 --seeds 0 1 2 3 4 --out es-raw.json
    .venv/bin/python benchmarks/zhang2020_mountaincar.py probe [--draws 32] --out probe.json

Both parts use the recipe's task, policy (2-16-1, tanh hidden, linear output clipped to [-1, 1]),
starts (``Policy.initial_uniform``: PyTorch's nn.Linear default) and methods
(``sigmascope.recipes.zhang2020``), in float64 as the command line runs them.

- ``long``: one method, one reading (``raw``: observations as gym gives them; ``scaled``: mapped
  onto [-1, 1]), every seed one fused call; per seed the mean policy's return every 100
  iterations, the first iteration at 90 or above, how many iterations had a return above 0 (an
  episode that reaches the goal scores 100 minus its action cost; one that does not, at most 0),
  and the final policy's mean return over the recipe's 20 episodes.
- ``probe``: what each method sees at its start, per seed and reading: the start's mean return
  and action, the action's sensitivity to the velocity over its episodes, and how many of the
  candidates each method evaluates around the start reach the goal: ES's and ASEBO's Gaussian
  perturbations (sigma 0.1) and DGS-ES's first iteration (Xi = I, every radius r = 1, the 7
  Gauss-Hermite nodes along each coordinate), plus isotropic perturbations at other sigmas.
"""

from __future__ import annotations

import argparse
import json
import time

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)

from sigmascope.optimizers import run_fused  # noqa: E402
from sigmascope.recipes import zhang2020  # noqa: E402

READINGS = {"raw": zhang2020.TASKS[2], "scaled": zhang2020.TASKS[3]}
METHODS = {method.slug: method for method in zhang2020.METHODS}
PROBE_EPISODES = 8  # episodes per candidate in ``probe`` (one evaluation key for all)


def first_at(curve: np.ndarray, threshold: float = 90.0):
    hits = np.nonzero(curve >= threshold)[0]
    return int(hits[0]) if hits.size else None


def long_run(method: str, reading: str, iterations: int, seeds: list[int]) -> dict:
    landscape = READINGS[reading].landscape()
    starts = [landscape.task.policy.initial_uniform(seed=s) for s in seeds]
    began = time.perf_counter()
    records = run_fused(METHODS[method].optimizer(), landscape, iterations, seeds=seeds, starts=starts)
    seconds = time.perf_counter() - began
    finals = zhang2020.final_returns(landscape, [r.final_mean for r in records])
    runs = []
    for record, final in zip(records, finals):
        curve = zhang2020.curve(record)
        runs.append({
            "seed": record.seed, "every_100": [float(v) for v in curve[::100]],
            "first_at_90": first_at(curve), "iterations_above_0": int(np.sum(curve > 0)),
            "max": float(np.max(curve)), "final_return": float(final),
            "final_output_weights_norm": float(np.linalg.norm(np.asarray(record.final_mean)[-17:])),
        })
    return {"method": method, "reading": reading, "iterations": iterations, "seeds": seeds,
            "seconds": round(seconds, 1), "runs": runs}


def successes(landscape, thetas, episodes: int = PROBE_EPISODES, seed: int = 7) -> np.ndarray:
    """Per candidate of ``thetas`` (N, n), the fraction of ``episodes`` episodes that reach the
    goal (return > 0: reaching it scores 100 minus an action cost below 99.9, missing it at
    most 0); every candidate's episodes from the same resets."""
    thetas = np.repeat(np.asarray(thetas), episodes, axis=0)
    returns = np.asarray(_returns(landscape)(thetas, jax.random.key(seed)))
    return (returns > 0).reshape(-1, episodes).mean(axis=1)


_COMPILED = {}


def _returns(landscape):
    if landscape.name not in _COMPILED:
        task = landscape.task
        _COMPILED[landscape.name] = jax.jit(lambda thetas, key: task.fitness(thetas, key))
    return _COMPILED[landscape.name]


def velocity_span(landscape, theta) -> dict:
    """Over a grid of the observation box: the mean over positions of how far the clipped action
    moves across the whole velocity range, and the mean over velocities of how far it moves across
    the whole position range."""
    task = landscape.task
    positions, velocities = np.linspace(-1.2, 0.6, 37), np.linspace(-0.07, 0.07, 29)
    grid = np.stack(np.meshgrid(positions, velocities, indexing="ij"), -1)  # (37, 29, 2)
    inputs = grid if task.scaling is None else task.scaling(grid)
    act = jax.vmap(jax.vmap(lambda o: task.actions(task.policy.act_jax(theta, o))[0]))
    actions = np.asarray(act(inputs))
    return {"across_velocity": float(np.mean(np.ptp(actions, axis=1))),
            "across_position": float(np.mean(np.ptp(actions, axis=0))),
            "mean_abs_action": float(np.mean(np.abs(actions)))}


def dgs_first_candidates(theta, order: int = 7, radius: float = 1.0) -> np.ndarray:
    """DGS-ES's first iteration's candidates (Xi = I, every sigma_i = r): theta + sqrt(2) r v_m e_i,
    coordinate-major ((n * M), n)."""
    nodes, _ = np.polynomial.hermite.hermgauss(order)
    n = len(theta)
    steps = np.sqrt(2) * radius * nodes
    return (np.asarray(theta)[None, None] + np.eye(n)[:, None, :] * steps[None, :, None]).reshape(n * order, n)


def groups(policy) -> dict[str, np.ndarray]:
    """Parameter indices of the 2-16-1 policy by role (layout: W1 (16, 2) row-major, b1, W2, b2)."""
    hidden = policy.sizes[1]
    index = np.arange(policy.size)
    return {"position weights": index[0:2 * hidden:2], "velocity weights": index[1:2 * hidden:2],
            "hidden biases": index[2 * hidden:3 * hidden], "output weights": index[3 * hidden:4 * hidden],
            "output bias": index[4 * hidden:]}


LINE_STEPS = (0.1, 0.3, 1.0, 3.0, 10.0, 30.0, 100.0)


def velocity_line(landscape, theta) -> dict:
    """How far the start must move to reach the goal along the one direction that feeds the
    velocity coherently into the action: unit vector u on the velocity weights, u_j proportional
    to the sign of hidden unit j's output weight (a push along +u makes the action follow the
    velocity). Per step length t of ``LINE_STEPS``, the fraction of episodes of theta + t u
    that reach the goal."""
    index = groups(landscape.task.policy)
    u = np.zeros(len(theta))
    u[index["velocity weights"]] = np.sign(np.asarray(theta)[index["output weights"]])
    u /= np.linalg.norm(u)
    found = successes(landscape, np.stack([theta + t * u for t in LINE_STEPS]))
    return {str(t): float(f) for t, f in zip(LINE_STEPS, found)}


def probe_start(landscape, theta, seed: int, draws: int) -> dict:
    """One start: its own success and action, the fraction of Gaussian perturbations (per sigma)
    and of DGS-ES's first candidates that reach the goal, the latter per parameter group."""
    rng = np.random.default_rng(1000 + seed)
    noise = rng.standard_normal((draws, len(theta)))
    row = {"seed": seed, "start_success": float(successes(landscape, theta[None])[0]),
           "start_return": float(zhang2020.final_returns(landscape, [theta], episodes=PROBE_EPISODES)[0]),
           **velocity_span(landscape, theta)}
    row["gaussian_success"] = {str(s): float(successes(landscape, theta + s * noise).mean())
                               for s in (0.1, 0.3, 1.0, 3.0)}
    row["velocity_line"] = velocity_line(landscape, theta)
    dgs = successes(landscape, dgs_first_candidates(theta)).reshape(len(theta), -1)
    row["dgs_first_success"] = float(dgs.mean())
    by_group = groups(landscape.task.policy)
    row["dgs_first_by_group"] = {name: float(dgs[index].mean()) for name, index in by_group.items()}
    return row


def probe_all(seeds=(0, 1, 2, 3, 4), draws: int = 32) -> dict:
    """``probe_start`` for every seed on both readings."""
    found = {}
    for reading, task in READINGS.items():
        landscape = task.landscape()
        found[reading] = [probe_start(landscape, landscape.task.policy.initial_uniform(seed=s), s, draws)
                          for s in seeds]
    return {"episodes_per_candidate": PROBE_EPISODES, "gaussian_draws": draws, "readings": found}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="part", required=True)
    long = sub.add_parser("long")
    long.add_argument("--method", choices=sorted(METHODS), required=True)
    long.add_argument("--reading", choices=sorted(READINGS), default="raw")
    long.add_argument("--iterations", type=int, default=3000)
    long.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    long.add_argument("--out")
    probe = sub.add_parser("probe")
    probe.add_argument("--draws", type=int, default=32, help="Gaussian perturbations per start and sigma")
    probe.add_argument("--out")
    args = parser.parse_args()
    if args.part == "long":
        result = long_run(args.method, args.reading, args.iterations, args.seeds)
    else:
        result = probe_all(draws=args.draws)
    text = json.dumps(result, indent=1)
    print(text)
    if args.out:
        with open(args.out, "w") as handle:
            handle.write(text)


if __name__ == "__main__":
    main()
