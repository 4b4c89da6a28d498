"""Benchmark: TRPO (and PPO) on Pendulum-v1 with a 3-16-1 tanh policy: environment steps per second of
training, end to end, for sigmascope on ``jax:`` and ``gym:`` and for a plain numpy + gymnasium loop;
the time of one TRPO update compiled and not compiled; and the total cost of a ~30,000-step run.

    .venv/bin/python benchmarks/trpo_throughput.py [--repeats N] [--quick]

The task (every part): Pendulum-v1, 200-step episodes, the policy a tanh MLP 3-16-1 (81 parameters)
whose output y is the Gaussian's mean, torque clip(2 u, -2, 2) for the sampled u
(``landscapes.get("jax:Pendulum-v1", {"hidden": [16], "squash": False})`` or its ``gym:`` twin
with the same arguments), from ``landscape.task.policy.initial_uniform(seed=0)``, log_std 0.
TRPO with ``TRPOSettings()`` (OpenAI baselines' MuJoCo defaults: 1024 transitions per update
from 8 environments x 128 steps, CG 10 iterations, max KL 0.01, value net 3-32-32-1 fit by 5
epochs of Adam on minibatches of 64). Float64 everywhere (JAX's x64 on, as ``sigmascope run
--optimizer trpo`` runs it), JAX's persistent compilation cache off.

Parts, each run in a fresh process (``--worker``), ``--repeats`` times (default 3), in an order
rotated between repetitions; numbers are medians over repetitions, ratios are of medians (and
per repetition):

1. Steps per second of training, end to end. An iteration is what ``train`` does per update:
   one evaluation of the mean (deterministic) policy on one 200-step episode (the record's
   ``fitness``), collecting 1024 transitions, values and GAE, ``trpo_step``, ``fit_value``.
   Rate = 1024 / the median duration of iterations ``--warmup`` (default 2) and later: iteration
   0 compiles, iteration 1 compiles ``fit_value`` again (its Adam state goes from None to a
   state). The 200 steps of the mean's episode are in the time, not in the count.

   - ``jax``: ``train("trpo", jax:Pendulum-v1, --iterations, seed=0, start=...)``; durations
     from the record's ``wall_time`` (cumulative, so its differences).
   - ``gym``: the same on ``gym:Pendulum-v1`` (gymnasium's PendulumEnv stepped in numpy by
     ``stepped_rollouts.SteppedRollouts``).
   - ``loop``: the plain loop, written here: 8 ``gymnasium.make("Pendulum-v1")`` envs (with
     gymnasium's default wrappers: TimeLimit 200, order enforcing, env checker) stepped one
     after another in a Python loop, the policy a numpy forward pass of the same MLP, Gaussian
     noise from numpy's ``default_rng``, log-probabilities, the value net's forward pass and
     GAE (truncation bootstraps from V of the true next observation, as sigmascope's) in numpy,
     the mean's episode on a ninth env in numpy; the update calls sigmascope's compiled
     ``trpo_step`` and ``fit_value`` (the same functions the trainer calls) on the batch as
     JAX arrays. So the comparison isolates the rollout and bookkeeping machinery; part 2
     times the update on its own.

   Besides the end-to-end timing, each worker times the phases of further iterations
   (untimed as a whole): for ``jax`` and ``gym`` by driving the trainer's own steps
   (``trainer.Trainer``: the mean's ``score``, ``collect``, ``_batch``, ``_update``)
   with ``jax.block_until_ready`` after each; the loop times its own. JAX's compile events
   per phase are summed, after the warm-up.

2. One TRPO update (``trpo_step`` then ``fit_value``, Adam state given) on one fixed
   1024-transition batch (from ``JaxRollouts.collect`` at the start policy, GAE with a fresh
   value net), the same inputs every call:
   - ``jit``: as the trainer calls them (both are ``jax.jit``-ed), 3 warm-up calls, then
     ``--update-calls`` (default 100) calls timed one by one;
   - ``nojit``: the same calls inside ``jax.disable_jit()``: JAX runs them op by op (every
     primitive dispatched on its own; ``lax.while_loop``/``scan``/``cond`` as Python loops and
     branches), 1 warm-up call, then ``--nojit-calls`` (default 3). The results must agree with
     the jitted ones (printed).

3. The cost per method a user sees: the whole ``train("trpo", jax:Pendulum-v1, 30)`` and
   ``train("ppo", jax:Pendulum-v1, 15)`` call (PPOSettings(): 2048 transitions per update, 10
   epochs of 32 minibatches), compilation included: 30,720 env steps each.

Process start and imports are never timed. The printed targets are information, not checks.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import time

from harness import CompileClock, peak_rss_mib, run_worker, start_jax, take_turns

STARTED = time.perf_counter()  # in a worker: before any library is imported
SPEC, GYM_SPEC, ARGS, HIDDEN = "jax:Pendulum-v1", "gym:Pendulum-v1", {"hidden": [16], "squash": False}, 16
ENVIRONMENTS, STEPS = 8, 128  # 1024 transitions per TRPO update, as train() cuts them
BATCH = ENVIRONMENTS * STEPS
RATE_PARTS, UPDATE_PARTS, COST_PARTS = ("jax", "gym", "loop"), ("jit", "nojit"), ("trpo", "ppo")
PHASES = ("mean", "rollout", "advantages", "update")
TARGETS = {"jax over loop, rollouts": 10.0, "jit over nojit, update": 10.0}  # information only


def _landscape(spec):
    from sigmascope import landscapes

    return landscapes.get(spec, ARGS)


def _timed(function, *arguments):
    """(seconds, result) of ``function(*arguments)``, JAX's asynchronous results waited for."""
    import jax

    began = time.perf_counter()
    result = jax.block_until_ready(function(*arguments))
    return time.perf_counter() - began, result


def _result(seconds, **extra):
    return {"seconds": seconds, "peak": peak_rss_mib(), "imports": extra.pop("imports"), **extra}


# Part 1: steps per second of training ------------------------------------------------------------

def work_train(spec, iterations, warmup, start):
    """``train("trpo", spec, ...)`` end to end, then the phases of further iterations of a
    fresh trainer (module docstring, part 1)."""
    jax = start_jax(x64=True)
    import numpy as np

    from sigmascope.optimizers.policy_gradient import train as trainer_module

    landscape = _landscape(spec)
    start = np.asarray(start, float)
    imports = time.perf_counter() - STARTED
    clock = CompileClock(jax)
    clock.phase = "iteration 0"
    began = time.perf_counter()
    record = trainer_module.train("trpo", landscape, iterations, seed=0, start=start,
                                  progress=lambda done, total: setattr(clock, "phase", f"iteration {done}"))
    seconds = time.perf_counter() - began
    clock.phase = None
    wall = np.asarray(record.arrays["wall_time"], float)
    durations = np.diff(np.concatenate([[0.0], wall])).tolist()
    compile_per_iteration = [clock.seconds.get(f"iteration {t}", 0.0) for t in range(iterations)]
    steps = record.run["env_steps"]

    # The phases: the trainer's own steps, in the order of Trainer.iteration, each waited for.
    began_breakdown = time.perf_counter()
    from sigmascope.optimizers.policy_gradient.methods import TRPO
    from sigmascope.optimizers.policy_gradient.trainer import Trainer
    from sigmascope.optimizers.run_setup import run_keys

    optimizer_key, eval_key, _ = run_keys(0)  # the keys train() takes for seed 0
    trainer = Trainer(TRPO(), trainer_module.rollouts_for(landscape, ENVIRONMENTS), landscape,
                      jax.numpy.asarray(start), optimizer_key, eval_key)
    phases = {name: [] for name in PHASES}
    total = warmup + max(2, iterations - warmup)
    for t in range(total):
        label = "warm-up" if t < warmup else "measured"
        collect_key, update_key = jax.random.split(jax.random.fold_in(trainer.key, t))

        def mean(t=t):
            return trainer.score(t)  # as train() scores the mean (compiled where the landscape is JAX)

        def rollout(key=collect_key):
            trainer.environments, trajectory = trainer.collect(trainer.params, trainer.environments, key, STEPS)
            return trajectory

        def update(batch, key=update_key, t=t):
            trainer._update(batch, key, t, total)
            return trainer.params, trainer.value_params, trainer.opt_state

        clock.phase = f"{label} mean"
        seconds_mean, _ = _timed(mean)
        clock.phase = f"{label} rollout"
        seconds_rollout, trajectory = _timed(rollout)
        clock.phase = f"{label} advantages"
        seconds_advantages, batch = _timed(trainer._batch, trajectory)
        clock.phase = f"{label} update"
        seconds_update, _ = _timed(update, batch)
        clock.phase = None
        if t >= warmup:
            for name, value in zip(PHASES, (seconds_mean, seconds_rollout, seconds_advantages, seconds_update)):
                phases[name].append(value)
    breakdown = time.perf_counter() - began_breakdown
    return _result(seconds, imports=imports, durations=durations, compile=compile_per_iteration,
                   env_steps=steps[-1], steps_per_iteration=steps[0], final_fitness=float(record.final_fitness),
                   expected=np.asarray(record.arrays["expected_fitness"], float).tolist(),
                   phases={"breakdown": breakdown}, extra_phases=["breakdown"],
                   phase_seconds=phases, measured_iterations=total - warmup,
                   phase_compile={name: clock.seconds.get(f"measured {name}", 0.0) for name in PHASES})


def work_jax(iterations, warmup, start, calls):
    return work_train(SPEC, iterations, warmup, start)


def work_gym(iterations, warmup, start, calls):
    return work_train(GYM_SPEC, iterations, warmup, start)


def policy_outputs(theta, observations):
    """The 3-16-1 MLP's outputs y (B, 1) in jax.numpy (the loop's ``outputs_fn`` for trpo_step;
    layout of ``landscapes/mujoco/policy.py``: per layer W (out, in) row-major, then b)."""
    import jax.numpy as jnp

    w1, b1 = theta[:3 * HIDDEN].reshape(HIDDEN, 3), theta[3 * HIDDEN:4 * HIDDEN]
    w2, b2 = theta[4 * HIDDEN:5 * HIDDEN].reshape(1, HIDDEN), theta[5 * HIDDEN:5 * HIDDEN + 1]
    return jnp.tanh(observations @ w1.T + b1) @ w2.T + b2


def work_loop(iterations, warmup, start, calls):
    """The plain loop: numpy + gymnasium rollouts, numpy values and GAE, sigmascope's compiled
    trpo_step and fit_value (module docstring, part 1)."""
    jax = start_jax(x64=True)
    import gymnasium
    import jax.numpy as jnp
    import numpy as np

    from sigmascope.optimizers.policy_gradient import MLP, Batch, TRPOSettings, fit_value, trpo_step

    imports = time.perf_counter() - STARTED
    clock = CompileClock(jax)
    settings = TRPOSettings()
    began = time.perf_counter()
    value_net = MLP((3, *settings.hidden_sizes, 1))
    value_params, opt_state = value_net.init(jax.random.key(0), jnp.float64), None
    params = {"theta": jnp.asarray(start, jnp.float64), "log_std": jnp.zeros(1, jnp.float64)}
    envs = [gymnasium.make("Pendulum-v1") for _ in range(ENVIRONMENTS)]
    evaluator = gymnasium.make("Pendulum-v1")
    rng = np.random.default_rng(0)
    observations = np.stack([env.reset(seed=n)[0] for n, env in enumerate(envs)]).astype(float)
    elapsed, returns_so_far = np.zeros(ENVIRONMENTS, int), np.zeros(ENVIRONMENTS)
    half_log_two_pi = 0.5 * math.log(2 * math.pi)

    def mlp(layers, x):  # numpy forward pass, tanh on hidden layers
        for index, (weights, bias) in enumerate(layers):
            x = x @ weights.T + bias
            if index < len(layers) - 1:
                x = np.tanh(x)
        return x

    def unpack(flat, sizes):
        layers, offset = [], 0
        for fan_in, fan_out in zip(sizes[:-1], sizes[1:]):
            weights = flat[offset:offset + fan_in * fan_out].reshape(fan_out, fan_in)
            offset += fan_in * fan_out
            layers.append((weights, flat[offset:offset + fan_out]))
            offset += fan_out
        return layers

    durations, compile_per_iteration, expected = [], [], []
    phases = {name: [] for name in PHASES}
    for t in range(iterations):
        clock.phase = t
        iteration_began = time.perf_counter()
        theta, log_std = np.asarray(params["theta"]), np.asarray(params["log_std"])
        policy = unpack(theta, (3, HIDDEN, 1))

        # the mean's episode (the record's fitness in train)
        observation, _ = evaluator.reset(seed=10_000 + t)
        total, done = 0.0, False
        while not done:
            y = mlp(policy, observation.astype(float))
            observation, reward, terminated, truncated, _ = evaluator.step(np.clip(2.0 * y, -2.0, 2.0))
            total, done = total + float(reward), terminated or truncated
        after_mean = time.perf_counter()

        # 128 steps of 8 envs under the Gaussian policy
        shape = (STEPS, ENVIRONMENTS)
        seen, actions = np.empty((*shape, 3)), np.empty((*shape, 1))
        following, log_probs = np.empty((*shape, 3)), np.empty(shape)
        rewards, terminals, ends = np.empty(shape), np.zeros(shape, bool), np.zeros(shape, bool)
        ended_returns = []
        for step in range(STEPS):
            means = mlp(policy, observations)
            noise = rng.standard_normal(means.shape)
            sampled = means + np.exp(log_std) * noise
            seen[step], actions[step] = observations, sampled
            log_probs[step] = -0.5 * (noise ** 2).sum(axis=1) - log_std.sum() - half_log_two_pi
            for n, env in enumerate(envs):
                observation, reward, terminated, truncated, _ = env.step(np.clip(2.0 * sampled[n], -2.0, 2.0))
                following[step, n], rewards[step, n] = observation, reward
                terminals[step, n], ends[step, n] = terminated, terminated or truncated
                elapsed[n], returns_so_far[n] = elapsed[n] + 1, returns_so_far[n] + reward
                if ends[step, n]:
                    ended_returns.append(returns_so_far[n])
                    observation, _ = env.reset()
                    elapsed[n], returns_so_far[n] = 0, 0.0
                observations[n] = observation
        after_rollout = time.perf_counter()

        # values and GAE(gamma, lam), in numpy
        value_layers = unpack(np.asarray(value_params), value_net.sizes)
        values = mlp(value_layers, seen.reshape(BATCH, 3))[:, 0].reshape(shape)
        next_values = mlp(value_layers, following.reshape(BATCH, 3))[:, 0].reshape(shape)
        deltas = rewards + settings.gamma * next_values * (1.0 - terminals) - values
        advantages, running = np.empty(shape), np.zeros(ENVIRONMENTS)
        for step in reversed(range(STEPS)):
            running = deltas[step] + settings.gamma * settings.lam * (1.0 - ends[step]) * running
            advantages[step] = running
        targets = advantages + values
        batch = Batch(jnp.asarray(seen.reshape(BATCH, 3)), jnp.asarray(actions.reshape(BATCH, 1)),
                      jnp.asarray(log_probs.ravel()), jnp.asarray(advantages.ravel()), jnp.asarray(targets.ravel()))
        after_advantages = time.perf_counter()

        # the update: sigmascope's compiled trpo_step and fit_value
        params, _ = trpo_step(params, batch, policy_outputs, settings)
        value_params, opt_state, _ = fit_value(value_params, value_net.values, batch.observations, batch.returns,
                                               jax.random.fold_in(jax.random.key(1), t), settings, opt_state)
        jax.block_until_ready((params, value_params, opt_state))
        finished = time.perf_counter()

        clock.phase = None
        durations.append(finished - iteration_began)
        compile_per_iteration.append(clock.seconds.get(t, 0.0))
        expected.append(float(np.mean(ended_returns)) if ended_returns else float("nan"))
        if t >= warmup:
            for name, value in zip(PHASES, (after_mean - iteration_began, after_rollout - after_mean,
                                            after_advantages - after_rollout, finished - after_advantages)):
                phases[name].append(value)
    seconds = time.perf_counter() - began
    return _result(seconds, imports=imports, durations=durations, compile=compile_per_iteration,
                   env_steps=iterations * BATCH, steps_per_iteration=BATCH, final_fitness=total, expected=expected,
                   phase_seconds=phases, measured_iterations=iterations - warmup,
                   phase_compile={name: sum(compile_per_iteration[warmup:]) if name == "update" else 0.0
                                  for name in PHASES})


# Part 2: one update, compiled and not ------------------------------------------------------------

def fixed_batch(jax, start):
    """A 1024-transition batch of jax:Pendulum-v1 at the start policy, GAE with a fresh value net;
    the value parameters and an Adam state for fit_value."""
    import jax.numpy as jnp

    from sigmascope.optimizers.policy_gradient import MLP, Batch, TRPOSettings, gae, value_optimizer
    from sigmascope.optimizers.policy_gradient.rollouts import JaxRollouts

    settings = TRPOSettings()
    rollouts = JaxRollouts(_landscape(SPEC).task, ENVIRONMENTS)
    params = {"theta": jnp.asarray(start, jnp.float64), "log_std": jnp.zeros(1, jnp.float64)}
    _, trajectory = jax.jit(rollouts.collect, static_argnums=3)(params, rollouts.start(jax.random.key(1)),
                                                                  jax.random.key(2), STEPS)
    value_net = MLP((3, *settings.hidden_sizes, 1))
    value_params = value_net.init(jax.random.key(3), jnp.float64)
    observations = trajectory.observations.reshape(BATCH, 3)
    values = value_net.values(value_params, observations).reshape(STEPS, ENVIRONMENTS)
    next_values = value_net.values(value_params, trajectory.next_observations.reshape(BATCH, 3))
    advantages, returns = gae(trajectory.rewards, values, next_values.reshape(STEPS, ENVIRONMENTS),
                              trajectory.terminated, trajectory.ended, settings.gamma, settings.lam)
    batch = Batch(observations, trajectory.actions.reshape(BATCH, 1), trajectory.log_probs.ravel(),
                  advantages.ravel(), returns.ravel())
    return settings, rollouts, params, batch, value_net, value_params, value_optimizer(settings).init(value_params)


def work_update(jit, calls, start):
    jax = start_jax(x64=True)
    import contextlib

    import numpy as np

    from sigmascope.optimizers.policy_gradient import fit_value, trpo_step

    imports = time.perf_counter() - STARTED
    settings, rollouts, params, batch, value_net, value_params, opt_state = fixed_batch(jax, start)
    outputs, key = rollouts.outputs, jax.random.key(4)
    mode = contextlib.nullcontext() if jit else jax.disable_jit()
    policy_times, value_times = [], []
    began = time.perf_counter()
    with mode:
        for _call in range((3 if jit else 1) + calls):
            policy_seconds, (new_params, info) = _timed(trpo_step, params, batch, outputs, settings)
            value_seconds, (new_values, _, value_info) = _timed(fit_value, value_params, value_net.values,
                                                                batch.observations, batch.returns, key, settings,
                                                                opt_state)
            policy_times.append(policy_seconds)
            value_times.append(value_seconds)
    seconds = time.perf_counter() - began
    warm = 3 if jit else 1
    return _result(seconds, imports=imports, policy=policy_times[warm:], value=value_times[warm:],
                   first=policy_times[0] + value_times[0],
                   theta=np.asarray(new_params["theta"]).tolist(), values=np.asarray(new_values).tolist(),
                   kl=float(info["kl"]), fraction=float(info["step_fraction"]),
                   loss_after=float(value_info["loss_after"]))


def work_jit(iterations, warmup, start, calls):
    return work_update(True, calls, start)


def work_nojit(iterations, warmup, start, calls):
    return work_update(False, calls, start)


# Part 3: the cost per method ---------------------------------------------------------------------

def work_method(method, iterations, start):
    jax = start_jax(x64=True)
    import numpy as np

    from sigmascope.optimizers.policy_gradient.train import train

    landscape = _landscape(SPEC)
    imports = time.perf_counter() - STARTED
    clock = CompileClock(jax)
    clock.phase = "run"
    began = time.perf_counter()
    record = train(method, landscape, iterations, seed=0, start=np.asarray(start, float))
    seconds = time.perf_counter() - began
    clock.phase = None
    return _result(seconds, imports=imports, compile=clock.seconds.get("run", 0.0),
                   env_steps=record.run["env_steps"][-1], final_fitness=float(record.final_fitness),
                   first_fitness=float(record.fitness[0]))


def work_trpo(iterations, warmup, start, calls):
    return work_method("trpo", iterations, start)


def work_ppo(iterations, warmup, start, calls):
    return work_method("ppo", iterations, start)


WORKERS = {"jax": work_jax, "gym": work_gym, "loop": work_loop, "jit": work_jit, "nojit": work_nojit,
           "trpo": work_trpo, "ppo": work_ppo}


# The report -------------------------------------------------------------------------------------

def median(values):
    return statistics.median(values)


def rate_of(result, warmup):
    """Env steps per second of the iterations from ``warmup`` on: transitions / median duration."""
    return result["steps_per_iteration"] / median(result["durations"][warmup:])


def report_rates(runs, warmup):
    print(f"\n1. TRPO training, env steps per second (1024 transitions / median iteration from iteration {warmup} "
          "on), medians over repetitions")
    print(f"{'side':6s} {'steps/s':>8s} {'per rep':>24s} {'ms/iter':>8s} {'compile ms/iter':>15s} "
          f"{'iteration 0 s':>13s} {'iteration 1 s':>13s} {'peak MiB':>8s} {'startup s':>9s}")
    rates = {}
    for part, results in runs.items():
        each = [rate_of(r, warmup) for r in results]
        rates[part] = median(each)
        per_iteration = median(median(r["durations"][warmup:]) for r in results)
        compile_ms = median(1e3 * median(r["compile"][warmup:]) for r in results)
        print(f"{part:6s} {rates[part]:8.0f} {' '.join(f'{v:.0f}' for v in each):>24s} {1e3 * per_iteration:8.1f} "
              f"{compile_ms:15.1f} {median(r['durations'][0] for r in results):13.2f} "
              f"{median(r['durations'][1] for r in results):13.2f} {median(r['peak'] for r in results):8.0f} "
              f"{median(r['startup'] for r in results):9.2f}")
    print("\n   phases of an iteration after the warm-up, ms (median over iterations, then over repetitions); "
          "compile: JAX compile events in that phase, ms per iteration")
    print(f"{'side':6s} " + " ".join(f"{name:>11s} {'(compile)':>9s}" for name in PHASES) + f" {'sum':>8s}")
    phase_ms = {}
    for part, results in runs.items():
        phase_ms[part] = {name: median(1e3 * median(r["phase_seconds"][name]) for r in results) for name in PHASES}
        compiled = {name: median(1e3 * r["phase_compile"][name] / r["measured_iterations"] for r in results)
                    for name in PHASES}
        print(f"{part:6s} " + " ".join(f"{phase_ms[part][name]:11.1f} {compiled[name]:9.1f}" for name in PHASES)
              + f" {sum(phase_ms[part].values()):8.1f}")
    print("\n   ratios, sigmascope over the plain loop:")
    loop = phase_ms["loop"]
    for part in ("jax", "gym"):
        each = ", ".join(f"{rate_of(s, warmup) / rate_of(o, warmup):.2f}x" for s, o in zip(runs[part], runs["loop"]))
        ours = phase_ms[part]
        collect = loop["rollout"] / ours["rollout"]
        with_gae = (loop["rollout"] + loop["advantages"]) / (ours["rollout"] + ours["advantages"])
        print(f"   {part}: end-to-end steps/s {rates[part] / rates['loop']:.2f}x (per repetition {each}); "
              f"rollout phase {collect:.1f}x; rollout + advantages {with_gae:.1f}x")
    target = TARGETS["jax over loop, rollouts"]
    rollout_ratio = phase_ms["loop"]["rollout"] / phase_ms["jax"]["rollout"]
    end_to_end = rates["jax"] / rates["loop"]
    print(f"   target (information): jax: rollouts >= {target:g}x the plain loop: rollout phase {rollout_ratio:.1f}x "
          f"({'met' if rollout_ratio >= target else 'not met'}); end to end {end_to_end:.2f}x "
          f"({'met' if end_to_end >= target else 'not met'})")
    print("   sanity, not timing: mean return of the training episodes ended in the second half of the "
          "iterations (first repetition): " + ", ".join(f"{part} {late_return(runs[part][0]):.0f}" for part in runs))


def late_return(result):
    """Mean over the iterations of the second half that ended episodes of their mean ended return."""
    late = [value for value in result["expected"][len(result["expected"]) // 2:] if math.isfinite(value)]
    return statistics.mean(late) if late else float("nan")


def report_update(runs):
    print("\n2. one TRPO update on a fixed 1024-transition batch, ms per call (median over calls, then over "
          "repetitions)")
    print(f"{'mode':6s} {'trpo_step':>10s} {'fit_value':>10s} {'both':>10s} {'per rep (both)':>28s} "
          f"{'calls':>5s} {'first call s':>12s}")
    both = {}
    for part, results in runs.items():
        each = [1e3 * median([p + v for p, v in zip(r["policy"], r["value"])]) for r in results]
        both[part] = median(each)
        print(f"{part:6s} {median(1e3 * median(r['policy']) for r in results):10.2f} "
              f"{median(1e3 * median(r['value']) for r in results):10.2f} {both[part]:10.2f} "
              f"{' '.join(f'{v:.1f}' for v in each):>28s} {len(results[0]['policy']):5d} "
              f"{median(r['first'] for r in results):12.2f}")
    import numpy as np

    jit, nojit = runs["jit"][0], runs["nojit"][0]
    theta_gap = float(np.max(np.abs(np.subtract(jit["theta"], nojit["theta"]))))
    value_gap = float(np.max(np.abs(np.subtract(jit["values"], nojit["values"]))))
    print(f"   agreement: max |theta_jit - theta_nojit| {theta_gap:.2g}, value params {value_gap:.2g}; KL "
          f"{jit['kl']:.6f} / {nojit['kl']:.6f}, step fraction {jit['fraction']:g} / {nojit['fraction']:g}")
    each = [median([p + v for p, v in zip(n["policy"], n["value"])]) / median([p + v for p, v in zip(j["policy"],
                                                                                                    j["value"])])
            for j, n in zip(runs["jit"], runs["nojit"])]
    ratio = both["nojit"] / both["jit"]
    target = TARGETS["jit over nojit, update"]

    def slower(name):
        return median(median(r[name]) for r in runs["nojit"]) / median(median(r[name]) for r in runs["jit"])

    print(f"   ratio no-jit / jit: {ratio:.0f}x (per repetition {', '.join(f'{v:.0f}x' for v in each)}); "
          f"trpo_step {slower('policy'):.0f}x, fit_value {slower('value'):.0f}x; "
          f"target (information) >= {target:g}x: {'met' if ratio >= target else 'not met'}")


def report_costs(runs, iterations):
    print("\n3. the cost per method: one whole train() call on jax:Pendulum-v1, compilation included")
    print(f"{'method':6s} {'iterations':>10s} {'env steps':>9s} {'median s':>8s} {'per rep s':>20s} {'compile s':>9s} "
          f"{'steps/s':>8s} {'fitness first -> final':>24s}")
    for part, results in runs.items():
        seconds = median(r["seconds"] for r in results)
        steps, each = results[0]["env_steps"], " ".join(f"{r['seconds']:.1f}" for r in results)
        print(f"{part:6s} {iterations[part]:10d} {steps:9,d} {seconds:8.1f} "
              f"{each:>20s} {median(r['compile'] for r in results):9.1f} "
              f"{steps / seconds:8.0f} {results[0]['first_fitness']:11.0f} -> {results[0]['final_fitness']:.0f}")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=3, help="timings per part, each a fresh process (default 3)")
    parser.add_argument("--iterations", type=int, default=12, help="TRPO iterations per part-1 worker (default 12)")
    parser.add_argument("--warmup", type=int, default=2, help="first iterations left out of the rates (default 2)")
    parser.add_argument("--update-calls", type=int, default=100, help="timed jitted updates (default 100)")
    parser.add_argument("--nojit-calls", type=int, default=3, help="timed un-jitted updates (default 3)")
    parser.add_argument("--trpo-iterations", type=int, default=30, help="part 3, TRPO (default 30)")
    parser.add_argument("--ppo-iterations", type=int, default=15, help="part 3, PPO (default 15)")
    parser.add_argument("--timeout", type=float, default=600, help="seconds per worker (default 600)")
    parser.add_argument("--quick", action="store_true", help="few iterations and calls, 1 repetition: a smoke test")
    parser.add_argument("--worker", choices=tuple(WORKERS), help=argparse.SUPPRESS)
    parser.add_argument("--start", help=argparse.SUPPRESS)
    parser.add_argument("--calls", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        print(json.dumps(WORKERS[args.worker](args.iterations, args.warmup, json.loads(args.start), args.calls)))
        return
    if args.quick:
        args.repeats, args.iterations, args.update_calls, args.nojit_calls = 1, 4, 10, 1
        args.trpo_iterations, args.ppo_iterations = 4, 2
    from importlib.metadata import version

    start = [float(v) for v in _landscape(SPEC).task.policy.initial_uniform(seed=0)]
    print(f"Pendulum-v1, policy 3-{HIDDEN}-1 ({len(start)} parameters, Gaussian on y, torque clip(2 u, -2, 2)), "
          f"start initial_uniform(0), TRPOSettings() (1024 transitions = {ENVIRONMENTS} envs x {STEPS} steps), "
          f"float64, {args.repeats} repetitions per part")
    print(f"versions: jax {version('jax')}, gymnasium {version('gymnasium')}, numpy {version('numpy')}, "
          f"optax {version('optax')}")

    def one(part, iterations, calls=0):
        return run_worker(__file__, part, "--iterations", str(iterations), "--warmup", str(args.warmup),
                          "--calls", str(calls), "--start", json.dumps(start), timeout=args.timeout)

    print(f"\npart 1: {args.iterations} TRPO iterations per worker")
    rates = take_turns(RATE_PARTS, args.repeats, lambda part: one(part, args.iterations))
    print(f"part 2: {args.update_calls} jitted and {args.nojit_calls} un-jitted updates per worker")
    calls = {"jit": args.update_calls, "nojit": args.nojit_calls}
    updates = take_turns(UPDATE_PARTS, args.repeats, lambda part: one(part, 0, calls[part]))
    print(f"part 3: train trpo {args.trpo_iterations} and ppo {args.ppo_iterations} iterations")
    iterations = {"trpo": args.trpo_iterations, "ppo": args.ppo_iterations}
    costs = take_turns(COST_PARTS, args.repeats, lambda part: one(part, iterations[part]))

    report_rates(rates, args.warmup)
    report_update(updates)
    report_costs(costs, iterations)


if __name__ == "__main__":
    main()
