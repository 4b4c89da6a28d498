"""Benchmark: the policy-gradient rollouts on the humanoid, in environment steps per second:
sigmascope's collector over the humanoid task's own episode batch against a plain loop over
gymnasium's Humanoid-v5.

    .venv/bin/python benchmarks/humanoid_rollouts.py [--repeats N] [--collections C] [--quick]

What is collected (every part the same): C batches of 1024 transitions, 8 environments x 128
steps, as TRPO collects them (``TRPOSettings().timesteps_per_batch``), on ``humanoid-200``
(Humanoid-v5, 200-step episodes) under the linear policy at theta = 0 with log_std 0, so every
action is Gaussian noise N(0, 1) clipped to +-0.4, as at the start of a TRPO run (the humanoid
falls within a few dozen steps: many resets). Observations are normalized with the landscape's
starting statistics. Parts, each in a fresh process, ``--repeats`` times in rotated order:

- ``sigmascope``: ``SteppedRollouts`` (``optimizers.policy_gradient``) of the humanoid task: the
  8 slots of its ``episode_slots`` (``HumanoidSlots``), one MjData each, stepped by the task's 2
  threads;
- ``sigmascope-1``: the same with one thread (``SIGMASCOPE_THREADS=1``);
- ``loop``: written here: 8 ``gymnasium.make("Humanoid-v5", max_episode_steps=200)`` envs
  stepped one after another in a Python loop, the same numpy policy, noise, clip, normalization
  and log-probabilities, an env reset when its episode ends.

The loop draws the same noise (``numpy.random.default_rng`` from the same key) and resets from
the same seeds (``gym_env.episode_seeds``), so every part must end the same episodes with the
same returns (to 1e-6); the script fails otherwise. Rate = 1024 C / the loop's wall time (the
environments' construction outside the clock). The target printed is information, not a check.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import time

from harness import peak_rss_mib, run_worker, take_turns

PARTS = ("sigmascope", "sigmascope-1", "loop")
ENVIRONMENTS, STEPS, EPISODE_STEPS = 8, 128, 200
HALF_LOG_TAU = 0.5 * math.log(2 * math.pi)
TARGET = 1.5  # sigmascope's steps/s over the loop's (information)


def _setup():
    import jax
    import numpy as np

    from sigmascope import landscapes

    landscape = landscapes.get("humanoid-200")
    key = jax.random.key(0)
    theta = np.zeros(landscape.dimension)
    return jax, np, landscape, key, theta


def _summary(ended_returns, seconds, collections):
    return {"seconds": seconds, "steps": ENVIRONMENTS * STEPS * collections, "returns": ended_returns,
            "peak": peak_rss_mib()}


def work_sigmascope(collections):
    jax, np, landscape, key, theta = _setup()
    from sigmascope.optimizers.policy_gradient.stepped_rollouts import SteppedRollouts

    rollouts = SteppedRollouts(landscape.task, ENVIRONMENTS)
    params = {"theta": theta, "log_std": np.zeros(rollouts.action_size)}
    environments = rollouts.start(key)
    returns, seconds = [], 0.0
    for c in range(collections):
        collect_key = jax.random.fold_in(key, c)
        began = time.perf_counter()
        environments, trajectory = rollouts.collect(params, environments, collect_key, STEPS)
        seconds += time.perf_counter() - began
        ended = np.asarray(trajectory.episode_returns).T  # environment by environment, in time order
        returns += [float(r) for row in ended for r in row if np.isfinite(r)]
    return _summary(sorted(returns), seconds, collections)


def work_loop(collections):
    jax, np, landscape, key, theta = _setup()
    import gymnasium

    from sigmascope.landscapes.gym_env import episode_seeds
    from sigmascope.landscapes.mujoco.policy import normalize

    policy = landscape.task.task.policy
    statistics_now = landscape.task.normalizer.frozen()
    low, high = -0.4, 0.4
    envs = [gymnasium.make("Humanoid-v5", max_episode_steps=EPISODE_STEPS) for _ in range(ENVIRONMENTS)]
    seeds = iter(episode_seeds(key, 2**20)[:-1].tolist())
    unpacked = policy.unpack(np.repeat(theta[None], ENVIRONMENTS, 0))
    log_std = np.zeros(policy.sizes[1])
    observations = np.stack([env.reset(seed=next(seeds))[0] for env in envs])
    totals = np.zeros(ENVIRONMENTS)
    returns, seconds = [], 0.0
    for c in range(collections):
        rng = np.random.default_rng(np.asarray(jax.random.key_data(jax.random.fold_in(key, c))).tolist())
        ended_here, log_probs = [[] for _ in envs], []  # the log-probabilities, kept as a collector keeps them
        began = time.perf_counter()
        for _ in range(STEPS):
            outputs = policy.act(unpacked, normalize(observations, *statistics_now))
            noise = rng.standard_normal(outputs.shape)
            actions = outputs + np.exp(log_std) * noise
            log_probs.append(-0.5 * (noise ** 2).sum(axis=1) - log_std.sum() - outputs.shape[1] * HALF_LOG_TAU)
            for n, env in enumerate(envs):
                observation, reward, terminated, truncated, _ = env.step(np.clip(actions[n], low, high))
                totals[n] += reward
                if terminated or truncated:
                    ended_here[n].append(totals[n])
                    totals[n] = 0.0
                    observation, _ = env.reset(seed=next(seeds))
                observations[n] = observation
        seconds += time.perf_counter() - began
        returns += [float(r) for row in ended_here for r in row]
    return _summary(sorted(returns), seconds, collections)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--collections", type=int, default=10)
    parser.add_argument("--quick", action="store_true", help="one repetition of 2 collections")
    parser.add_argument("--worker", help=argparse.SUPPRESS)
    parser.add_argument("arguments", nargs="*", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        collections = int(args.arguments[0])
        work = work_loop if args.worker == "loop" else work_sigmascope
        print(json.dumps(work(collections)))
        return
    repeats, collections = (1, 2) if args.quick else (args.repeats, args.collections)

    def run_part(part):
        if part == "sigmascope-1":
            os.environ["SIGMASCOPE_THREADS"] = "1"
        try:
            return run_worker(__file__, part, str(collections))
        finally:
            os.environ.pop("SIGMASCOPE_THREADS", None)

    print(f"humanoid-200 rollouts: {collections} collections of {ENVIRONMENTS} x {STEPS} transitions, "
          f"{repeats} repetition(s)")
    runs = take_turns(PARTS, repeats, run_part)
    reference = runs["loop"][0]["returns"]
    for part in PARTS:
        for result in runs[part]:
            if len(result["returns"]) != len(reference) or any(abs(a - b) > 1e-6 * max(1, abs(b))
                                                                 for a, b in zip(result["returns"], reference)):
                raise SystemExit(f"{part} ended other episodes than the loop: the parts are not the same work")
    rate = {part: statistics.median(r["steps"] / r["seconds"] for r in runs[part]) for part in PARTS}
    print(f"\n  every part ended the same {len(reference)} episodes with the same returns")
    for part in PARTS:
        print(f"  {part:13s} {rate[part]:9,.0f} env steps/s (median)  "
              f"peak {statistics.median(r['peak'] for r in runs[part]):.0f} MiB")
    for part in ("sigmascope", "sigmascope-1"):
        ratios = " ".join(f"{r['steps'] / r['seconds'] / (runs['loop'][i]['steps'] / runs['loop'][i]['seconds']):.2f}"
                          for i, r in enumerate(runs[part]))
        print(f"  {part} over the loop: {rate[part] / rate['loop']:.2f}x (per repetition: {ratios})")
    print(f"  target (information): sigmascope >= {TARGET:g}x the loop")


if __name__ == "__main__":
    main()
