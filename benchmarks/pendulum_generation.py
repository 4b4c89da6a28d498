"""Benchmark: one generation of the MuJoCo pendulum, 40 policies x 500 steps, MLP 64-64.

    .venv/bin/python benchmarks/pendulum_generation.py [--repeats N]

Target (the MuJoCo issue): a generation under 50 ms. In one process, after one warm-up
generation, the median of ``--repeats`` generations of:

- **sigmascope**: ``PendulumRig().episodes(thetas)``, the registered task's episodes: float32
  policy arithmetic, all 40 episodes advanced by one call of MuJoCo's ``rollout`` per step;
- **its parts**: the same 500 batched policy evaluations alone, and the same 500 ``rollout``
  calls alone (constant current), so the report says where the time goes;
- **the peer**: the plain way, one ``MjData`` per episode stepped by ``mj_step`` from a Python
  loop, with the same batched float32 policy: the costs must agree with sigmascope's (1e-6).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import numpy as np

TARGET_MS = 50.0


def plain_generation(rig, thetas):
    """The peer: a Python loop over episodes and steps, one MjData each."""
    import mujoco

    from sigmascope.landscapes.mujoco.pendulum import HISTORY, OBSERVED_OFFSET

    count, params = len(thetas), rig.rig
    datas = [mujoco.MjData(rig.model) for _ in range(count)]
    unpacked = rig.policy.unpack(thetas)
    history = np.zeros((count, 2 * HISTORY))
    history[:, 0::2] = OBSERVED_OFFSET
    cost, phi, velocity = np.zeros(count), np.zeros(count), np.zeros(count)
    for _ in range(params.steps):
        command = np.clip(rig.policy.act(unpacked, history)[:, 0], -params.current_limit, params.current_limit)
        for i, data in enumerate(datas):
            data.ctrl[0] = command[i]
            mujoco.mj_step(rig.model, data)
            phi[i], velocity[i] = data.qpos[0], data.qvel[0]
        cost += (0.5 * params.inertia * velocity**2 - params.mgl * np.cos(phi)) ** 2
        history[:, 2:] = history[:, :-2]
        history[:, 0], history[:, 1] = phi + OBSERVED_OFFSET, velocity
    return cost


def timed(function, repeats):
    function()  # warm-up
    times = []
    for _ in range(repeats):
        began = time.perf_counter()
        function()
        times.append(1e3 * (time.perf_counter() - began))
    return statistics.median(times), min(times), max(times)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=15)
    args = parser.parse_args(argv)

    import mujoco
    from mujoco import rollout

    from sigmascope.landscapes.mujoco import pendulum

    rig = pendulum.PendulumRig()
    thetas = np.stack([rig.policy.initial(seed=k) for k in range(40)])
    thetas[:, -65:] *= 100  # policies that move from the first step
    ours, plain = rig.episodes(thetas)["cost"], plain_generation(rig, thetas)
    if not np.allclose(ours, plain, rtol=1e-6):
        sys.exit(f"the plain loop disagrees with sigmascope: {np.max(np.abs(ours - plain) / plain):.2g} relative")

    unpacked = rig.policy.unpack(thetas)
    observations = np.zeros((40, 8))
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    scratch = mujoco.MjData(rig.model)
    state = np.zeros((40, mujoco.mj_stateSize(rig.model, spec)))
    out = np.zeros((40, 1, state.shape[1]))
    control = np.full((40, 1, 1), 0.5)

    def physics_only():
        for _ in range(500):
            rollout.rollout([rig.model] * 40, scratch, state, control, nstep=1, skip_checks=True, state=out,
                            sensordata=np.zeros((40, 1, 0)))

    rows = [
        ("sigmascope generation", timed(lambda: rig.episodes(thetas), args.repeats)),
        ("  its policy evaluations alone", timed(lambda: [rig.policy.act(unpacked, observations) for _ in range(500)],
                                                 args.repeats)),
        ("  its rollout calls alone", timed(physics_only, args.repeats)),
        ("plain loop, one MjData per episode", timed(lambda: plain_generation(rig, thetas), args.repeats)),
    ]
    print(f"pendulum generation, 40 policies x 500 steps, MLP 64-64 ({args.repeats} timings after a warm-up)")
    print(f"{'':38s} {'median ms':>10s} {'min':>7s} {'max':>7s}")
    for label, (median, low, high) in rows:
        print(f"{label:38s} {median:10.1f} {low:7.1f} {high:7.1f}")
    ours_ms, plain_ms = rows[0][1][0], rows[3][1][0]
    print(f"plain loop / sigmascope: {plain_ms / ours_ms:.2f}x; costs agree to 1e-6")
    print(f"target < {TARGET_MS:g} ms: {'met' if ours_ms < TARGET_MS else 'NOT met'}")


if __name__ == "__main__":
    main()
