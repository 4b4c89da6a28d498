"""Kurenkov & Maksudov's Algorithm 2 from the command line and the Python API: the surrogate's
simulator steps take the run's own update rule and learning rate (their code refuses Adam
there), not the registered landscape's Adam at 1e-3, and the record says which."""

import numpy as np
import optax
import pytest

from sigmascope import cli, landscapes, optimizers
from sigmascope.landscapes.base import LandscapeError
from sigmascope.landscapes.mujoco import pendulum
from sigmascope.optimizers.run_setup import landscape_for

pytest.importorskip("mujoco")


def guided(**hyperparameters):
    return optimizers.GuidedES(sigma=0.002, alpha=0.5, subspace=1, population_size=2, **hyperparameters)


def test_the_steps_take_the_runs_rule_and_the_record_names_it():
    registered = landscapes.get("pendulum-swingup-steps")
    assert registered.constants["simulator_rule"] == "adam 0.001"  # outside a run
    adapted = landscape_for(guided(update="sgd", learning_rate=0.01), registered)
    assert adapted.constants["simulator_rule"] == "sgd 0.01"
    assert adapted.tags == registered.tags and adapted.rebuild is registered.rebuild
    theta = np.asarray(registered.start)
    policy, simulator = adapted.task.task.policy, pendulum.SURROGATE_DEFAULTS
    expected = pendulum.simulator_steps(theta, policy, simulator, rule=optax.sgd(0.01))
    np.testing.assert_allclose(np.asarray(adapted.surrogate_gradient(theta, None)), np.asarray(expected),
                               rtol=1e-5, atol=1e-9)
    assert not np.allclose(np.asarray(registered.surrogate_gradient(theta, None)), np.asarray(expected))
    # A run's own learning rate (swept) is the one its steps take.
    swept = landscape_for(guided(update="sgd", learning_rate=0.01), registered, {"learning_rate": 0.03})
    assert swept.constants["simulator_rule"] == "sgd 0.03"
    # An optimizer that reads no surrogate leaves the landscape as it is.
    assert landscape_for(optimizers.OpenES(sigma=0.01, population_size=2), registered) is registered


def test_sigmascope_run_passes_its_rule_and_the_record_reads_back(tmp_path, capsys):
    out = tmp_path / "steps"
    assert cli.main(["run", "--landscape", "pendulum-swingup-steps", "--optimizer", "guided-es", "--update", "sgd",
                     "--learning-rate", "0.01", "--sigma", "0.002", "--population", "2", "--subspace", "1",
                     "--iterations", "1", "--out", str(out)]) == 0
    (path,) = optimizers.find_records([out])
    record = optimizers.RunRecord.load(path)
    assert record.landscape["constants"]["simulator_rule"] == "sgd 0.01"
    # Read back: the registered fitness, a surrogate that refuses to step with a rule it cannot make.
    readback = landscapes.for_record(record)
    assert readback.constants["simulator_rule"] == "sgd 0.01"
    np.testing.assert_array_equal(np.asarray(readback.fitness(record.final_mean[None])),
                                  [record.final_fitness])
    with pytest.raises(LandscapeError, match="its run's own rule \\(sgd 0.01\\)"):
        readback.surrogate_gradient(record.final_mean, None)
    capsys.readouterr()
    assert cli.main(["robustness", str(out), "--sigma", "0.001", "--perturbations", "3"]) == 0
