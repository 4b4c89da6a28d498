"""Issue 36, item 1: a study of a run does not depend on the runs it is batched with.

On landscapes whose episodes run outside JAX (``gym:``, the humanoid, the pendulum rig with
sensor noise) every episode of a robustness study is seeded from (study seed, perturbation,
repeat) alone: run A studied alone equals, bit for bit, run A's part of the same study done
beside run B, in ``perturbation_studies``, in the report's numbers and in the dynamics studies;
and the two runs' perturbation i see the same episode (common random numbers)."""

import dataclasses

import jax
import numpy as np
import pytest

from sigmascope import landscapes
from sigmascope.landscapes.mujoco import pendulum
from sigmascope.optimizers import OpenES, run
from sigmascope.robustness import perturbation_studies
from sigmascope.robustness import report as report_module
from sigmascope.robustness import runs as robust
from sigmascope.robustness.dynamics import dynamics_studies

NOISY_RIG = dataclasses.replace(pendulum.RigParameters(), sensor_noise=0.05, steps=60)
FACTORS = {"obs_noise": (0.0, 0.1), "gain": (0.8, 1.2)}  # a random factor and a model one


def gym_landscape():
    return landscapes.get("gym:Reacher-v5", {"episode_steps": 20})


def noisy_pendulum():
    return pendulum.make(rig=NOISY_RIG, hidden=(8,))


LANDSCAPES = {"gym": gym_landscape, "humanoid": lambda: landscapes.get("humanoid-200"), "pendulum": noisy_pendulum}


def two_points(landscape, scale=0.05):
    """Two policies that act (not the zero policy, whose episodes would hide a seed's effect)."""
    rng = np.random.default_rng(7)
    start = np.asarray(landscape.start, dtype=float)
    return start + scale * rng.standard_normal((2, landscape.dimension))


def same_study(alone, beside):
    assert np.array_equal(alone.unperturbed_values, beside.unperturbed_values)
    assert np.array_equal(alone.values, beside.values)


@pytest.mark.parametrize("name", sorted(LANDSCAPES))
def test_a_perturbation_study_alone_equals_its_part_of_a_batch(name):
    landscape = LANDSCAPES[name]()
    thetas = two_points(landscape, 0.01 if name == "humanoid" else 0.5)
    study = dict(perturbations=3, repeats=2, seed=5)
    (alone,) = perturbation_studies(landscape, thetas[:1], [0.05], **study)
    first, second = perturbation_studies(landscape, thetas, [0.05, 0.05], **study)
    (b_alone,) = perturbation_studies(landscape, thetas[1:], [0.05], **study)
    same_study(alone, first)
    same_study(b_alone, second)
    assert not np.array_equal(alone.values[:, 0], alone.values[:, 1])  # repeats are other episodes


def test_every_run_sees_the_same_episodes_at_a_perturbation():
    """Common random numbers: two runs at the same point score the same at every perturbation and
    repeat (their episodes are the same ones), in any batch and in any order."""
    landscape = gym_landscape()
    theta = two_points(landscape, 0.5)[0]
    one, two = perturbation_studies(landscape, [theta, theta], [0.05, 0.05], perturbations=3, repeats=2, seed=1)
    same_study(one, two)


def test_a_landscape_evaluated_per_point_ignores_its_neighbours():
    for make in LANDSCAPES.values():
        landscape = make()
        thetas = two_points(landscape, 0.01)
        words = np.asarray(jax.random.key_data(jax.random.split(jax.random.key(3), 2)))
        together = landscape.fitness_per_point(thetas, words)
        assert together[1] == landscape.fitness_per_point(thetas[1:], words[1:])[0]
        assert together[0] == landscape.fitness_per_point(thetas[:1], words[:1])[0]


@pytest.fixture(scope="module")
def gym_records():
    landscape = gym_landscape()
    return [(f"run{seed}", run(OpenES(sigma=0.1, population_size=4), landscape, 1, seed=seed)) for seed in (0, 1)]


@pytest.fixture(scope="module")
def humanoid_records():
    landscape = landscapes.get("humanoid-200")
    return [(f"run{seed}", run(OpenES(sigma=0.01, population_size=2), landscape, 1, seed=seed)) for seed in (0, 1)]


@pytest.mark.parametrize("records", ["gym_records", "humanoid_records"])
def test_the_robustness_command_scores_a_run_the_same_alone(records, request):
    """Each run at each sigma, studied with the other runs and sigmas of a command (runs sharing a
    landscape state share a batch; the humanoid's runs each have their own, so only its sigmas
    do), equals the same run at that sigma alone."""
    loaded = request.getfixturevalue(records)
    together = robust.study_runs(loaded, [0.02, 0.05], perturbations=3, repeats=2, seed=2)
    for i in (0, 1):
        (alone,) = robust.study_runs(loaded[i:i + 1], [0.05], perturbations=3, repeats=2, seed=2)
        assert alone[0][0] == together[i][1][0]
        assert np.array_equal(alone[0][1], together[i][1][1])


def test_the_report_numbers_of_a_run_do_not_depend_on_the_other_runs(gym_records):
    settings = dict(sigma=0.05, perturbations=3, repeats=2, seed=3, dynamics=FACTORS, dynamics_points=2,
                    dynamics_episodes=2)
    alone = report_module.build(gym_records[1:], **settings)
    together = report_module.build(gym_records, **settings)
    assert alone.runs[0] == together.runs[1]
    assert alone.sections[0].world.entries[0] == together.sections[0].world.entries[1]


@pytest.mark.parametrize("name", sorted(LANDSCAPES))
def test_a_dynamics_study_alone_equals_its_part_of_a_batch(name):
    landscape = LANDSCAPES[name]()
    thetas = two_points(landscape, 0.01 if name == "humanoid" else 0.5)
    factors = FACTORS
    (alone,) = dynamics_studies(landscape, thetas[1:], factors, points=2, episodes=2, seed=4)
    _, second = dynamics_studies(landscape, thetas, factors, points=2, episodes=2, seed=4)
    assert np.array_equal(alone.nominal_returns, second.nominal_returns)
    assert np.array_equal(alone.randomized, second.randomized)
    for factor in factors:
        assert np.array_equal(alone.sweeps[factor][1], second.sweeps[factor][1])


def test_the_pendulums_sensor_noise_is_drawn_per_episode_from_its_seed():
    task = pendulum.PendulumRig(NOISY_RIG, noisy_pendulum().task.task.policy)
    theta = two_points(noisy_pendulum())[0]
    thetas = np.repeat(theta[None], 3, axis=0)
    batch = task.episodes(thetas, seeds=[11, 12, 11], record=True)
    assert batch["cost"][0] == batch["cost"][2] != batch["cost"][1]  # its own seed, not its place
    alone = task.episodes(thetas[:1], seeds=[12], record=True)
    assert alone["cost"][0] == batch["cost"][1]
    assert np.array_equal(alone["current"][0], batch["current"][1])
    noiseless = pendulum.PendulumRig(dataclasses.replace(NOISY_RIG, sensor_noise=0.0), task.policy)
    assert noiseless.episodes(thetas[:1])["cost"][0] != alone["cost"][0]  # the noise is there
    # a training batch keyed as one: episode i from episode_seeds(key, P)[i], its place in that batch
    landscape, key = noisy_pendulum(), jax.random.key(8)
    whole = landscape.fitness(thetas, key)
    assert len(set(whole.tolist())) == 3
