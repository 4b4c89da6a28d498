"""Benchmark: a dynamics sweep of one humanoid policy, sigmascope's batch against a plain loop.

    .venv/bin/python benchmarks/dynamics_sweep.py [--repeats N] [--quick]

The study ``sigmascope robustness --dynamics`` makes of one policy on ``humanoid-200``
(Humanoid-v5 cut to 200 steps, linear policy, no observation normalization here so that the
peer needs none): 5 factors (mass 0.7:1.3, friction 0.5:1.5, damping 0.5:1.5, gain 0.7:1.3,
push 0:50 N s), 9 points, 10 episodes per point, plus 10 nominal and 90 randomized episodes:
550 episodes. Two parts, each timed in its own fresh process, the order rotated:

- **sigmascope**: ``robustness.dynamics.dynamics_studies``: all 550 episodes as one batch (per
  episode a copy of the MjModel with its factors, actions batched, physics in 2 threads);
- **gymnasium**: ``gymnasium.make("Humanoid-v5")`` with a 200-step limit, one episode after the
  other, the model's fields edited before each episode and restored after (what a user writes
  without us), the noise and pushes drawn as the documented contract says.

The weights are N(0, 0.001^2), as in humanoid_throughput.py: episodes of a few dozen steps
until the humanoid falls. Both parts must give the same returns (to 1e-6): the script fails
otherwise.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time

from harness import peak_rss_mib, run_worker, take_turns

PARTS = ("sigmascope", "gymnasium")
TARGET = 2.0  # sigmascope's episodes/s over the plain loop's, at least
FACTORS = {"mass": (0.7, 1.3), "friction": (0.5, 1.5), "damping": (0.5, 1.5), "gain": (0.7, 1.3), "push": (0.0, 50.0)}
STEPS = 200


def setting(points, episodes):
    import numpy as np

    from sigmascope.landscapes.mujoco import humanoid

    landscape = humanoid.make(episode_steps=STEPS, name="humanoid-200", normalize_observations=False, threads=2)
    theta = 0.001 * np.random.default_rng(42).standard_normal(landscape.dimension)
    return landscape, theta


def work_sigmascope(points, episodes):
    from sigmascope.robustness.dynamics import dynamics_studies, study_plan

    landscape, theta = setting(points, episodes)
    began = time.perf_counter()
    study = dynamics_studies(landscape, [theta], FACTORS, points, episodes, seed=0)[0]
    seconds = time.perf_counter() - began
    plan = study_plan(FACTORS, points, episodes, 0)
    returns = [*study.nominal_returns, *(r for _, sweep in study.sweeps.values() for r in sweep.ravel()),
               *study.randomized]
    return {"seconds": seconds, "episodes": plan.size, "returns": [float(r) for r in returns], "peak": peak_rss_mib()}


def work_gymnasium(points, episodes):
    import gymnasium
    import mujoco
    import numpy as np

    from sigmascope.landscapes.mujoco.dynamics import WORLD_STREAM, push_steps
    from sigmascope.robustness.dynamics import study_plan

    landscape, theta = setting(points, episodes)
    policy = landscape.task.policy
    plan = study_plan(FACTORS, points, episodes, 0)
    env = gymnasium.make("Humanoid-v5", max_episode_steps=STEPS)
    model = env.unwrapped.model
    fields = {name: getattr(model, name).copy() for name in
              ("body_mass", "body_inertia", "geom_friction", "dof_frictionloss", "dof_damping", "actuator_gear")}
    pushes = set(push_steps(env.unwrapped.dt, STEPS).tolist())
    unpacked, returns = policy.unpack(theta[None]), []
    began = time.perf_counter()
    for world, seed in zip(plan.worlds, plan.seeds):
        model.body_mass[:] = fields["body_mass"] * world.mass
        model.body_inertia[:] = fields["body_inertia"] * world.mass
        model.geom_friction[:] = fields["geom_friction"] * world.friction
        model.dof_frictionloss[:] = fields["dof_frictionloss"] * world.friction
        model.dof_damping[:] = fields["dof_damping"] * world.damping
        model.actuator_gear[:] = fields["actuator_gear"] * world.gain
        mujoco.mj_setConst(model, env.unwrapped.data)
        rng, data = np.random.default_rng((WORLD_STREAM, seed)), env.unwrapped.data
        observation, _ = env.reset(seed=seed)
        total = 0.0
        for t in range(STEPS):
            data.xfrc_applied[1, :3] = 0.0
            if world.push and t in pushes:
                angle = rng.uniform(0, 2 * np.pi)
                force = world.push / env.unwrapped.dt
                data.xfrc_applied[1, :2] = force * np.cos(angle), force * np.sin(angle)
            observation, reward, terminated, truncated, _ = env.step(policy.act(unpacked, observation[None])[0])
            total += reward
            if terminated or truncated:
                break
        data.xfrc_applied[1, :3] = 0.0
        returns.append(total)
    seconds = time.perf_counter() - began
    env.close()
    return {"seconds": seconds, "episodes": len(returns), "returns": returns, "peak": peak_rss_mib()}


WORKERS = {"sigmascope": work_sigmascope, "gymnasium": work_gymnasium}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--quick", action="store_true", help="3 points x 2 episodes, 1 repetition")
    parser.add_argument("--points", type=int, default=9, help=argparse.SUPPRESS)
    parser.add_argument("--episodes", type=int, default=10, help=argparse.SUPPRESS)
    parser.add_argument("--worker", choices=PARTS, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        print(json.dumps(WORKERS[args.worker](args.points, args.episodes)))
        return
    points, episodes, repeats = (3, 2, 1) if args.quick else (args.points, args.episodes, args.repeats)
    runs = take_turns(PARTS, repeats, lambda part: run_worker(__file__, part, "--points", str(points),
                                                              "--episodes", str(episodes)))
    import numpy as np

    ours, theirs = runs["sigmascope"][0], runs["gymnasium"][0]
    rate = {part: statistics.median(r["episodes"] / r["seconds"] for r in runs[part]) for part in PARTS}
    print(f"\n{ours['episodes']} episodes per part ({len(FACTORS)} factors x {points} points x {episodes} episodes, "
          f"nominal and randomized; medians of {repeats} fresh processes):")
    for part in PARTS:
        print(f"  {part:12s} {rate[part]:8.1f} episodes/s   peak RSS "
              f"{statistics.median(r['peak'] for r in runs[part]):.0f} MiB")
    ratio = rate["sigmascope"] / rate["gymnasium"]
    each = ", ".join(f"{t['seconds'] / s['seconds']:.2f}" for s, t in zip(runs["sigmascope"], runs["gymnasium"]))
    print(f"  sigmascope / gymnasium: {ratio:.2f}x (target >= {TARGET:g}x: {'met' if ratio >= TARGET else 'NOT met'}; "
          f"per repetition {each})")
    if ours["episodes"] != theirs["episodes"] or not np.allclose(ours["returns"], theirs["returns"], rtol=1e-6):
        sys.exit("the plain loop's returns differ from sigmascope's")
    print("returns agree with the plain gymnasium loop to 1e-6, episode for episode")


if __name__ == "__main__":
    main()
