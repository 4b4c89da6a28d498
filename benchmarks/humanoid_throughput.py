"""Benchmark: Humanoid-v5 closed-loop population episodes, in env steps per second.

    .venv/bin/python benchmarks/humanoid_throughput.py [--repeats N] [--policies P] [--quick]

The same P linear policies (348 -> 17, weights N(0, 0.001^2): actions mostly inside the +-0.4
range, episodes of a few dozen steps until the humanoid falls) and the same reset seeds, run
three ways, each timed in its own fresh process:

- **sigmascope**: ``HumanoidTask(policy, threads=2).episodes(thetas, seeds)``: all episodes at
  once, actions batched, physics stepped in 2 threads;
- **gymnasium**: ``gymnasium.make("Humanoid-v5")`` stepped in one process, one episode after the
  other, as most ES code drives it (``reset(seed=...)``, then ``step`` until terminated or
  truncated);
- **AsyncVectorEnv**: gymnasium's ``AsyncVectorEnv`` with 2 worker processes; each worker runs
  half of the policies one after the other (automatic resets off; a finished sub-environment is
  reset with the next policy's seed through gymnasium's reset mask).

Env steps per second = the env steps of all episodes / the wall time of the loop (the
environments' construction is outside the clock; for AsyncVectorEnv the worker start is
too). Every part must give the same episode lengths, and sigmascope and gymnasium the same
returns (to 1e-6): the script fails otherwise.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time

from harness import peak_rss_mib, run_worker, take_turns

PARTS = ("sigmascope", "gymnasium", "async")
TARGETS = {"gymnasium": 1.8, "async": 4.0}  # sigmascope's steps/s over theirs, at least


def policies(count):
    import numpy as np

    from sigmascope.landscapes.mujoco import Policy
    from sigmascope.landscapes.mujoco.humanoid import ACTIONS, OBSERVATIONS

    policy = Policy.linear(OBSERVATIONS, ACTIONS)
    return policy, 0.001 * np.random.default_rng(42).standard_normal((count, policy.size)), list(range(count))


def work_sigmascope(count):
    from sigmascope.landscapes.mujoco.humanoid import HumanoidTask

    policy, thetas, seeds = policies(count)
    task = HumanoidTask(policy, threads=2)
    began = time.perf_counter()
    result = task.episodes(thetas, seeds)
    seconds = time.perf_counter() - began
    return {"seconds": seconds, "lengths": result.lengths.tolist(), "returns": result.returns.tolist(),
            "peak": peak_rss_mib()}


def work_gymnasium(count):
    import gymnasium

    policy, thetas, seeds = policies(count)
    env = gymnasium.make("Humanoid-v5")
    lengths, returns = [], []
    began = time.perf_counter()
    for theta, seed in zip(thetas, seeds):
        unpacked = policy.unpack(theta[None])
        observation, _ = env.reset(seed=seed)
        total, steps, done = 0.0, 0, False
        while not done:
            observation, reward, terminated, truncated, _ = env.step(policy.act(unpacked, observation[None])[0])
            total, steps, done = total + reward, steps + 1, terminated or truncated
        lengths.append(steps)
        returns.append(total)
    seconds = time.perf_counter() - began
    env.close()
    return {"seconds": seconds, "lengths": lengths, "returns": returns, "peak": peak_rss_mib()}


def work_async(count):
    import gymnasium
    import numpy as np
    from gymnasium.vector import AutoresetMode

    policy, thetas, seeds = policies(count)
    workers = 2
    # Automatic resets off: a finished sub-environment is reset explicitly, with the seed of
    # the next policy it runs (gymnasium 1.x's reset mask).
    envs = gymnasium.vector.AsyncVectorEnv([lambda: gymnasium.make("Humanoid-v5") for _ in range(workers)],
                                           autoreset_mode=AutoresetMode.DISABLED)
    queues = [list(range(k, count, workers)) for k in range(workers)]  # the policies each worker runs
    lengths, returns = np.zeros(count, dtype=int), np.zeros(count)
    began = time.perf_counter()
    current = [queue.pop(0) for queue in queues]
    observations, _ = envs.reset(seed=[seeds[i] for i in current])
    while any(i is not None for i in current):
        actions = np.zeros((workers, envs.single_action_space.shape[0]))
        for w, i in enumerate(current):
            if i is not None:
                actions[w] = policy.act(policy.unpack(thetas[i][None]), observations[w][None])[0]
        observations, rewards, terminated, truncated, _ = envs.step(actions)
        finished = np.zeros(workers, bool)
        for w, i in enumerate(current):
            if i is None:
                continue
            lengths[i] += 1
            returns[i] += rewards[w]
            if terminated[w] or truncated[w]:
                current[w] = queues[w].pop(0) if queues[w] else None
                finished[w] = current[w] is not None
        if finished.any():
            fresh, _ = envs.reset(seed=[seeds[i] if f else None for i, f in zip(current, finished)],
                                  options={"reset_mask": finished})
            observations = np.where(finished[:, None], fresh, observations)
    seconds = time.perf_counter() - began
    envs.close()
    return {"seconds": seconds, "lengths": lengths.tolist(), "returns": returns.tolist(), "peak": peak_rss_mib()}


WORKERS = {"sigmascope": work_sigmascope, "gymnasium": work_gymnasium, "async": work_async}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--policies", type=int, default=200)
    parser.add_argument("--quick", action="store_true", help="20 policies, 1 repetition")
    parser.add_argument("--worker", choices=PARTS, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        print(json.dumps(WORKERS[args.worker](args.policies)))
        return
    count, repeats = (20, 1) if args.quick else (args.policies, args.repeats)
    runs = take_turns(PARTS, repeats, lambda part: run_worker(__file__, part, "--policies", str(count)),
                      note=lambda result: f", {sum(result['lengths'])} env steps")

    import numpy as np

    first = {part: results[0] for part, results in runs.items()}
    failures = [f"{part}: episode lengths differ from sigmascope's" for part in PARTS[1:]
                if first[part]["lengths"] != first["sigmascope"]["lengths"]]
    if not np.allclose(first["gymnasium"]["returns"], first["sigmascope"]["returns"], rtol=1e-6):
        failures.append("gymnasium's returns differ from sigmascope's")
    steps = sum(first["sigmascope"]["lengths"])
    rate = {part: statistics.median(steps / r["seconds"] for r in runs[part]) for part in PARTS}
    print(f"\n{count} policies, {steps} env steps per part (medians of {repeats} fresh processes):")
    for part in PARTS:
        print(f"  {part:12s} {rate[part]:8.0f} env steps/s   "
              f"peak RSS {statistics.median(r['peak'] for r in runs[part]):.0f} MiB")
    for part, target in TARGETS.items():
        ratio = rate["sigmascope"] / rate[part]
        each = ", ".join(f"{(steps / s['seconds']) / (steps / o['seconds']):.2f}"
                         for s, o in zip(runs["sigmascope"], runs[part]))
        print(f"  sigmascope / {part}: {ratio:.2f}x (target >= {target:g}x: {'met' if ratio >= target else 'NOT met'}; "
              f"per repetition {each})")
    if failures:
        print("\n" + "\n".join(failures))
        sys.exit(1)
    print("\nepisode lengths agree across the three; returns agree with gymnasium's to 1e-6")


if __name__ == "__main__":
    main()
