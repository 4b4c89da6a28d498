"""The command line: list, run, inspect, reproduce; bad usage exits 2 with no traceback."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from sigmascope import cli


def sigmascope(*args, **environment):
    """Run the real console entry point in a fresh process (as a user would)."""
    result = subprocess.run(
        [sys.executable, "-m", "sigmascope", *args], capture_output=True, text=True, timeout=300,
        env={**os.environ, "COLUMNS": "200", **environment},
    )
    return result.returncode, result.stdout, result.stderr


def test_list_shows_every_landscape_and_optimizer(capsys):
    assert cli.main(["list"]) == 0
    out = capsys.readouterr().out
    for name in ("donut", "narrowing-path", "fleeting-peaks", "gradient-gap", "gradient-cliff",
                 "openai-es", "finite-difference"):
        assert name in out


def test_run_then_inspect_json(tmp_path, capsys):
    out = tmp_path / "runs"
    code = cli.main(["run", "--landscape", "donut", "--optimizer", "es", "--sigma", "0.16",
                     "--learning-rate", "0.005", "--update", "adam", "--shaping", "none",
                     "--population", "20", "--iterations", "50", "--seeds", "0-2", "--out", str(out)])
    assert code == 0
    files = sorted(out.glob("*.run.npz"))
    assert len(files) == 3
    assert all(f.name.startswith("donut_openai-es_sigma0.16_lr0.005_") for f in files)
    assert [f.name.endswith(f"_seed{k}.run.npz") for k, f in enumerate(files)] == [True] * 3
    capsys.readouterr()
    assert cli.main(["inspect", str(files[1]), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["landscape"] == "donut" and summary["optimizer"] == "openai-es"
    assert summary["seed"] == 1
    config = summary["config"]
    assert (config["sigma"], config["learning_rate"], config["momentum"]) == (0.16, 0.005, 0.0)
    assert (config["population_size"], config["iterations"]) == (20, 50)
    assert len(summary["history"]["fitness"]) == 50 and len(summary["history"]["expected_fitness"]) == 50
    assert summary["history"]["evaluations"][-1] == summary["evaluations"] == 1000
    assert len(summary["mean_trajectory"]) == 51 and summary["final_mean"] == summary["mean_trajectory"][-1]
    assert isinstance(summary["final_fitness"], float) and isinstance(summary["final_expected_fitness"], float)


def test_finite_difference_with_momentum(tmp_path, capsys):
    assert cli.main(["run", "--landscape", "gradient-gap", "--optimizer", "finite-difference",
                     "--learning-rate", "0.011", "--momentum", "0.9", "--iterations", "400",
                     "--out", str(tmp_path)]) == 0
    capsys.readouterr()
    (record,) = tmp_path.glob("gradient-gap_finite-difference_lr0.011_momentum0.9_*_seed0.run.npz")
    assert cli.main(["inspect", str(record), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["config"]["momentum"] == 0.9 and summary["config"]["sigma"] is None
    assert summary["final_mean"][0] > 0.1  # crossed the gap
    assert cli.main(["inspect", str(record)]) == 0
    assert "final fitness at the mean" in capsys.readouterr().out


@pytest.mark.parametrize(
    "args, message",
    [
        (["run", "--landscape", "donuts", "--optimizer", "es", "--out", "x"],
         "unknown landscape 'donuts'; valid: donut"),
        (["run", "--landscape", "donut", "--optimizer", "cmaes2", "--out", "x"], "unknown optimizer 'cmaes2'; valid:"),
        (["run", "--landscape", "donut", "--optimizer", "es", "--sigma", "0", "--out", "x"],
         "sigma must be a finite number > 0"),
        (["run", "--landscape", "donut", "--optimizer", "es", "--population", "7", "--out", "x"], "even population"),
        (["run", "--landscape", "donut", "--optimizer", "es", "--learning-rate", "nan", "--out", "x"], "learning_rate"),
        (["run", "--landscape", "donut", "--optimizer", "fd", "--sigma", "0.1", "--out", "x"],
         "--sigma does not apply to finite-difference"),
        (["run", "--landscape", "donut", "--optimizer", "es", "--seeds", "9-3", "--out", "x"], "seeds must look like"),
        (["run", "--landscape", "donut", "--optimizer", "es", "--iterations", "0", "--out", "x"],
         "expected an integer >= 1"),
        (["run", "--landscape", "donut", "--optimizer", "es"], "--out"),
        (["reproduce", "lehman2019", "--out", "x"],
         "unknown paper 'lehman2019'; valid: kurenkov2021, kurenkov2021-massspring, kurenkov2021-rig, lehman2018, "
         "lehman2018-humanoid, maheswaranathan2019, zhang2020, zhang2020-mujoco"),
        (["reproduce", "lehman2018", "--full", "--out", "x"],
         "lehman2018 has no --full variant (recipes with one: zhang2020-mujoco)"),
        (["frobnicate"], "invalid choice"),
        (["run", "--landscape", "donut", "--optimizer", "ga", "--learning-rate", "0.1", "--out", "x"],
         "--learning-rate does not apply to ga"),
        (["run", "--landscape", "donut", "--optimizer", "es", "--epsilon", "0.1", "--out", "x"],
         "--epsilon does not apply to openai-es; it takes --learning-rate, --momentum, --population, "
         "--shaping, --sigma"),
        (["run", "--landscape", "donut", "--optimizer", "es", "--seed", "99999999999999999999", "--out", "x"],
         "seeds must be"),
        (["run", "--landscape", "donut", "--optimizer", "es", "--update", "adam", "--momentum", "0.9", "--out", "x"],
         "momentum applies to the sgd"),
    ],
)
def test_bad_usage_exits_2_with_a_message(args, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    try:
        code = cli.main(args)
    except SystemExit as exit:  # argparse's own errors exit from inside parse_args
        code = exit.code
    assert code == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not (tmp_path / "x").exists()


def test_unreadable_record_exits_2_without_traceback(tmp_path):
    broken = tmp_path / "broken.run.npz"
    broken.write_bytes(b"garbage")
    code, out, err = sigmascope("inspect", str(broken))
    assert code == 2
    assert "not a readable run record" in err and "Traceback" not in err


def test_python_dash_m_and_usage_error_in_a_real_process():
    code, out, err = sigmascope("run", "--landscape", "nope", "--optimizer", "es", "--out", "x")
    assert code == 2 and "valid: donut" in err and "Traceback" not in err
    code, out, err = sigmascope("--help")
    assert code == 0 and "reproduce" in out


def test_reproduce_writes_records_pictures_and_says_where(tmp_path):
    out = tmp_path / "results"
    code, stdout, err = sigmascope("reproduce", "lehman2018", "--out", str(out), "--seeds", "0-1",
                                   "--iterations", "300")
    assert code == 0, err
    records = sorted(out.rglob("*.run.npz"))
    assert len(records) == 18 * 2
    pictures = sorted(p.name for p in out.glob("*.png"))
    assert len(pictures) == 6 and "fig3-expected-vs-mean.png" in pictures
    for picture in out.glob("*.png"):
        assert picture.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and picture.stat().st_size > 20_000
    assert str(out) in stdout and "fig2-donut.png" in stdout
    summary = json.loads((out / "summary.json").read_text())
    assert len(summary["configurations"]) == 18 and summary["iterations"] == 300


def test_compiled_programs_are_cached_on_disk(tmp_path):
    cache = tmp_path / "cache"
    args = ("run", "--landscape", "donut", "--optimizer", "es", "--iterations", "20", "--out", str(tmp_path / "r"))
    code, _, err = sigmascope(*args, SIGMASCOPE_CACHE_DIR=str(cache))
    assert code == 0, err
    assert any(cache.iterdir())


def test_guided_es_runs_from_the_cli_on_a_synthetic_landscape(tmp_path, capsys):
    assert cli.main(["run", "--landscape", "fleeting-peaks", "--optimizer", "guided-es", "--sigma", "0.1",
                     "--alpha", "0.5", "--subspace", "1", "--population", "4", "--iterations", "30",
                     "--learning-rate", "0.05", "--out", str(tmp_path)]) == 0
    (record,) = tmp_path.glob("*.run.npz")
    capsys.readouterr()
    assert cli.main(["inspect", str(record), "--json"]) == 0
    config = json.loads(capsys.readouterr().out)["config"]
    assert config["name"] == "guided-es" and config["alpha"] == 0.5 and config["subspace"] == 1


@pytest.mark.parametrize("optimizer", ["ga", "dgs-es", "surrogate-descent", "cma-es"])
def test_every_new_optimizer_runs_from_the_cli(optimizer, tmp_path):
    assert cli.main(["run", "--landscape", "gradient-gap", "--optimizer", optimizer, "--iterations", "10",
                     "--out", str(tmp_path)]) == 0
    assert len(list(tmp_path.glob("*.run.npz"))) == 1


def test_every_optimizer_runs_on_every_landscape_from_the_cli(tmp_path, capsys):
    """The optimizer issue's "done when": each registered optimizer, with its defaults, on each
    registered landscape (the five Lehman landscapes and the 1000-dimensional least-squares
    demo), through ``sigmascope run``: a readable record with finite results."""
    from sigmascope import landscapes, optimizers
    from sigmascope.optimizers import RunRecord

    failures = []
    # The synthetic ones: a MuJoCo policy of 4801 parameters would cost finite differences and
    # DGS-ES thousands of episodes per iteration (their tests are elsewhere).
    for landscape in landscapes.names("synthetic"):
        for optimizer in optimizers.names("ask-tell"):  # trpo and ppo need episodic landscapes
            out = tmp_path / landscape / optimizer
            code = cli.main(["run", "--landscape", landscape, "--optimizer", optimizer,
                             "--iterations", "2", "--out", str(out)])
            files = list(out.glob("*.run.npz"))
            if code != 0 or len(files) != 1:
                failures.append(f"{optimizer} on {landscape}: exit {code}, {len(files)} record(s)")
                continue
            record = RunRecord.load(files[0])
            dimension = landscapes.get(landscape).dimension
            if record.iterations != 2 or record.final_mean.shape != (dimension,):
                failures.append(f"{optimizer} on {landscape}: {record.iterations} iterations, "
                                f"mean of shape {record.final_mean.shape}")
            elif not (np.isfinite(record.final_fitness) and np.isfinite(record.fitness).all()):
                failures.append(f"{optimizer} on {landscape}: non-finite fitness")
    capsys.readouterr()
    assert len(landscapes.names("synthetic")) >= 6 and len(optimizers.names("ask-tell")) >= 7
    assert not failures, failures


def test_reproduce_lehman2018_humanoid_trains_es_ga_and_trpo_and_compares_their_robustness(tmp_path, monkeypatch):
    from sigmascope.recipes import lehman2018_humanoid as recipe

    monkeypatch.setattr(recipe, "STUDY_PERTURBATIONS", 8)
    monkeypatch.setattr(recipe, "REPORT", {"sigma": recipe.ES_SIGMA, "perturbations": 8})
    monkeypatch.setattr(recipe, "ELITE_CANDIDATES", 2)  # the GA's re-evaluations: 2 x 3 episodes, not 10 x 30
    monkeypatch.setattr(recipe, "ELITE_EPISODES", 3)
    out = tmp_path / "lh"
    assert cli.main(["reproduce", "lehman2018-humanoid", "--out", str(out), "--seeds", "0-1", "--iterations", "2"]) == 0
    records = sorted((out / "humanoid-200").glob("*.run.npz"))
    assert [p.name for p in records] == ["es_seed0.run.npz", "es_seed1.run.npz", "ga_seed0.run.npz", "ga_seed1.run.npz",
                                         "trpo_seed0.run.npz", "trpo_seed1.run.npz"]
    from sigmascope.optimizers import RunRecord

    loaded = RunRecord.load(records[0])
    assert loaded.landscape_state["normalizer"]["count"] > 1  # the observation statistics travel with the run
    summary = json.loads((out / "summary.json").read_text())
    assert [block["sigma"] for block in summary["robustness"]] == [recipe.ES_SIGMA, recipe.GA_SIGMA]
    comparison = summary["robustness"][0]["comparisons"][0]
    assert {comparison["a"], comparison["b"]} == {"ES", "GA"} and 0 <= comparison["mann_whitney_p"] <= 1
    pairs = [{c["a"], c["b"]} for c in summary["robustness"][0]["comparisons"]]
    assert pairs == [{"ES", "GA"}, {"ES", "TRPO"}, {"GA", "TRPO"}]
    assert [(c["claim"], c["sigma"]) for c in summary["claims"]] == [
        (claim, sigma) for claim in ("ES more robust than TRPO", "ES more robust than GA", "TRPO more robust than GA")
        for sigma in (recipe.ES_SIGMA, recipe.GA_SIGMA)]
    trpo = next(row for row in summary["training"] if row["label"] == "TRPO")
    assert trpo["env_steps"] == [1024 * n for n in trpo["iterations"]]
    assert RunRecord.load(records[-1]).landscape_state["normalizer"]["count"] >= 1024  # its own statistics
    # 2 seeds a side: the two-sided Mann-Whitney p is at least 1/3, so no claim can be held
    assert {c["verdict"] for c in summary["claims"]} <= {"not held", "undecided at 2 seeds"}
    lines = json.loads((out / "report.json").read_text())["summary"]  # each claim with its interval and p
    assert any(line.startswith(("  not held: ", "  undecided at 2 seeds: "))
               and ": ES more robust than TRPO (sigma 0.02): difference of medians, ES - TRPO = " in line
               and "95 % CI" in line for line in lines)
    assert (out / "report.html").exists()


def test_reproduce_names_every_recipe_in_its_help():
    from sigmascope import recipes

    reproduce = next(p for a in cli.build_parser()._subparsers._group_actions for n, p in a.choices.items()
                     if n == "reproduce")
    paper = next(a for a in reproduce._actions if a.dest == "paper")
    assert all(name in paper.help for name in recipes.RECIPES), paper.help


def test_the_command_freezes_the_collector_before_the_interpreter_tears_down(monkeypatch, capsys):
    from importlib.metadata import entry_points

    frozen = []
    monkeypatch.setattr(cli.gc, "freeze", lambda: frozen.append(True))
    assert cli.run(["list"]) == 0 and frozen == [True]
    assert "donut" in capsys.readouterr().out
    assert entry_points(group="console_scripts")["sigmascope"].value == "sigmascope.cli:run"


def test_every_user_error_class_is_where_the_exit_codes_look_for_it():
    """cli.USER_ERRORS names each class by its module (no import to classify an error)."""
    import importlib

    for module, name in cli.USER_ERRORS.items():
        assert issubclass(getattr(importlib.import_module(module), name), Exception), (module, name)
    from sigmascope.landscapes import LandscapeError
    from sigmascope.optimizers import RecordError
    from sigmascope.optimizers.checkpoint import CheckpointError

    for error in (LandscapeError("x"), RecordError("x"), CheckpointError("x")):
        assert cli._exit_code(error) == 2
    assert cli._exit_code(PermissionError("x")) == 1 and cli._exit_code(KeyError("x")) is None
