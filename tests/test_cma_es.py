"""CMA-ES through pycma: maximizes, honours our seed, leaves numpy's global generator alone, and
stops on pycma's own termination criteria with its record."""

import math

import numpy as np
import pytest
from record_checks import assert_same_record

from sigmascope import cli, landscapes, optimizers
from sigmascope.optimizers import CMAES, OptimizerError
from sigmascope.optimizers.records import RunRecord

# What pycma's es.stop() may say on a run that has converged (or cannot go on).
PYCMA_CRITERIA = {"tolfun", "tolfunhist", "tolfunrel", "tolx", "tolxstagnation", "tolstagnation",
                  "tolflatfitness", "tolconditioncov", "noeffectaxis", "noeffectcoord",
                  "tolupsigma", "tolfacupx"}


def bowl():
    return landscapes.Landscape(
        name="bowl", description="-|x - 1|^2", dimension=5, start=(0.0,) * 5,
        fitness_fn=lambda thetas, key: -np.sum((np.asarray(thetas) - 1.0) ** 2, axis=-1), pure_jax=False,
    )


def test_maximizes_a_bowl_to_its_top():
    record = optimizers.run(CMAES(sigma=0.5), bowl(), 150, seed=0)
    np.testing.assert_allclose(record.final_mean, np.ones(5), atol=1e-3)
    assert record.final_fitness > -1e-5 and record.sigma[-1] < record.sigma[0]  # sigma adapts


def test_same_seed_same_run_and_numpys_global_generator_untouched():
    np.random.seed(123)
    expected = np.random.rand()
    np.random.seed(123)
    a = optimizers.run(CMAES(sigma=0.3, population_size=6), bowl(), 20, seed=4)
    b = optimizers.run(CMAES(sigma=0.3, population_size=6), bowl(), 20, seed=4)
    c = optimizers.run(CMAES(sigma=0.3, population_size=6), bowl(), 20, seed=5)
    assert np.random.rand() == expected  # nothing reseeded or consumed numpy's global stream
    np.testing.assert_array_equal(a.mean, b.mean)
    assert not np.array_equal(a.mean, c.mean)


def test_separable_variant_for_many_parameters():
    big = landscapes.Landscape(
        name="big-bowl", description="-|x|^2 in 200-D", dimension=200, start=(1.0,) * 200,
        fitness_fn=lambda thetas, key: -np.sum(np.asarray(thetas) ** 2, axis=-1), pure_jax=False,
    )
    record = optimizers.run(CMAES(sigma=0.5, diagonal=True), big, 60, seed=0)
    assert record.final_fitness > 0.5 * record.fitness[0]  # -|x|^2 rises from -200
    assert record.optimizer["diagonal"] is True


def test_non_finite_fitness_is_ranked_last():
    cma = CMAES(sigma=0.3, population_size=4)
    state = cma.init(np.zeros(2), 0)
    candidates, state = cma.ask(state)
    state, info = cma.tell(state, candidates, np.array([1.0, np.nan, np.inf, 0.5]))
    assert info.nonfinite == 2 and np.all(np.isfinite(state.mean))
    np.testing.assert_array_equal(state.best_theta, candidates[0])


def test_bad_values():
    with pytest.raises(optimizers.OptimizerError, match="sigma"):
        CMAES(sigma=0.0)
    with pytest.raises(optimizers.OptimizerError, match="population_size"):
        CMAES(population_size=1)


def test_a_population_pycma_cannot_work_with_is_one_clear_error():
    """pycma's selective mirroring fails at population 2 in thousands of dimensions: an
    OptimizerError naming the setting, not pycma's traceback."""
    from sigmascope import landscapes

    big = landscapes.get("least-squares")  # 1000 dimensions
    with pytest.raises(OptimizerError, match="population_size=2"):
        optimizers.run(CMAES(sigma=0.01, population_size=2), big, 5, seed=0)


def test_the_mean_learning_rate_moves_the_mean_part_of_the_way():
    """c_m (pycma's CMA_cmean, Kurenkov & Maksudov's learning rate for CMA-ES): from the same
    population, the mean moves c_m of the way to the recombined point."""
    moved = {}
    for cmean in (1.0, 0.25):
        cma = CMAES(sigma=0.3, population_size=6, mean_learning_rate=cmean)
        state = cma.init(np.zeros(5), 7)
        candidates, state = cma.ask(state)
        state, _ = cma.tell(state, candidates, bowl().fitness(candidates))
        moved[cmean] = np.asarray(state.mean)
    np.testing.assert_allclose(moved[0.25], 0.25 * moved[1.0], rtol=1e-12)
    assert np.linalg.norm(moved[1.0]) > 0.01
    with pytest.raises(OptimizerError, match="mean_learning_rate"):
        CMAES(mean_learning_rate=0.0)
    assert CMAES(mean_learning_rate=0.5).config()["mean_learning_rate"] == 0.5


@pytest.mark.filterwarnings("error::RuntimeWarning")  # pycma's overflow warnings came before its crash
@pytest.mark.parametrize("landscape", ["donut", "narrowing-path"])
def test_a_converged_run_stops_on_pycmas_criteria_with_its_record(tmp_path, capsys, landscape):
    """Issue 34, item 7: 3000 iterations at sigma 0.1 converge in about 150; going on, sigma
    collapsed until pycma's update overflowed and its assertion failed near iteration 2400 (exit 1,
    no record). The run now ends where pycma would (``es.stop()``), with its record."""
    out = tmp_path / "runs"
    code = cli.main(["run", "--landscape", landscape, "--optimizer", "cma", "--sigma", "0.1",
                     "--iterations", "3000", "--out", str(out)])
    assert code == 0, capsys.readouterr().err
    [path] = out.glob("*.run.npz")
    record = RunRecord.load(path)
    stopped = record.run["stopped"]
    assert stopped and set(stopped) <= PYCMA_CRITERIA, stopped
    assert 0 < record.iterations < 3000 and record.optimizer["iterations"] == 3000  # ran, asked for
    assert record.arrays["evaluations"][-1] == record.iterations * record.optimizer["population_size"]
    for name in ("fitness", "expected_fitness", "sigma"):
        assert np.all(np.isfinite(record.arrays[name])), name
    assert np.isfinite(record.final_fitness) and record.final_fitness > 0.98  # the donut's rim, the path's end
    assert "stop_at" not in record.run and "stopped_early" not in record.run


def test_stopping_on_the_last_iteration_is_the_budget_and_the_same_record():
    """A run whose budget ends where pycma stops is the stopped run, array for array; it records
    no ``stopped`` (the budget ended it), and pycma's own budget (maxiter) never ends a run."""
    donut = landscapes.get("donut")
    stopped = optimizers.run(CMAES(sigma=0.1), donut, 3000, seed=1)
    assert set(stopped.run["stopped"]) <= PYCMA_CRITERIA
    exact = optimizers.run(CMAES(sigma=0.1), donut, stopped.iterations, seed=1)
    assert "stopped" not in exact.run
    for name in stopped.arrays:
        if name != "wall_time":
            np.testing.assert_array_equal(stopped.arrays[name], exact.arrays[name], err_msg=name)
    assert stopped.final_fitness == exact.final_fitness
    assert stopped.final_expected_fitness == exact.final_expected_fitness
    state = CMAES(sigma=0.1).init(np.zeros(2), 0)
    assert CMAES(sigma=0.1).stopped(state) is None  # nothing to say before the first tell
    assert math.isinf(state.memory.strategy.opts["maxiter"])


def test_a_stopped_run_interrupted_and_resumed_gives_the_uninterrupted_record(tmp_path):
    path = landscapes.get("narrowing-path")
    whole = optimizers.run(CMAES(sigma=0.1), path, 3000, seed=0)

    def interrupt(done, total):
        if done == whole.iterations - 5:
            raise KeyboardInterrupt

    checkpoint = tmp_path / "run.ckpt.npz"
    with pytest.raises(KeyboardInterrupt):
        optimizers.run(CMAES(sigma=0.1), path, 3000, seed=0, checkpoint=checkpoint, checkpoint_every=10,
                       progress=interrupt)
    resumed = optimizers.run(CMAES(sigma=0.1), path, 3000, seed=0, checkpoint=checkpoint)
    assert resumed.run["resumed_at"] == whole.iterations - 5
    assert resumed.run["stopped"] == whole.run["stopped"]
    assert_same_record(whole, resumed)


def test_a_target_and_pycmas_criteria_say_which_ended_the_run():
    """``stopped_early`` stays what it was: the target was reached; pycma's stop is ``stopped``."""
    donut = landscapes.get("donut")
    unreachable = optimizers.run(CMAES(sigma=0.1), donut, 3000, seed=0, stop_at=2.0)
    assert unreachable.run["stopped_early"] is False and unreachable.run["stopped"]
    reached = optimizers.run(CMAES(sigma=0.1), donut, 3000, seed=0, stop_at=0.5)
    assert reached.run["stopped_early"] is True and "stopped" not in reached.run
    assert reached.iterations < unreachable.iterations


def test_the_reports_curves_span_the_longest_of_runs_that_stopped_at_different_iterations():
    """Seeds stop where pycma's criteria fire, at different iterations: a method's median curves
    run to its longest run's end, not to the first run's."""
    from sigmascope.robustness import report_series

    donut = landscapes.get("donut")
    records = [optimizers.run(CMAES(sigma=0.1), donut, 3000, seed=seed) for seed in (0, 1, 2)]
    lengths = [r.iterations for r in records]
    assert len(set(lengths)) > 1 and max(lengths) < 3000, lengths
    records.sort(key=lambda r: r.iterations)  # the shortest first: the one the curves used to follow
    group = [(str(r.seed), r) for r in records]
    label = records[0].label
    [curve] = report_series.fitness_curves(group, [label], {label: "#000"}, donut, seed=0)
    assert curve["iterations"][-1] == max(lengths)  # the final mean, after the last iteration
    [learning] = report_series.learning_curves(group, [label], {label: "#000"})
    assert max(learning["evaluations"]) == max(r.evaluations[-1] for r in records)
