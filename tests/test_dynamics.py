"""Dynamics perturbations: every factor against a direct edit of the model in a plain loop
(MuJoCo stepped by hand for the pendulum, gymnasium's own Humanoid-v5 for the humanoid), the
studies' determinism by seed, and the command's errors."""

import dataclasses
import json

import gymnasium
import mujoco
import numpy as np
import pytest

from sigmascope import landscapes
from sigmascope.landscapes.mujoco import Policy, pendulum
from sigmascope.landscapes.mujoco.batch import ActuationDelay
from sigmascope.landscapes.mujoco.dynamics import WORLD_STREAM, World, check_factors, push_steps
from sigmascope.landscapes.mujoco.humanoid import ACTIONS, OBSERVATIONS, HumanoidTask
from sigmascope.robustness.dynamics import dynamics_score, dynamics_studies, parse_factors, sweep_values

RIG = pendulum.RigParameters()
PENDULUM_POLICY = Policy.mlp(8, (64, 64), 1)
HUMANOID_POLICY = Policy.linear(OBSERVATIONS, ACTIONS)


def edited(model, world):
    """``model`` edited by hand as ``world`` says (not through ``dynamics.apply``)."""
    model.body_mass[:] = model.body_mass * world.mass
    model.body_inertia[:] = model.body_inertia * world.mass
    model.geom_friction[:] = model.geom_friction * world.friction
    model.dof_frictionloss[:] = model.dof_frictionloss * world.friction
    model.dof_damping[:] = model.dof_damping * world.damping
    model.actuator_gear[:] = model.actuator_gear * world.gain
    model.opt.gravity[:] = model.opt.gravity * world.gravity
    if world.mass != 1:
        mujoco.mj_setConst(model, mujoco.MjData(model))


def plain_pendulum_return(theta, world, seed):
    """One pendulum episode stepped by hand: MuJoCo's MjData, the policy on the last four
    (q, q') pairs, the documented noise, delay and pushes drawn from the episode's generator."""
    model = mujoco.MjModel.from_xml_string(pendulum.mjcf(RIG))
    edited(model, world)
    data, rng = mujoco.MjData(model), np.random.default_rng((WORLD_STREAM, seed))
    history = np.tile([pendulum.OBSERVED_OFFSET, 0.0], 4)
    pending, pushes, cost = [0.0] * world.delay, set(push_steps(RIG.dt, RIG.steps)), 0.0
    unpacked = PENDULUM_POLICY.unpack(theta[None])
    for t in range(RIG.steps):
        seen = history + (world.obs_noise * rng.standard_normal(8) if world.obs_noise else 0.0)
        current = PENDULUM_POLICY.act(unpacked, seen[None])[0, 0]
        current += world.action_noise * rng.standard_normal() if world.action_noise else 0.0
        pending.append(float(np.clip(current, -RIG.current_limit, RIG.current_limit)))
        data.ctrl[0] = pending.pop(0)
        data.xfrc_applied[1, :3] = 0.0
        if world.push and t in pushes:
            angle = rng.uniform(0, 2 * np.pi)
            data.xfrc_applied[1, :2] = world.push / RIG.dt * np.cos(angle), world.push / RIG.dt * np.sin(angle)
        mujoco.mj_step(model, data)
        phi, velocity = float(data.qpos[0]), float(data.qvel[0])
        cost += (0.5 * RIG.inertia * velocity**2 - RIG.mgl * np.cos(phi)) ** 2  # the nominal task's cost
        history = np.concatenate([[phi + pendulum.OBSERVED_OFFSET, velocity], history[:-2]])
    return -cost


PENDULUM_WORLDS = [World(), World(mass=1.3), World(friction=2.0), World(damping=0.5), World(gain=0.7),
                   World(gravity=1.2), World(obs_noise=0.05), World(action_noise=0.2), World(delay=3),
                   World(push=0.01)]


def test_every_factor_on_the_pendulum_gives_the_return_of_a_hand_stepped_loop():
    theta = PENDULUM_POLICY.initial(seed=3)
    theta[-65:] *= 100  # an output that matters from the first step
    task = pendulum.PendulumRig(RIG, PENDULUM_POLICY)
    seeds = np.arange(len(PENDULUM_WORLDS)) + 11
    ours = -task.episodes(np.repeat(theta[None], len(PENDULUM_WORLDS), 0), worlds=PENDULUM_WORLDS,
                          seeds=seeds)["cost"]
    theirs = [plain_pendulum_return(theta, world, seed) for world, seed in zip(PENDULUM_WORLDS, seeds)]
    np.testing.assert_allclose(ours, theirs, rtol=1e-9)
    assert len(set(np.round(ours, 9))) == len(PENDULUM_WORLDS)  # every factor changed the episode


def plain_gymnasium_return(env_id, world, seed, steps, act, bounds=None):
    """One episode of gymnasium's ``env_id`` with its model edited by hand and the documented
    noise, delay and pushes (drawn from the episode's generator) around ``env.step``; ``act``
    maps what the policy sees to the action, clipped to ``bounds`` after the action noise."""
    env = gymnasium.make(env_id)
    edited(env.unwrapped.model, world)
    observation, _ = env.reset(seed=int(seed))
    rng, dt, data = np.random.default_rng((WORLD_STREAM, int(seed))), env.unwrapped.dt, env.unwrapped.data
    pending, pushes, total = [np.zeros(env.action_space.shape)] * world.delay, set(push_steps(dt, steps)), 0.0
    for t in range(steps):
        seen = observation + (world.obs_noise * rng.standard_normal(observation.shape) if world.obs_noise else 0.0)
        action = act(seen)
        action = action + (world.action_noise * rng.standard_normal(action.shape) if world.action_noise else 0.0)
        pending.append(action if bounds is None else np.clip(action, *bounds))
        data.xfrc_applied[1, :3] = 0.0
        if world.push and t in pushes:
            angle, force = rng.uniform(0, 2 * np.pi), world.push / dt  # N, over one env step
            data.xfrc_applied[1, :2] = force * np.cos(angle), force * np.sin(angle)
        observation, reward, terminated, truncated, _ = env.step(pending.pop(0))
        total += reward
        if terminated or truncated:
            break
    env.close()
    return total


HUMANOID_WORLDS = [World(), World(mass=1.2), World(friction=0.5), World(damping=1.5), World(gain=0.8),
                   World(gravity=0.9), World(obs_noise=0.5), World(action_noise=0.1), World(delay=2),
                   World(push=30.0)]


def test_every_factor_on_the_humanoid_gives_gymnasium_humanoid_v5_returns_with_the_model_edited():
    theta = 0.001 * np.random.default_rng(42).standard_normal(HUMANOID_POLICY.size)
    seeds = np.arange(len(HUMANOID_WORLDS)) + 5
    ours = HumanoidTask(HUMANOID_POLICY).episodes(np.repeat(theta[None], len(HUMANOID_WORLDS), 0), seeds,
                                                  worlds=HUMANOID_WORLDS)
    unpacked = HUMANOID_POLICY.unpack(theta[None])
    theirs = [plain_gymnasium_return("Humanoid-v5", world, seed, 1000,
                                     lambda seen: HUMANOID_POLICY.act(unpacked, seen[None])[0])
              for world, seed in zip(HUMANOID_WORLDS, seeds)]
    np.testing.assert_allclose(ours.returns, theirs, rtol=1e-6)
    assert ours.lengths.min() > push_steps(0.015, 1000)[0]  # the pushes happened
    nominal_again = HumanoidTask(HUMANOID_POLICY).episodes(theta[None], seeds[:1]).returns[0]
    assert ours.returns[0] == nominal_again  # World() is the task untouched


def test_per_episode_delays_shift_each_row_by_its_own_count():
    delay = ActuationDelay(np.array([0, 1, 3]), 3)
    seen = np.array([delay.apply(np.full(3, t + 1.0)) for t in range(5)])
    assert seen[:, 0].tolist() == [1, 2, 3, 4, 5]
    assert seen[:, 1].tolist() == [0, 1, 2, 3, 4]
    assert seen[:, 2].tolist() == [0, 0, 0, 1, 2]


def test_a_factor_that_changes_nothing_is_refused():
    model = mujoco.MjModel.from_xml_string(pendulum.mjcf(dataclasses.replace(RIG, coulomb_friction=0.0)))
    with pytest.raises(ValueError, match="'friction' changes nothing"):
        check_factors(model, ["friction"])  # contacts are off and the bearing has no dry friction
    check_factors(model, ["mass", "damping", "gain", "push"])
    with pytest.raises(ValueError, match="unknown dynamics factor 'mas'"):
        check_factors(model, ["mas"])


def test_factor_specs_parse_with_default_ranges_and_refuse_nonsense():
    assert parse_factors("mass=0.7:1.3,friction,push=0:50") == {
        "mass": (0.7, 1.3), "friction": (0.5, 1.5), "push": (0.0, 50.0)}
    for bad, message in [("mass=1.3:0.7", "LOW <= HIGH"), ("weight=1:2", "unknown dynamics factor"),
                         ("mass=a:b", "two numbers"), ("mass,mass", "given twice"), ("gain=-1:1", ">= 0"),
                         ("mass=0:1", "LOW must be > 0"), ("gravity=0", "LOW must be > 0"),
                         ("delay=0:100000", "at most 1000")]:
        with pytest.raises(ValueError, match=message):
            parse_factors(bad)
    assert sweep_values("delay", 0, 3, 9).tolist() == [0, 1, 2, 3]
    assert sweep_values("delay", 0, 8, 3).tolist() == [0, 4, 8]
    assert np.allclose(sweep_values("mass", 0.5, 1.5, 3), [0.5, 1.0, 1.5])


def test_a_study_is_deterministic_by_seed_and_its_sweeps_share_the_episode_seeds():
    landscape = landscapes.get("humanoid-200")
    thetas = 0.001 * np.random.default_rng(0).standard_normal((2, landscape.dimension))
    factors = {"mass": (0.5, 1.5), "push": (0.0, 40.0)}
    first = dynamics_studies(landscape, thetas, factors, points=3, episodes=2, seed=4)
    again = dynamics_studies(landscape, thetas[1:], factors, points=3, episodes=2, seed=4)
    other = dynamics_studies(landscape, thetas[1:], factors, points=3, episodes=2, seed=5)
    assert np.array_equal(first[1].randomized, again[0].randomized)
    assert np.array_equal(first[1].sweeps["push"][1], again[0].sweeps["push"][1])
    assert not np.array_equal(first[1].randomized, other[0].randomized)
    # mass 1.0 and push 0 are the nominal world with the nominal episodes' seeds: the same returns
    assert np.array_equal(first[0].sweeps["mass"][1][1], first[0].nominal_returns)
    assert np.array_equal(first[0].sweeps["push"][1][0], first[0].nominal_returns)
    scored = dynamics_score(first[0])
    assert scored["draws"] == 6 and scored["median"] == float(np.median(first[0].randomized))
    assert scored["score"] == pytest.approx(scored["median"] / scored["unperturbed"])


def test_a_cost_landscape_needs_a_baseline_for_its_dynamics_score():
    landscape = landscapes.get("pendulum-swingup")
    study = dynamics_studies(landscape, [np.asarray(landscape.start)], {"gain": (0.5, 1.5)}, points=3, episodes=4)[0]
    assert dynamics_score(study)["score"] is None and "baseline" in dynamics_score(study)["note"]
    assert dynamics_score(study, baseline=-72.0)["score"] is not None
    # deterministic task, no noise: every episode of a world is the same one
    assert np.all(study.sweeps["gain"][1] == study.sweeps["gain"][1][:, :1])


def test_the_command_refuses_what_it_cannot_study(tmp_path, capsys):
    from sigmascope.cli import main
    from sigmascope.optimizers import OpenES, run

    record = run(OpenES(sigma=0.1, learning_rate=0.01), landscapes.get("donut"), iterations=3, seed=0)
    record.save(tmp_path / "donut.run.npz")
    cases = [
        (["--dynamics", "mass"], "no world to perturb"),
        (["--dynamics", "mass", "--sigma", "0.1"], "one study at a time"),
        ([], "give --sigma S"),
        (["--dynamics", "weight=1:2"], "unknown dynamics factor"),
    ]
    for flags, message in cases:
        try:
            code = main(["robustness", str(tmp_path / "donut.run.npz"), *flags])
        except SystemExit as exit_:  # argparse's own usage errors
            code = exit_.code
        assert code == 2
        assert message in capsys.readouterr().err


def test_the_rank_correlation_is_scipys_spearman_with_a_bootstrap_interval():
    from scipy import stats

    from sigmascope.robustness.report_world import _spearman, rank_correlation

    rng = np.random.default_rng(3)
    x = rng.normal(size=12)
    y = x + 0.8 * rng.normal(size=12)
    y[:3] = y[3]  # ties
    result = rank_correlation(list(zip(x, y)), seed=1)
    assert result["rho"] == pytest.approx(stats.spearmanr(x, y).statistic)
    assert result["p"] == pytest.approx(stats.spearmanr(x, y).pvalue)
    assert _spearman(x, y) == pytest.approx(result["rho"])
    low, high = result["interval"]
    assert low < result["rho"] < high and -1 <= low and high <= 1
    assert rank_correlation(list(zip(x[:2], y[:2])))["rho"] is None
    assert "same for every run" in rank_correlation([(1.0, 2.0), (1.0, 3.0), (1.0, 4.0)])["notes"][0]


def test_the_report_shows_both_robustness_kinds_and_their_correlation(tmp_path):
    from sigmascope.optimizers import OpenES, run
    from sigmascope.robustness import report

    landscape = landscapes.get("pendulum-swingup")
    loaded = []
    for sigma in (0.02, 0.05):
        for seed in range(3):
            record = run(OpenES(sigma=sigma, learning_rate=0.01, population_size=8), landscape, iterations=2,
                         seed=seed)
            loaded.append((f"run-{sigma}-{seed}", record))
    built = report.build(loaded, sigma=0.002, perturbations=8, baseline="start", dynamics={"gain": (0.5, 1.5)},
                         dynamics_points=3, dynamics_episodes=1)
    world = built.sections[0].world
    assert len(world.entries) == 6 and len(world.methods) == 2 and len(world.comparisons) == 1
    assert [p["parameter_score"] for p in world.pairs] == [e["score"] for e in built.runs]
    assert {"robustness-kinds-pendulum-swingup", "world-gain-pendulum-swingup"} <= set(built.figures)
    assert any("the world (gain 0.5:1.5)" in line for line in built.summary)
    written = report.write(built, tmp_path / "report.html")
    page = written["html"].read_text()
    assert "Robustness to the world, by method" in page and "Dynamics scores compared" in page
    sidecar = json.loads(written["json"].read_text())
    assert sidecar["landscapes"][0]["dynamics"]["correlation"]["n"] == world.correlation["n"]


def test_the_command_line_defaults_are_the_studys():
    from sigmascope.cli import build_parser
    from sigmascope.robustness.dynamics import EPISODES, POINTS

    args = build_parser().parse_args(["robustness", "x.run.npz", "--dynamics", "mass"])
    assert (args.points, args.episodes) == (POINTS, EPISODES)


def test_a_gymnasium_mujoco_environment_in_other_worlds_gives_a_plain_loops_returns():
    from sigmascope.landscapes import gym_env

    landscape = gym_env.make("Hopper-v5", episode_steps=100)
    task = landscape.task.task
    theta = 0.3 * np.random.default_rng(1).standard_normal(landscape.dimension)
    worlds = [World(), World(mass=1.2), World(friction=0.6), World(gain=0.8), World(delay=1),
              World(obs_noise=0.05), World(action_noise=0.1), World(push=5.0)]
    seeds = np.arange(len(worlds)) + 3
    ours = landscape.task.world_returns(np.repeat(theta[None], len(worlds), 0), worlds, seeds)
    unpacked = task.policy.unpack(theta[None])
    for world, seed, our_return in zip(worlds, seeds, ours):
        theirs = plain_gymnasium_return("Hopper-v5", world, seed, 100,
                                        lambda seen: task.actions(task.policy.act(unpacked, seen[None]))[0], (-1, 1))
        assert our_return == pytest.approx(theirs, rel=1e-6), world
    assert len(set(np.round(ours, 6))) == len(worlds)
    # the envs step their own models again afterwards: the nominal returns are the fitness's
    assert landscape.task.world_returns(theta[None], [World()], seeds[:1])[0] == ours[0]
    cartpole = gym_env.make("CartPole-v1")
    assert not hasattr(cartpole.task, "world_returns")  # robustness.dynamics refuses it by name
    with pytest.raises(landscapes.LandscapeError, match="no MuJoCo environment"):
        cartpole.task.task.episodes(np.zeros((1, cartpole.dimension)), [0], worlds=[World()])


def test_friction_is_refused_where_no_two_geoms_can_collide(tmp_path, capsys):
    """InvertedPendulum-v5's geoms have contype 0 (conaffinity 1): no pair passes MuJoCo's bitmask
    test, contacts on or not, and no joint has dry friction, so a friction sweep would be flat."""
    from sigmascope.cli import main
    from sigmascope.landscapes.mujoco.dynamics import can_collide

    pendulum_model = gymnasium.make("InvertedPendulum-v5").unwrapped.model
    assert not pendulum_model.opt.disableflags & 16 and not pendulum_model.geom_contype.any()
    assert not can_collide(pendulum_model)
    assert can_collide(gymnasium.make("Hopper-v5").unwrapped.model)  # its foot touches the floor
    for affinity, collide in ((1, False), (2, True), (3, True)):
        model = mujoco.MjModel.from_xml_string(
            "<mujoco><worldbody><geom type='plane' size='1 1 .1' contype='2' conaffinity='0'/><body><freejoint/>"
            f"<geom type='box' size='.1 .1 .1' contype='0' conaffinity='{affinity}'/></body></worldbody></mujoco>")
        assert can_collide(model) == collide, affinity
    np.save(tmp_path / "policy.npy", np.zeros(landscapes.get("gym:InvertedPendulum-v5").dimension))
    code = main(["robustness", "--landscape", "gym:InvertedPendulum-v5", "--theta", str(tmp_path / "policy.npy"),
                 "--dynamics", "friction", "--points", "2", "--episodes", "1"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1, err
    assert "'friction' changes nothing" in err[0] and "no two of its geoms can collide" in err[0]


def test_the_error_for_a_task_without_a_world_lists_the_gym_mujoco_environments():
    from sigmascope.robustness.perturb import RobustnessError

    cartpole = landscapes.get("gym:CartPole-v1")
    with pytest.raises(RobustnessError) as raised:
        dynamics_studies(cartpole, [np.asarray(cartpole.start)], {"mass": (0.5, 1.5)}, points=2, episodes=1)
    mujoco_ids = sorted(spec.id for spec in gymnasium.envs.registry.values()
                        if str(spec.entry_point).startswith("gymnasium.envs.mujoco") and spec.version == 5)
    assert len(mujoco_ids) >= 10
    for env_id in mujoco_ids:  # the v5 ones: each environment's newest version
        assert f"gym:{env_id}" in str(raised.value)
    assert "gym:Hopper-v4" not in str(raised.value) and "humanoid-200" in str(raised.value)


def test_the_nominal_return_is_printed_as_the_median_of_its_episodes(tmp_path, capsys):
    """The command prints the nominal median beside the sweeps' medians, and the mean the score
    divides by, labelled; with noise the two differ."""
    from sigmascope.cli import main

    landscape = landscapes.get("gym:Hopper-v5", {"episode_steps": 30})
    theta = 0.3 * np.random.default_rng(1).standard_normal(landscape.dimension)
    np.save(tmp_path / "policy.npy", theta)
    argv = ["robustness", "--landscape", "gym:Hopper-v5", "--landscape-args", '{"episode_steps": 30}', "--theta",
            str(tmp_path / "policy.npy"), "--dynamics", "obs_noise=0.1:0.2", "--points", "2", "--episodes", "5",
            "--out", str(tmp_path / "dynamics.json")]
    assert main(argv) == 0
    out = capsys.readouterr().out
    entry = json.loads((tmp_path / "dynamics.json").read_text())
    study = dynamics_studies(landscape, [theta], {"obs_noise": (0.1, 0.2)}, points=2, episodes=5)[0]
    assert entry["nominal_median"] == pytest.approx(float(np.median(study.nominal_returns)))
    assert entry["unperturbed"] == pytest.approx(float(np.mean(study.nominal_returns)))
    assert f"nominal median {entry['nominal_median']:.6g} (mean {entry['unperturbed']:.6g}, the score's)" in out
