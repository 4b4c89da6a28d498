"""``reproduce zhang2020`` (Zhang et al. 2020, Figure 1): the recipe runs every method on every
task at a small budget, writes its records, figures, summary and report, and its claims
follow the rules of issue 36 (a run that never reaches a threshold is censored at the budget)."""

import json

import numpy as np
import pytest
from needed_tools import require_module
from scipy import stats

from sigmascope import cli, landscapes
from sigmascope.landscapes.mujoco.policy import Policy
from sigmascope.optimizers import RunRecord
from sigmascope.recipes import zhang2020


def _tasks(mountaincar: dict[str, list[int | None]], budget=500, cartpole=(3, 4, 5, 6, 7, 8),
           pendulum=((-200.0, -190.0, -210.0, -205.0, -195.0), (-900.0, -800.0, -850.0, -950.0, -700.0))):
    """Summary rows as ``summarize`` makes them: per method each seed's iterations to the
    threshold (None: never, then the budget), CartPole's (every method alike), Pendulum's final
    returns of DGS-ES and ES."""
    def rows(iterations):
        return [{"label": label, "iterations_to_threshold": [budget if n is None else n for n in seeds],
                 "reached_threshold": [n is not None for n in seeds]} for label, seeds in iterations.items()]

    pendulum_rows = [{"label": label, "final_returns": list(values)}
                     for label, values in zip(("DGS-ES", "ES", "ASEBO"), (*pendulum, [-500.0] * 5))]
    return [{"slug": "cartpole", "methods": rows({label: cartpole for label in ("DGS-ES", "ES", "ASEBO")})},
            {"slug": "pendulum", "methods": pendulum_rows},
            {"slug": "mountaincar", "methods": rows(mountaincar)},
            {"slug": "mountaincar-scaled", "methods": rows({"DGS-ES": [3] * 5, "ES": [3] * 5, "ASEBO": [9] * 5})}]


NEVER = [None] * 5


def test_the_claims_censor_a_threshold_never_reached():
    """Every claim through ``sigmascope.recipes.claims``: MountainCar's three (DGS-ES within 500,
    and in fewer iterations than ES and than ASEBO, never reaching censored at the budget),
    CartPole's one per method, Pendulum's."""
    found = zhang2020.claims(_tasks({"DGS-ES": [40, 50, 45, 42, 60], "ES": NEVER, "ASEBO": NEVER}), 500)
    assert len(found) == 10 and [c["claim"].split(":")[0] for c in found[:6]] == ["mountaincar"] * 3 + [
        "mountaincar-scaled"] * 3
    verdicts = [c["verdict"] for c in found]
    # 5 of 5 reaching: the two-sided sign test's p is 1/16, not below 0.05; against censored
    # ES and ASEBO Gehan's exact p is 2/252 and the ratio's interval unbounded above
    assert verdicts[:3] == ["undecided at 5 seeds", "held", "held"] and found[1]["ci95"][1] is None
    assert verdicts[4:6] == ["undecided at 5 seeds", "held"]  # scaled: ES ties DGS-ES at 3, ASEBO is slower
    assert verdicts[6:9] == ["held"] * 3  # CartPole: 6 of 6 reach 200
    assert verdicts[9] == "held" and found[9]["estimate"] == pytest.approx(-200.0 + 850.0)
    never = zhang2020.claims(_tasks({"DGS-ES": NEVER, "ES": NEVER, "ASEBO": NEVER}), 500)
    assert never[0]["verdict"] == "not held" and never[1]["estimate"] is None
    late = zhang2020.claims(_tasks({"DGS-ES": [700] * 5, "ES": NEVER, "ASEBO": NEVER}, budget=1000), 1000)[0]
    assert late["no_effect"] == 500 and late["verdict"] == "not held"  # within 500: the paper's claim
    slower = zhang2020.claims(_tasks({"DGS-ES": [40] * 5, "ES": [30] * 5, "ASEBO": NEVER}), 500)[1]
    assert slower["estimate"] == pytest.approx(0.75) and slower["verdict"] == "not held"
    swapped = zhang2020.claims(_tasks({"DGS-ES": [1] * 5, "ES": [2] * 5, "ASEBO": [2] * 5},
                                      pendulum=([-900.0] * 5, [-200.0] * 5)), 500)[9]
    assert swapped["verdict"] == "not held"
    assert zhang2020.first_reaching(np.array([0.0, 89.9, 90.0, 95.0]), 90.0) == 2
    assert zhang2020.first_reaching(np.array([0.0, 89.9]), 90.0) is None


def test_the_starts_are_pytorchs_default_initialization():
    """Every weight and bias of a layer uniform in +-1 / sqrt(fan_in) (scipy's KS test against
    that uniform law), a different draw per seed."""
    policy = Policy((3, 16, 1))
    draws = np.stack([policy.initial_uniform(seed) for seed in range(200)])
    first = draws[:, :3 * 16 + 16].ravel() * np.sqrt(3)  # layer 1 (fan-in 3), scaled to U(-1, 1)
    second = draws[:, 3 * 16 + 16:].ravel() * np.sqrt(16)  # layer 2 (fan-in 16)
    for values in (first, second):
        assert np.abs(values).max() <= 1 and stats.kstest(values, stats.uniform(-1, 2).cdf).pvalue > 1e-3
    assert not np.allclose(draws[0], draws[1])


@pytest.mark.slow
def test_reproduce_zhang2020_at_a_small_budget(tmp_path):
    """Two seeds, 12 iterations, in this process (the session's compiled programs): every file,
    the records rebuild their landscapes, and two of the paper's results that show this early:
    DGS-ES balances CartPole (200) and, with scaled observations, solves MountainCar (90);
    ES (32 candidates of sigma 0.1) does not leave MountainCar's flat region on raw observations."""
    out = tmp_path / "z"
    assert cli.main(["reproduce", "zhang2020", "--out", str(out), "--iterations", "12", "--seeds", "0,1"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert [p.name for p in sorted(out.glob("fig1-*.png"))] == [
        "fig1-cartpole.png", "fig1-mountaincar-scaled.png", "fig1-mountaincar.png", "fig1-pendulum.png"]
    assert (out / "report.html").stat().st_size > 0
    saved = sorted(out.glob("*/*.run.npz"))
    assert len(saved) == 4 * 3 * 2
    rows = {(t["slug"], r["label"]): r for t in summary["tasks"] for r in t["methods"]}
    assert rows["cartpole", "DGS-ES"]["episodes_per_iteration"] == 7 * (4 * 16 + 16 + 16 * 2 + 2)  # M d
    assert rows["cartpole", "ES"]["episodes_per_iteration"] == 32
    assert rows["pendulum", "ASEBO"]["episodes_per_iteration"] == 200
    assert rows["cartpole", "DGS-ES"]["median_reached_threshold"]
    assert rows["mountaincar-scaled", "DGS-ES"]["median_reached_threshold"]
    assert not rows["mountaincar", "ES"]["median_reached_threshold"]
    assert [c["held"] in (True, False) for c in summary["claims"]] == [True] * 10
    assert all(c["verdict"] in ("held", "not held", "undecided at 2 seeds") for c in summary["claims"])
    report = json.loads((out / "report.json").read_text())  # the claims are in the report too
    assert report["claims"] == summary["claims"]
    lines = [line for line in report["summary"] if line.startswith(("  held: ", "  not held: ", "  undecided"))]
    assert len(lines) == 10 and all("95 % CI" in line for line in lines)
    record = RunRecord.load(out / "mountaincar-scaled" / "dgs-es_seed1.run.npz")
    rebuilt = landscapes.from_config(record.landscape)
    assert rebuilt.name == "jax:MountainCarContinuous-v0/scaled-observations"
    assert rebuilt.constants == record.landscape["constants"] and "observation_scaling" in rebuilt.constants
    assert record.run["task"] == "mountaincar-scaled" and np.isfinite(record.run["final_return"])


def test_the_mujoco_recipe_adds_hopper_only_with_full():
    from sigmascope.recipes import zhang2020_mujoco as mujoco

    default, full = mujoco.configurations(), mujoco.configurations(full=True)
    assert {c.task.slug for c in default} == {"invertedpendulum", "reacher"}
    assert {c.task.slug for c in full} == {"invertedpendulum", "reacher", "hopper"} and len(full) == 15
    assert {c.method.label for c in full} == {"DGS-ES", "ES", "ASEBO", "TRPO", "PPO"}
    assert mujoco.work_units([0, 1], full=True) == 15 * 2 + 1


@pytest.mark.slow
def test_reproduce_zhang2020_mujoco_at_a_small_budget(tmp_path):
    """One seed, 2 iterations of the paper's 16-unit policies on gymnasium's MuJoCo tasks, the
    three evolution strategies and TRPO and PPO: the files, what an iteration of each costs,
    the summary saying what was scaled and not run,
    and DGS-ES improving Reacher from the start's return (measured: about -60 to -9)."""
    require_module("mujoco", "mujoco")  # skips loudly outside CI, fails in CI
    out = tmp_path / "zm"
    assert cli.main(["reproduce", "zhang2020-mujoco", "--out", str(out), "--iterations", "2", "--seeds", "0"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert sorted(p.name for p in out.glob("fig2-*.png")) == ["fig2-invertedpendulum.png", "fig2-reacher.png"]
    assert len(list(out.glob("*/*.run.npz"))) == 2 * 5 and (out / "report.html").exists()
    rows = {(t["slug"], r["label"]): r for t in summary["tasks"] for r in t["methods"]}
    assert rows["reacher", "DGS-ES"]["episodes_per_iteration"] == 7 * (10 * 16 + 16 + 16 * 2 + 2)
    assert rows["invertedpendulum", "ASEBO"]["episodes_per_iteration"] == 200
    assert rows["reacher", "TRPO"]["env_steps_per_iteration"] == 1024
    assert rows["reacher", "PPO"]["env_steps_per_iteration"] == 2048
    reacher = rows["reacher", "DGS-ES"]["median_return_at"]
    assert reacher["2"] > reacher["0"] + 20
    assert summary["scaled"] and "DDPG" in summary["not_run"] and not summary["full"]
    assert [c["verdict"] for c in summary["claims"]] == ["undecided at 1 seed"] * 5  # no test at 1 seed


def test_the_mujoco_claims_censor_and_take_every_baseline():
    from sigmascope.recipes import zhang2020_mujoco as mujoco

    def rows(iterations, finals):
        return [{"label": label, "iterations_to_threshold": [15 if n is None else n for n in seeds],
                 "reached_threshold": [n is not None for n in seeds], "final_returns": list(finals[label])}
                for label, seeds in iterations.items()]

    labels = ("DGS-ES", "ES", "ASEBO", "TRPO", "PPO")
    never = [None] * 5
    reacher = {"DGS-ES": [-11.0, -12.0, -11.5, -11.2, -11.8],
               **{label: [-14.0, -13.0, -13.5, -14.2, -13.8] for label in labels[1:]}}
    tasks = [{"slug": "invertedpendulum", "methods": rows(
                 {"DGS-ES": [8, 9, 10, 9, 8], **{label: never for label in labels[1:]}},
                 {label: [1000.0] * 5 for label in labels})},
             {"slug": "reacher", "methods": rows({label: never for label in labels}, reacher)}]
    found = mujoco.claims(tasks)
    assert [c["claim"].split(" than ")[-1] for c in found[:4]] == ["ES", "ASEBO", "TRPO", "PPO"]
    assert all(c["verdict"] == "held" and c["ci95"][1] is None for c in found[:4])  # the others censored
    assert found[4]["claim"] == "reacher: DGS-ES's final return is above ES's" and found[4]["verdict"] == "held"


def test_the_default_seed_counts_are_the_fewest_that_decide():
    """The recipes' defaults against the measured runs' shape: CartPole's "every run reaches 200"
    needs 6 runs (the sign test's p is 1/16 at 5), and InvertedPendulum's claims, with one
    DGS-ES run of 5 not balancing within 15 iterations (seed 1, measured), are undecided at 5
    seeds and held at 6 (the bootstrap interval reaches 1 at 5)."""
    from sigmascope.recipes import zhang2020_mujoco as mujoco

    assert len(zhang2020.DEFAULT_SEEDS) == 6 and len(mujoco.DEFAULT_SEEDS) == 6
    for seeds, expected in ((5, "undecided at 5 seeds"), (6, "held")):
        reached = zhang2020.reaching("all reach", {"label": "ES", "iterations_to_threshold": [9] * seeds,
                                                   "reached_threshold": [True] * seeds}, 500)
        assert reached["verdict"] == expected

    def rows(dgs):
        return [{"label": label, "iterations_to_threshold": [15 if n is None else n for n in seeds],
                 "reached_threshold": [n is not None for n in seeds], "final_returns": [-12.0] * len(seeds)}
                for label, seeds in {"DGS-ES": dgs, "ES": [None] * len(dgs)}.items()]

    measured = [8, None, 9, 6, 13, 6]  # DGS-ES's iterations to 1000, seeds 0-5 (benchmarks/RESULTS.md)
    for seeds, expected in ((5, "undecided at 5 seeds"), (6, "held")):
        tasks = [{"slug": "invertedpendulum", "methods": rows(measured[:seeds])},
                 {"slug": "reacher", "methods": rows(measured[:seeds])}]
        claim = mujoco.claims(tasks)[0]
        assert claim["verdict"] == expected and claim["p_value"] < 0.05
