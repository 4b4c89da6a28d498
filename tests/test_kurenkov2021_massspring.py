"""The kurenkov2021-massspring recipe: simulations counted as the reference counts them, the
threshold, the summary, and (slow) the paper's qualitative result on a reduced budget."""

import numpy as np
import pytest

from sigmascope.optimizers import RunRecord
from sigmascope.recipes import kurenkov2021_massspring as recipe

METHODS = {method.slug: method for method in recipe.METHODS}


def _record(fitness, per, budget=100):
    """A stand-in run record whose means walked ``fitness`` (the last one is the final mean)."""
    fitness = np.asarray(fitness, dtype=float)
    steps = len(fitness) - 1
    record = RunRecord(
        landscape={"name": "massspring"}, optimizer={"name": "x"}, seed=0,
        arrays={"fitness": fitness[:-1], "expected_fitness": fitness[:-1], "sigma": np.zeros(steps),
                "evaluations": np.arange(1, steps + 1) * per, "nonfinite": np.zeros(steps, int),
                "wall_time": np.arange(steps, dtype=float), "mean": np.zeros((steps, 2)),
                "final_mean": np.zeros(2)},
        final_fitness=float(fitness[-1]), final_expected_fitness=float(fitness[-1]),
        run={"simulations_per_iteration": per, "budget": budget},
    )
    return record


def test_simulations_are_counted_per_iteration_as_the_reference_counts_them():
    assert [m.simulations_per_iteration for m in recipe.METHODS] == [1, 1, 20, 21]
    assert METHODS["guided-es"].iterations(10_000) == 476 and METHODS["vanilla-es"].iterations(10_000) == 500
    assert METHODS["gd-naive"].iterations(10_000) == recipe.GD_ITERATIONS == 2000
    record = _record([0.0, 0.1, 0.17, 0.12], per=21)
    spent, distance = recipe.learning_curve(record)
    assert spent.tolist() == [0, 21, 42, 63] and distance.tolist() == [0.0, 0.1, 0.17, 0.12]
    assert recipe.simulations_to(record) == 42  # the first mean at or beyond 0.16
    assert recipe.simulations_to(_record([0.0, 0.1], per=20)) == 100  # never: the budget
    assert recipe.last_fifth(_record(np.linspace(0, 0.9, 10), per=1)) == pytest.approx(0.85)  # 0.8 and 0.9


def test_the_threshold_is_the_papers_solved_reward_less_the_heads_start():
    from sigmascope.landscapes import massspring

    assert recipe.THRESHOLD == pytest.approx(0.385 - massspring.robot_b().positions[massspring.HEAD, 0])


def test_a_run_that_never_reaches_the_threshold_counts_as_slower_than_any_that_does():
    assert recipe._median_or_none([10, None, 30]) == 30
    assert recipe._median_or_none([10, None, None]) is None
    assert recipe._median_or_none([10, 20]) == 15


def test_reproduce_runs_every_method_within_a_tiny_budget_to_records_curves_gaits_and_a_report(
        tmp_path, monkeypatch, capsys):
    """``reproduce kurenkov2021-massspring`` end to end (the suite's one run of the recipe), two
    seeds at 60 simulations (gradient descent capped at 30 iterations): each method's
    simulations within the budget, the records, both figures, the summary and the report."""
    import json

    from sigmascope import cli

    monkeypatch.setattr(recipe, "GD_ITERATIONS", 30)
    out = tmp_path / "ms"
    assert cli.main(["reproduce", "kurenkov2021-massspring", "--out", str(out), "--seeds", "0,1",
                     "--iterations", "60"]) == 0
    assert "60 simulations per run" in capsys.readouterr().out
    saved = sorted((out / "massspring").glob("*.run.npz"))
    assert [p.name for p in saved] == [f"{slug}_seed{seed}.run.npz" for slug in ("gd-naive", "gd-toi", "guided-es",
                                                                                 "vanilla-es") for seed in (0, 1)]
    for record in map(RunRecord.load, saved):
        method = METHODS[record.run["slug"]]
        assert record.landscape["name"] == method.landscape
        assert record.iterations * method.simulations_per_iteration <= 60
        if method.slug in ("vanilla-es", "guided-es"):
            assert int(record.evaluations[-1]) == 20 * record.iterations  # 2P candidates per iteration
        assert np.isfinite(record.final_fitness)
    for picture in ("fig2-massspring.png", "massspring-gaits.png"):
        assert (out / picture).read_bytes()[:4] == b"\x89PNG"
    assert (out / "report.html").stat().st_size > 100_000
    summary = json.loads((out / "summary.json").read_text())
    assert [row["iterations"] for row in summary["methods"]] == [30, 30, 3, 2]  # 1, 1, 20 and 21 per iteration
    assert 0 <= summary["guided_vs_vanilla"]["p_one_sided"] <= 1


@pytest.mark.slow
def test_gradient_descent_needs_the_fix_and_guided_es_makes_do_without_it():
    """The paper's Figure 2 on a reduced budget, with the recipe's hyperparameters, seeds 0-9:

    - in 60 iterations gradient descent on the time-of-impact gradient walks past the threshold
      (median over seeds of its best mean) and on the naive gradient it does not;
    - after the same 1500 simulations Guided-ES, steered by the naive gradient, has walked
      further than vanilla ES: the median and the lower quartile over seeds of the farthest
      mean so far (vanilla ES leaves some initializations behind; the paper's "in-sample
      variation is low ... which is not the case for Vanilla-ES").
    """
    seeds = list(range(10))
    reduced = {"gd-naive": 60, "gd-toi": 60, "vanilla-es": 1500, "guided-es": 1500}
    farthest = {}
    for slug, budget in reduced.items():
        method = METHODS[slug]
        records = recipe.run_fused(method.optimizer(), recipe.landscapes.get(method.landscape),
                                   method.iterations(budget), seeds=seeds, starts=[recipe.start(s) for s in seeds])
        farthest[slug] = np.array([max(r.fitness.max(), r.final_fitness) for r in records])
    median = {slug: np.median(values) for slug, values in farthest.items()}
    quartile = {slug: np.quantile(values, 0.25) for slug, values in farthest.items()}
    assert median["gd-naive"] < recipe.THRESHOLD <= median["gd-toi"], median
    assert median["guided-es"] > median["vanilla-es"], farthest
    assert quartile["guided-es"] > quartile["vanilla-es"] + 0.02, farthest
