"""Training TRPO and PPO on ``jax:`` tasks (``optimizers.policy_gradient.train``): the rollouts
step the landscape's own environment and policy, the record is an ordinary run record whose
means the landscape scores, and both methods learn small tasks (brax-style: tiny task, return
threshold)."""

import jax
import numpy as np
import pytest
from needed_tools import require_module

from sigmascope import landscapes
from sigmascope.landscapes.jax_control import episode
from sigmascope.optimizers import RunRecord
from sigmascope.optimizers.base import OptimizerError
from sigmascope.optimizers.policy_gradient import PPOSettings
from sigmascope.optimizers.policy_gradient.rollouts import JaxRollouts
from sigmascope.optimizers.policy_gradient.train import train


def test_rollouts_step_the_landscapes_episodes_and_reset_at_their_end():
    """With log_std -30 a Gaussian policy is the landscape's deterministic one: each
    environment's first episode then has the landscape's own return and length, ends where the
    episode does, and the next one starts from a fresh reset."""
    landscape = landscapes.get("jax:Pendulum-v1", {"hidden": [4], "squash": False, "episode_steps": 30})
    theta = landscape.task.policy.initial_uniform(seed=3)
    rollouts = JaxRollouts(landscape.task, environments=3)
    environments = rollouts.start(jax.random.key(0))
    params = {"theta": theta, "log_std": np.full(1, -30.0)}
    _, trajectory = jax.jit(rollouts.collect, static_argnums=3)(params, environments, jax.random.key(1), 45)
    for n in range(3):
        ours = episode(landscape, theta, np.asarray(environments.states[n]))
        assert float(trajectory.episode_returns[29, n]) == pytest.approx(float(ours["return"]), rel=1e-9)
        np.testing.assert_allclose(trajectory.observations[:30, n], ours["observations"][:30], atol=1e-9)
        assert np.all(np.isnan(np.asarray(trajectory.episode_returns[:29, n])))
    assert np.asarray(trajectory.ended)[:, 0].nonzero()[0].tolist() == [29]
    assert not np.asarray(trajectory.terminated).any()  # Pendulum only truncates
    # The second episodes start from new states, not from where the first ones ended.
    assert not np.allclose(trajectory.observations[30], trajectory.next_observations[29])


@pytest.mark.parametrize("name, args", [("gym:Pendulum-v1", {"hidden": [4], "episode_steps": 30, "threads": 2}),
                                        ("pendulum-swingup", {}), ("humanoid-200", {})])
def test_stepped_rollouts_play_the_episodes_the_landscape_scores(name, args):
    """With log_std -30 the Gaussian policy is the landscape's deterministic one: each slot's
    first episode returns what the landscape's own episode runner (the ES path: gymnasium
    instances stepped by the landscape's threads, the humanoid's batch, the pendulum rig's
    batched physics) gives for the same policy and reset seed, and ends at the same step."""
    from sigmascope.landscapes.gym_env import episode_seeds
    from sigmascope.optimizers.policy_gradient.train import rollouts_for

    if name != "gym:Pendulum-v1":
        require_module("mujoco", "mujoco")
    landscape = landscapes.get(name, args)
    rollouts = rollouts_for(landscape, 2)
    theta = np.asarray(landscape.start, float) if name == "pendulum-swingup" else \
        rollouts.policy.initial_uniform(seed=1)
    if name == "humanoid-200":  # actions inside the +-0.4 the rollouts clip to (the landscape leaves them to MuJoCo)
        theta = 0.05 * theta
    params = {"theta": theta, "log_std": np.full(rollouts.action_size, -30.0)}
    key = jax.random.key(5)
    environments = rollouts.start(key)
    _, trajectory = rollouts.collect(params, environments, jax.random.key(6), rollouts.episode_steps)
    ended = np.asarray(trajectory.ended)
    firsts = [int(np.flatnonzero(ended[:, n])[0]) for n in range(2)]
    ours = np.array([trajectory.episode_returns[t, n] for n, t in enumerate(firsts)])
    thetas, seeds = np.repeat(theta[None], 2, 0), episode_seeds(key, 2**20)[:2]
    if name == "pendulum-swingup":
        reference, lengths = np.asarray(landscape.fitness(thetas)), [500, 500]
    else:
        normalization = landscape.task.normalizer.frozen() if landscape.task.normalizer is not None else None
        result = landscape.task.task.episodes(thetas, seeds, normalization)
        reference, lengths = (result["returns"], result["lengths"]) if isinstance(result, dict) else \
            (result.returns, result.lengths)
    np.testing.assert_allclose(ours, reference, rtol=1e-8)
    assert [t + 1 for t in firsts] == list(lengths)


def test_the_record_is_a_run_record_the_landscape_scores(tmp_path):
    """The means are the deterministic policies, scored by the landscape with the iteration's
    key; episodes and environment steps are counted; the record saves and loads."""
    landscape = landscapes.get("jax:CartPole-v1", {"hidden": [8]})
    settings = PPOSettings(nsteps=256, nminibatches=4, noptepochs=2)
    record = train("ppo", landscape, 3, seed=2, settings=settings, environments=4)
    assert record.iterations == 3 and record.mean.shape == (3, landscape.dimension)
    np.testing.assert_array_equal(record.mean[0], landscape.start)  # theta before the first update
    assert not np.array_equal(record.mean[1], record.mean[0])
    assert record.run["env_steps"] == [256, 512, 768] and record.optimizer["name"] == "ppo"
    assert np.all(np.diff(record.evaluations) >= 0) and record.evaluations[-1] > 0
    assert record.run["log_std"] is None  # a discrete policy has none
    loaded = RunRecord.load(record.save(tmp_path / "ppo"))
    assert loaded.optimizer == record.optimizer and loaded.final_fitness == record.final_fitness
    np.testing.assert_array_equal(loaded.mean, record.mean)


def test_errors():
    with pytest.raises(OptimizerError, match="episodic landscapes.*'donut' is not one"):
        train("trpo", landscapes.get("donut"), 2)
    cartpole = landscapes.get("jax:CartPole-v1")
    with pytest.raises(OptimizerError, match="unknown policy-gradient method 'a2c'; valid: trpo, ppo"):
        train("a2c", cartpole, 2)
    with pytest.raises(OptimizerError, match="trpo takes TRPOSettings, got PPOSettings"):
        train("trpo", cartpole, 2, settings=PPOSettings())
    with pytest.raises(OptimizerError, match=r"start must have 10 values for 'jax:CartPole-v1', got shape \(2,\)"):
        train("ppo", cartpole, 2, start=[0.0, 1.0])
    with pytest.raises(OptimizerError, match="environments must be an integer >= 1"):
        train("ppo", cartpole, 2, environments=0)


def test_sigmascope_run_trains_trpo_into_records_the_other_commands_read(tmp_path, capsys):
    """`run --optimizer trpo` writes one record per seed and the scalars of --log; `robustness`
    and `inspect` read the records; what does not apply is refused with one line, exit 2."""
    from sigmascope import cli

    out = tmp_path / "pg"
    assert cli.main(["run", "--optimizer", "trpo", "--landscape", "jax:CartPole-v1", "--iterations", "2",
                     "--seeds", "0,1", "--out", str(out), "--log", str(tmp_path / "log")]) == 0
    saved = sorted(out.glob("*.run.npz"))
    assert [p.name.split("_")[-1] for p in saved] == ["seed0.run.npz", "seed1.run.npz"]
    assert len(list((tmp_path / "log").glob("*.csv"))) == 2
    assert cli.main(["robustness", str(out), "--sigma", "0.05", "--perturbations", "5"]) == 0
    assert cli.main(["inspect", str(saved[0])]) == 0
    capsys.readouterr()
    for argv, message in (
        (["--landscape", "donut"], "'donut' is not one"),
        (["--landscape", "jax:CartPole-v1", "--sigma", "0.1"], "--sigma does not apply to trpo"),
        (["--landscape", "jax:CartPole-v1", "--population-every", "2"], "--population-every does not apply"),
    ):
        assert cli.main(["run", "--optimizer", "trpo", *argv, "--out", str(tmp_path / "x")]) == 2
        assert message in capsys.readouterr().err
    assert cli.main(["run", "--resume", str(out)]) == 0  # resumable as ES runs: both seeds are finished
    assert "every run is finished already" in capsys.readouterr().out


@pytest.mark.slow
@pytest.mark.parametrize("method", ["ppo", "trpo"])
def test_both_solve_gymnasiums_inverted_pendulum(method):
    """gym:InvertedPendulum-v5 (MuJoCo, 1000 steps) with a 4-16-1 policy, baselines' MuJoCo
    settings and normalization (the landscape's observation statistics, returns as
    VecNormalize): within 40 updates (of 2048 steps for PPO, 1024 for TRPO) the mean policy
    returns 1000 three iterations in a row, and that policy returns at least 950 on average
    over 10 fresh episodes, scored by the landscape the record restores (its statistics). The
    start falls within 20 steps.

    Measured, seeds 0-5, the first iteration whose mean returned 1000 (the third in a row):
    PPO 14-19 (16-22), where without the normalization it needed 34-38 (36-42, seeds 0-3);
    TRPO 14-20 (16-24), 18-21 (20-23) without (benchmarks/RESULTS.md)."""
    require_module("mujoco", "mujoco")
    landscape = landscapes.get("gym:InvertedPendulum-v5", {"hidden": [16], "squash": False,
                                                           "normalize_observations": True})
    record = train(method, landscape, 40, seed=0, start=landscape.task.policy.initial_uniform(seed=0),
                   stop_at=1000.0, stop_patience=3)
    assert record.run["stopped_early"], (method, record.fitness)
    restored = landscapes.for_record(record)
    returns = np.asarray(restored.fitness(np.repeat(record.final_mean[None], 10, 0), jax.random.key(7)))
    assert returns.mean() >= 950, (method, returns)
    assert record.fitness[0] < 20


@pytest.mark.slow
@pytest.mark.parametrize("method, iterations, kept", [("trpo", 60, 0.85), ("ppo", 30, 0.75)])
def test_both_improve_pendulum(method, iterations, kept):
    """jax:Pendulum-v1 with a 3-16-1 policy, about 61,000 environment steps, returns normalized
    as baselines' VecNormalize does (the defaults): the final policy's mean return over 20 fresh
    episodes is above ``kept`` times the start's (returns are negative: a cost that shrank by at
    least 15 % for TRPO, 25 % for PPO).

    The thresholds hold for every one of seeds 0-5, not only for the seed tested, because a CPU
    with other vector units rounds differently and so plays another draw of the same
    distribution. Measured, final cost over the start's: TRPO 0.10-0.17 for five seeds and 0.79
    for seed 4 (median 0.14; 0.32-0.63 without the normalization), PPO 0.66-0.69 (median 0.68;
    0.68-0.85 without), benchmarks/RESULTS.md."""
    landscape = landscapes.get("jax:Pendulum-v1", {"hidden": [16], "squash": False})
    start = landscape.task.policy.initial_uniform(seed=0)
    record = train(method, landscape, iterations, seed=0, start=start)
    before, after = (float(np.mean(np.asarray(landscape.fitness(np.repeat(theta[None], 20, 0), jax.random.key(7)))))
                     for theta in (start, record.final_mean))
    assert after > kept * before, (method, before, after)


def test_a_normalizing_landscapes_statistics_learn_from_the_rollouts_and_travel_with_the_record():
    """gym:CartPole-v1 with normalize_observations: the running statistics count every observation
    the training batches saw (none from scoring the mean), and the record keeps them, so the
    landscape restored from it scores the final mean with the statistics it was trained with."""
    landscape = landscapes.get("gym:CartPole-v1", {"normalize_observations": True})
    settings = PPOSettings(nsteps=128, nminibatches=4, noptepochs=1)
    record = train("ppo", landscape, 2, seed=0, settings=settings, environments=2)
    state = record.landscape_state["normalizer"]
    assert state["count"] == pytest.approx(2 * 128, abs=0.1)  # (the normalizer starts from a count of 0.01)
    assert record.run["env_steps"][-1] == 256
    restored = landscapes.for_record(record)
    np.testing.assert_allclose(restored.task.normalizer.frozen()[0], landscape.task.normalizer.frozen()[0])


def test_a_run_stops_at_a_common_return_as_the_es_runs_do():
    """stop_at with patience 2 on CartPole: the record ends at the first iteration t >= 1 after
    two means in a row returned at least 100, that mean is the final one, and t < the budget."""
    landscape = landscapes.get("jax:CartPole-v1", {"hidden": [16]})
    record = train("ppo", landscape, 20, seed=0, start=landscape.task.policy.initial_uniform(seed=0),
                   settings=PPOSettings(nsteps=512, nminibatches=8, noptepochs=4), stop_at=100.0, stop_patience=2)
    t = record.iterations
    assert t < 20 and record.run["stopped_early"] and record.optimizer["iterations"] == 20
    assert record.final_fitness >= 100 and record.fitness[t - 1] >= 100  # two in a row: t - 1 and t
    assert not np.any((record.fitness[1:t - 1] >= 100) & (record.fitness[2:t] >= 100))  # none earlier
