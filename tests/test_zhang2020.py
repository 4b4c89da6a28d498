"""``reproduce zhang2020`` (Zhang et al. 2020, Figure 1): the recipe runs every method on every
task at a small budget, writes its records, figures, summary and report, and its claims
follow the rules the issue gives (a run that never reaches a threshold counts as the budget)."""

import json

import numpy as np
import pytest
from needed_tools import require_module
from scipy import stats

from sigmascope import cli, landscapes
from sigmascope.landscapes.mujoco.policy import Policy
from sigmascope.optimizers import RunRecord
from sigmascope.recipes import zhang2020


def _tasks(mountaincar: dict[str, int | None], cartpole_reached=True, pendulum=(-200.0, -900.0)):
    """Summary rows as ``summarize`` makes them: MountainCar iterations to 90 per method (None:
    never), CartPole reached or not, Pendulum's final medians of DGS-ES and ES."""
    def rows(iterations):
        return [{"label": label, "median_reached_threshold": n is not None,
                 "iterations_to_threshold_of_median": 500 if n is None else n} for label, n in iterations.items()]

    pendulum_rows = [{"label": label, "final_return_median": value}
                     for label, value in zip(("DGS-ES", "ES", "ASEBO"), (*pendulum, -500.0))]
    cartpole_rows = [{"label": label, "median_reached_threshold": cartpole_reached}
                     for label in ("DGS-ES", "ES", "ASEBO")]
    return [{"slug": "cartpole", "methods": cartpole_rows}, {"slug": "pendulum", "methods": pendulum_rows},
            {"slug": "mountaincar", "methods": rows(mountaincar)},
            {"slug": "mountaincar-scaled", "methods": rows({"DGS-ES": 3, "ES": 3, "ASEBO": 9})}]


def test_the_claims_count_a_threshold_never_reached_as_the_budget():
    held = [c["held"] for c in zhang2020.claims(_tasks({"DGS-ES": 40, "ES": None, "ASEBO": None}), 500)]
    assert held == [True, False, True, True]  # scaled: ES ties DGS-ES at 3, not fewer
    assert not zhang2020.claims(_tasks({"DGS-ES": None, "ES": None, "ASEBO": None}), 500)[0]["held"]
    assert not zhang2020.claims(_tasks({"DGS-ES": 40, "ES": 30, "ASEBO": None}), 500)[0]["held"]
    late = zhang2020.claims(_tasks({"DGS-ES": 700, "ES": None, "ASEBO": None}), 1000)[0]
    assert not late["held"] and late["iterations"] == {"DGS-ES": 700, "ES": 500, "ASEBO": 500}
    assert not zhang2020.claims(_tasks({"DGS-ES": 1, "ES": 2, "ASEBO": 2}, cartpole_reached=False), 500)[2]["held"]
    assert not zhang2020.claims(_tasks({"DGS-ES": 1, "ES": 2, "ASEBO": 2}, pendulum=(-900.0, -200.0)), 500)[3]["held"]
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
    assert [c["held"] in (True, False) for c in summary["claims"]] == [True] * 4
    lines = json.loads((out / "report.json").read_text())["summary"]  # the claims are in the report too
    assert sum(line.startswith(("  held: ", "  NOT held: ")) for line in lines) == 4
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
    assert [c["held"] in (True, False) for c in summary["claims"]] == [True, True]
