"""The kurenkov2021 recipe's bookkeeping: every real episode counted, thresholds and curves."""

import numpy as np
import pytest

from sigmascope.optimizers import RunRecord, run
from sigmascope.recipes import kurenkov2021


def test_the_threshold_is_the_rigs_floor_plus_the_papers_one():
    assert kurenkov2021.threshold() - 1.0 == pytest.approx(1.944, abs=0.01)


def test_learning_curves_count_candidates_and_the_mean_of_every_iteration():
    from sigmascope import landscapes

    method = kurenkov2021.Method("vanilla ES", "vanilla-es", 2,
                                 {"sigma": 0.001, "shaping": "centered_ranks", "lr": 0.01, "update": "adam"})
    record = run(method.optimizer(), landscapes.get(kurenkov2021.LANDSCAPE), 3, seed=0, start=kurenkov2021.start(0))
    record.run.update({"episodes_per_iteration": method.episodes_per_iteration, "budget": 20})
    episodes, cost = kurenkov2021.learning_curve(record)
    assert episodes.tolist() == [5, 10, 15, 16]  # 2 P + 1 per iteration, then the final mean
    assert cost[0] == pytest.approx(18.0, abs=0.1)  # hanging at rest: the paper's initial cost
    assert kurenkov2021.episodes_to(record, 100.0) == 5
    assert kurenkov2021.episodes_to(record, 0.0) == 20  # never reached: the budget
    grid, steps = kurenkov2021._curves_on_a_grid([record], 20)
    assert steps.shape == (1, 20) and steps[0, 4] == cost[0] and steps[0, 19] == cost[-1]


def test_reproduce_runs_every_method_within_a_tiny_budget_to_records_curves_and_a_report(tmp_path, capsys):
    """``reproduce kurenkov2021`` end to end (the suite's one run of the recipe): 30 real
    episodes per run, each method's candidates and means within them, the records, the figure,
    the summary and the report."""
    import json

    from sigmascope import cli

    out = tmp_path / "k21"
    assert cli.main(["reproduce", "kurenkov2021", "--out", str(out), "--seeds", "0", "--iterations", "30"]) == 0
    assert "30 real episodes per run" in capsys.readouterr().out
    records = {r.run["slug"]: r for r in map(RunRecord.load, sorted((out / "pendulum").glob("*.run.npz")))}
    assert sorted(records) == ["cma-es", "guided-es", "vanilla-es"]
    for record in records.values():
        assert int(record.evaluations[-1]) + record.iterations <= 30  # candidates + means within budget
        assert np.isfinite(record.final_fitness)
    assert (out / "fig1-pendulum.png").read_bytes()[:4] == b"\x89PNG"
    assert (out / "report.html").stat().st_size > 100_000
    summary = json.loads((out / "summary.json").read_text())
    assert [row["slug"] for row in summary["methods"]] == ["guided-es", "vanilla-es", "cma-es"]
    assert all(row["episodes_to_threshold"] == [30] for row in summary["methods"])  # too small a budget


@pytest.mark.slow
def test_guided_es_beats_vanilla_es_on_a_small_budget():
    """Kurenkov & Maksudov's claim on a reduced budget: 150 real episodes, 3 seeds, the same start
    per seed, each method with the recipe's hyperparameters on the recipe's task (the simulator
    30 % off in torque constant): Guided-ES's median final cost is below vanilla ES's."""
    from sigmascope import landscapes

    task = landscapes.get(kurenkov2021.LANDSCAPE)
    methods = {method.slug: method for method in kurenkov2021.METHODS}
    budget, seeds = 150, (0, 1, 2)
    costs = {}
    for slug in ("guided-es", "vanilla-es"):
        method = methods[slug]
        steps = budget // method.episodes_per_iteration
        costs[slug] = [-run(method.optimizer(), task, steps, seed=s, start=kurenkov2021.start(s)).final_fitness
                       for s in seeds]
    assert max(costs["guided-es"] + costs["vanilla-es"]) < 18.0  # both learn from the hanging start
    assert np.median(costs["guided-es"]) < np.median(costs["vanilla-es"]), costs


@pytest.mark.slow
def test_the_comparison_runs_on_the_emulated_rig_through_the_driver(tmp_path, capsys, monkeypatch):
    """``reproduce kurenkov2021-rig``: the three methods on the emulated rig in lock-step, every
    episode the learning curves count run on the rig through the serial protocol; the recipe's
    summary and figure, and a report whose robustness study is on the MuJoCo pendulum. The link
    is lost once, in vanilla ES's run: the recipe reconnects and resumes from the checkpoint,
    running no episode twice."""
    import json

    from sigmascope import cli
    from sigmascope.hardware import driver

    episodes, real_episode = [], driver.run_episode

    def losing_the_link_once(rig, controller, steps, rate_hz):
        episodes.append(steps)
        if len(episodes) == 13 + 5:  # the 5th episode of vanilla ES's run (Guided-ES's 13 come first)
            raise driver.LinkLost("the line went quiet (this test)")
        return real_episode(rig, controller, steps, rate_hz)

    monkeypatch.setattr(driver, "run_episode", losing_the_link_once)
    out = tmp_path / "rig"
    assert cli.main(["reproduce", "kurenkov2021-rig", "--out", str(out), "--seeds", "0", "--iterations", "14"]) == 0
    records = {r.run["slug"]: r for r in map(RunRecord.load, sorted(out.glob("*/*.run.npz")))}
    assert records["vanilla-es"].run["link_losses"] == ["the line went quiet (this test)"]
    assert records["guided-es"].run["link_losses"] == records["cma-es"].run["link_losses"] == []
    summary = json.loads((out / "summary.json").read_text())
    assert summary["recipe"] == "kurenkov2021-rig"
    assert [row["slug"] for row in summary["methods"]] == ["guided-es", "vanilla-es", "cma-es"]
    # Guided-ES: 4 iterations of 3 episodes, vanilla ES 1 of 11, CMA-ES 2 of 7; then each final mean.
    counted = {"guided-es": 4 * 3 + 1, "vanilla-es": 11 + 1, "cma-es": 2 * 7 + 1}
    for slug, episodes in counted.items():  # every one run on the rig (and, in lock-step, none run twice)
        assert summary["rig_episodes_run"][f"{slug} seed 0"] == episodes
    assert (out / "fig1-pendulum.png").read_bytes()[:4] == b"\x89PNG"
    assert "scored on pendulum-swingup-tanh" in capsys.readouterr().out
    assert (out / "report.html").stat().st_size > 0
