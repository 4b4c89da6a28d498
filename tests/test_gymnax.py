"""gymnax:ENV_ID (``landscapes.gymnax_env``) and our jax:ENV_ID (``landscapes.classic_control``),
each checked step for step against gymnasium, the reference both follow: from the same state
under the same actions, states, observations, rewards and termination over 200 steps. Where
gymnax departs from gymnasium (MountainCarContinuous's left wall, docs/landscapes.md) the test
pins the departure. Then gymnax: from the command line to a record, a robustness study and a
report, and its studies are batch-independent as jax:'s are.

Needs the gymnax extra: fails in CI without it, skips loudly outside (tests/needed_tools.py)."""

import functools

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from needed_tools import require_module

from sigmascope import cli, landscapes, optimizers
from sigmascope.landscapes import gymnax_env
from sigmascope.landscapes.classic_control import ENVIRONMENTS, Discrete
from sigmascope.landscapes.jax_control import episode
from sigmascope.robustness import perturbation_studies

STEPS = 200
HALF_ULP = 2.0**-24  # float32 rounding, relative: gymnasium's observations are float32, gymnax's are not


@pytest.fixture(autouse=True)
def gymnax_installed():
    require_module("gymnax", "gymnax")


# Random actions end CartPole's episodes often; the others need a push to terminate at all:
# with probability 0.7 the action pumps energy in (torque or force with the velocity).
PUMP = {"Acrobot-v1": lambda s: 2 if s[3] > 0 else 0, "MountainCar-v0": lambda s: 2 if s[1] > 0 else 0,
        "MountainCarContinuous-v0": lambda s: np.array([1.2 if s[1] > 0 else -1.2])}


def _action(env_id, state, rng):
    space = ENVIRONMENTS[env_id].action_space
    if env_id in PUMP and rng.random() < 0.7:
        return np.asarray(PUMP[env_id](state))
    if isinstance(space, Discrete):
        return np.asarray(rng.integers(space.n))
    low, high = np.asarray(space.low), np.asarray(space.high)
    return rng.uniform(1.25 * low, 1.25 * high)  # a quarter beyond the bounds: clipping is compared too


@functools.cache
def _steppers(env_id):
    ours, theirs = ENVIRONMENTS[env_id], gymnax_env.environment(env_id)
    return tuple(jax.jit(f) for f in (ours.step, ours.observe, theirs.step, theirs.observe))


def three_ways(env_id, seed=0):
    """STEPS steps of gymnasium's env_id (unwrapped), ours and gymnax's from its states under the
    same actions; all three start again from gymnasium's next reset when it terminates. Per
    step: {name: (state, observation, reward, terminated)} for gymnasium, ours and gymnax."""
    rng = np.random.default_rng(seed)
    gym = gymnasium.make(env_id).unwrapped
    gym.reset(seed=seed)
    step_ours, observe_ours, step_gymnax, observe_gymnax = _steppers(env_id)
    ours = theirs = jnp.asarray(np.array(gym.state, float))
    first, rows, resets = True, [], 0
    for _ in range(STEPS):
        action = _action(env_id, np.array(gym.state, float), rng)
        observation, reward, terminated, _, _ = gym.step(action if action.ndim else int(action))
        ours, r_ours, t_ours = step_ours(ours, jnp.asarray(action), first)
        theirs, r_theirs, t_theirs = step_gymnax(theirs, jnp.asarray(action), first)
        rows.append({"gymnasium": (np.array(gym.state, float), np.asarray(observation, float), reward, terminated),
                     "ours": (np.asarray(ours), np.asarray(observe_ours(ours)), float(r_ours), bool(t_ours)),
                     "gymnax": (np.asarray(theirs), np.asarray(observe_gymnax(theirs)), float(r_theirs),
                                bool(t_theirs))})
        first = False
        if terminated:
            resets += 1
            gym.reset(seed=seed + resets)
            ours = theirs = jnp.asarray(np.array(gym.state, float))
            first = True
    return rows


def columns(rows, name):
    """(states, observations, rewards, terminated) of one implementation, stacked over steps."""
    return tuple(np.array([row[name][i] for row in rows]) for i in range(4))


def agree(rows, name, observations_exact):
    states, observations, rewards, terminated = columns(rows, name)
    g_states, g_observations, g_rewards, g_terminated = columns(rows, "gymnasium")
    # 1e-12: XLA's fused multiply-adds and its own sin/cos against numpy's, over 200 steps.
    np.testing.assert_allclose(states, g_states, rtol=0, atol=1e-12)
    np.testing.assert_allclose(rewards, g_rewards, rtol=0, atol=1e-12)
    assert np.array_equal(terminated, g_terminated)
    if observations_exact:
        assert np.array_equal(observations, g_observations)
    else:
        np.testing.assert_allclose(observations, g_observations, rtol=HALF_ULP, atol=1e-12)


@pytest.mark.parametrize("env_id", gymnax_env.ENVIRONMENTS)
def test_ours_and_gymnax_step_as_gymnasium(env_id):
    rows = three_ways(env_id)
    terminations = sum(row["gymnasium"][3] for row in rows)
    assert env_id == "Pendulum-v1" or terminations >= 1  # termination is compared, not only its absence
    agree(rows, "ours", observations_exact=True)  # ours rounds observations to float32 as gymnasium does
    if env_id != "MountainCarContinuous-v0":
        agree(rows, "gymnax", observations_exact=False)
        return
    # gymnax zeroes MountainCarContinuous's velocity at the goal, not at the left wall: the same
    # steps until the car first hits the wall, then gymnax's keeps rolling left into it.
    states, _, _, _ = columns(rows, "gymnasium")
    wall = int(np.flatnonzero(states[:, 0] == np.float32(ENVIRONMENTS[env_id].min_position))[0])
    gymnax_states = columns(rows, "gymnax")[0]
    # gymnasium keeps this state in float32; gymnax in float64: they part by float32 roundings.
    np.testing.assert_allclose(gymnax_states[:wall], states[:wall], rtol=0, atol=1e-6)  # measured 1.3e-7
    assert states[wall, 1] == 0.0 and gymnax_states[wall, 1] < 0.0


def test_gymnax_mountain_car_continuous_keeps_its_velocity_at_the_left_wall():
    """One step into the wall: gymnasium (and ours) stop the car, gymnax does not."""
    state, action = np.array([-1.19, -0.05]), np.array([-1.0])
    gym = gymnasium.make("MountainCarContinuous-v0").unwrapped
    gym.reset(seed=0)
    gym.state = state.copy()
    gym.step(action)
    ours, _, _ = ENVIRONMENTS["MountainCarContinuous-v0"].step(jnp.asarray(state), jnp.asarray(action), True)
    theirs, _, _ = gymnax_env.environment("MountainCarContinuous-v0").step(jnp.asarray(state), jnp.asarray(action),
                                                                            True)
    assert gym.state[0] == np.float32(-1.2) and gym.state[1] == 0.0
    assert float(ours[0]) == np.float32(-1.2) and float(ours[1]) == 0.0
    assert float(theirs[0]) == -1.2 and float(theirs[1]) < -0.04  # still moving left, into the wall


def test_gymnax_landscape_is_jax_s_on_gymnax_dynamics():
    """The same policy layout, start point and initial states as jax:X (both reset uniformly by
    jax.random from the same keys): CartPole's returns are equal to the step, the episodes too."""
    gymnax_pole, jax_pole = landscapes.get("gymnax:CartPole-v1"), landscapes.get("jax:CartPole-v1")
    assert gymnax_pole.dimension == jax_pole.dimension and gymnax_pole.start == jax_pole.start
    assert gymnax_pole.pure_jax and gymnax_pole.constants["dynamics"].startswith("gymnax 1.1")
    thetas = 0.5 * np.random.default_rng(3).standard_normal((4, gymnax_pole.dimension))
    key = jax.random.key(11)
    assert np.array_equal(gymnax_pole.fitness(thetas, key), jax_pole.fitness(thetas, key))
    start = np.array([0.01, -0.02, 0.03, 0.0])
    mine, theirs = episode(jax_pole, thetas[0], start), episode(gymnax_pole, thetas[0], start)
    assert mine["length"] == theirs["length"] and np.allclose(mine["states"], theirs["states"], atol=1e-12)


def test_box_actions_and_scaled_observations():
    """Pendulum's torque is tanh-squashed onto gymnax's bounds [-2, 2]; CartPole's velocities,
    bounded by float32's largest number in gymnax, are unbounded (not scaled) as in gymnasium."""
    pendulum = landscapes.get("gymnax:Pendulum-v1", {"hidden": [4]})
    assert pendulum.constants["action_mapping"]["low"] == [-2.0] and pendulum.dimension == 3 * 4 + 4 * 1 + 4 + 1
    recorded = episode(pendulum, np.ones(pendulum.dimension), np.array([np.pi, 0.0]))
    assert np.all(np.abs(recorded["actions"]) <= 2.0) and recorded["length"] == 200
    scaled = landscapes.get("gymnax:CartPole-v1", {"scale_observations": True}).constants["observation_scaling"]
    assert scaled["half_width"][1] == 1.0 and scaled["half_width"][3] == 1.0 and scaled["centre"] == [0.0] * 4
    assert np.isclose(scaled["half_width"][0], 4.8, rtol=1e-6)


def test_seeds_fuse_into_one_call_as_jax_s_do():
    """Two seeds of OpenAI-ES on gymnax:CartPole-v1 are one compiled call of the fused driver,
    and equal the same runs on jax:CartPole-v1 (the same starts, resets and returns)."""
    es = optimizers.OpenES(sigma=0.1, population_size=8, learning_rate=0.05)
    fused = optimizers.run_fused(es, landscapes.get("gymnax:CartPole-v1"), 3, seeds=[0, 1])
    mine = optimizers.run_fused(es, landscapes.get("jax:CartPole-v1"), 3, seeds=[0, 1])
    assert all(record.run["runner"] == "fused" and record.run["fused_runs"] == 2 for record in fused)
    assert not np.array_equal(fused[0].arrays["fitness"], fused[1].arrays["fitness"])  # the seeds differ
    for theirs, ours in zip(fused, mine):
        assert np.array_equal(theirs.arrays["fitness"], ours.arrays["fitness"])


def test_an_unknown_gymnax_environment_is_one_line(capsys, tmp_path):
    assert cli.main(["run", "--landscape", "gymnax:Breakout-MinAtar", "--optimizer", "es", "--out",
                     str(tmp_path)]) == 2
    error = capsys.readouterr().err.strip()
    assert len(error.splitlines()) == 1 and "CartPole-v1" in error and "Breakout-MinAtar" in error


def test_run_writes_a_record_that_robustness_and_report_read(tmp_path, capsys):
    out = tmp_path / "runs"
    assert cli.main(["run", "--landscape", "gymnax:Pendulum-v1", "--optimizer", "es", "--sigma", "0.1",
                     "--population", "4", "--iterations", "2", "--out", str(out)]) == 0
    (record,) = out.glob("gymnax-Pendulum-v1_*.run.npz")
    capsys.readouterr()
    assert cli.main(["robustness", str(record), "--sigma", "0.05", "--perturbations", "4", "--json"]) == 0
    printed = capsys.readouterr().out
    assert '"landscape": "gymnax:Pendulum-v1"' in printed and '"perturbations": 4' in printed
    assert cli.main(["report", str(record), "--sigma", "0.05", "--perturbations", "4",
                     "--out", str(tmp_path / "report.html")]) == 0
    assert "gymnax:Pendulum-v1" in (tmp_path / "report.html").read_text()


def test_a_study_does_not_depend_on_its_batch():
    """Issue 36 for gymnax: as tests/test_batch_independence.py checks for gym: and the rest."""
    landscape = landscapes.get("gymnax:Pendulum-v1", {"episode_steps": 50})
    thetas = 0.5 * np.random.default_rng(7).standard_normal((2, landscape.dimension))
    study = dict(perturbations=3, repeats=2, seed=5)
    (alone,) = perturbation_studies(landscape, thetas[:1], [0.05], **study)
    first, _ = perturbation_studies(landscape, thetas, [0.05, 0.05], **study)
    assert np.array_equal(alone.values, first.values)
    assert np.array_equal(alone.unperturbed_values, first.unperturbed_values)
    words = np.asarray(jax.random.key_data(jax.random.split(jax.random.key(3), 2)))
    together = landscape.fitness_per_point(thetas, words)
    assert together[1] == landscape.fitness_per_point(thetas[1:], words[1:])[0]
    assert not np.array_equal(alone.values[:, 0], alone.values[:, 1])  # repeats are other episodes
