"""The run orchestration as a library (``sigmascope.orchestration``), the ``run`` flags generated
from the optimizers' declarations (``commands.hyperparameters``) and the recipe declarations
(``sigmascope.recipes``), without argparse: 2-D landscapes, a few iterations."""

import argparse
import dataclasses
import inspect
import subprocess
import sys

import pytest
from record_checks import assert_same_record

from sigmascope import landscapes, optimizers, orchestration, recipes
from sigmascope.commands import hyperparameters
from sigmascope.commands.common import UsageError
from sigmascope.optimizers.backends import LocalBackend
from sigmascope.optimizers.base import Optimizer
from sigmascope.optimizers.records import RunRecord
from sigmascope.optimizers.registry import OPTIMIZERS
from sigmascope.orchestration import RunPlan, checkpoint_path, finished_seeds, record_name, run_id


def plan_of(out, optimizer, seeds=(0,), iterations=5, landscape="donut", **options) -> RunPlan:
    arguments = {"landscape": landscape, "optimizer": optimizer.config(), "iterations": iterations, **options}
    return RunPlan(landscape=landscape, optimizer=optimizer, seeds=tuple(seeds), iterations=iterations, out=out,
                   run_id=run_id(arguments), **options)


def es():
    return optimizers.OpenES(sigma=0.1, population_size=4, learning_rate=0.05)


def cma(**options):
    return optimizers.CMAES(sigma=0.3, population_size=6, **options)


def collect(plan, reporter=None):
    """Execute every seed of the plan; the (record, path) pairs given to ``on_record``."""
    saved = []
    orchestration.execute(plan, list(plan.seeds), LocalBackend(), lambda r, p: saved.append((r, p)), reporter)
    return saved


class Interrupting(orchestration.Reporter):
    """Ctrl-C from the progress callback when ``at`` iterations are done."""

    def __init__(self, at: int):
        self.at = at

    def seed(self, seed):
        def progress(done, total):
            if done == self.at:
                raise KeyboardInterrupt

        return progress


# 1. routing and saving


def test_pure_jax_on_both_sides_and_local_evaluation_is_fused(tmp_path):
    plan = plan_of(tmp_path, es(), seeds=(0, 1))
    saved = collect(plan)
    assert [record.seed for record, _ in saved] == [0, 1]
    for record, path in saved:
        assert record.run["runner"] == "fused"
        assert path == tmp_path / (record_name(record) + ".run.npz")
        assert path.is_file()
        loaded = RunRecord.load(path)
        assert loaded.seed == record.seed and loaded.optimizer == record.optimizer
    assert len({path for _, path in saved}) == 2
    assert not (tmp_path / "checkpoints").exists()


def test_an_optimizer_that_is_not_pure_jax_runs_ask_tell_and_its_checkpoint_goes_with_the_save(tmp_path):
    plan = plan_of(tmp_path, cma(), seeds=(0, 3), iterations=5, checkpoint_every=2)
    seen = {}

    class Watching(orchestration.Reporter):
        def seed(self, seed):
            def progress(done, total):  # called after the checkpoint due at done = 2
                if done == 2:
                    seen[seed] = checkpoint_path(plan, seed).is_file()

            return progress

    saved = []

    def on_record(record, path):
        assert not checkpoint_path(plan, record.seed).exists()  # already removed when on_record is called
        saved.append((record, path))

    orchestration.execute(plan, [0, 3], LocalBackend(), on_record, Watching())
    assert seen == {0: True, 3: True}  # there was a checkpoint to remove
    assert [record.seed for record, _ in saved] == [0, 3]
    for record, path in saved:
        assert record.run["runner"] == "ask-tell"
        assert path == tmp_path / (record_name(record) + ".run.npz") and path.is_file()
        assert RunRecord.load(path).seed == record.seed
    assert not (tmp_path / "checkpoints").exists()


# 2. finished seeds


def test_finished_seeds_are_those_of_this_very_run(tmp_path):
    plan = plan_of(tmp_path, es(), seeds=(0, 1, 2), iterations=4)
    collect(dataclasses.replace(plan, seeds=(0, 1)))
    other_sigma = plan_of(tmp_path, optimizers.OpenES(sigma=0.2, population_size=4, learning_rate=0.05),
                          seeds=(2,), iterations=4)
    other_budget = plan_of(tmp_path, es(), seeds=(3,), iterations=3)
    collect(other_sigma)
    collect(other_budget)
    (tmp_path / "x.run.npz").write_bytes(b"not a zip archive")
    (tmp_path / "nested").mkdir()
    (tmp_path / "nested" / "y.run.npz").write_bytes(b"PK\x03\x04 garbage")

    assert finished_seeds(plan, landscapes.get("donut")) == {0, 1}
    assert finished_seeds(other_sigma, landscapes.get("donut")) == {2}
    assert finished_seeds(other_budget, landscapes.get("donut")) == {3}
    assert finished_seeds(plan, landscapes.get("gradient-gap")) == set()
    assert finished_seeds(plan_of(tmp_path / "empty", es()), landscapes.get("donut")) == set()


def test_finished_seeds_of_an_optimizer_with_a_population_size_chosen_for_the_dimension(tmp_path):
    """The record keeps the population size the dimension gave (6 for CMA-ES in 2-D), the plan
    None: compared as run, a resumed run does not run its finished seeds again."""
    plan = plan_of(tmp_path, optimizers.CMAES(sigma=0.3), seeds=(0,), iterations=3)
    collect(plan)
    assert finished_seeds(plan, landscapes.get("donut")) == {0}


# 3. resume


def test_an_interrupted_ask_tell_run_resumes_to_the_uninterrupted_record(tmp_path):
    whole = collect(plan_of(tmp_path / "whole", cma(), seeds=(1,), iterations=8, checkpoint_every=3))
    plan = plan_of(tmp_path / "resumed", cma(), seeds=(1,), iterations=8, checkpoint_every=3)
    with pytest.raises(KeyboardInterrupt):
        collect(plan, Interrupting(at=5))
    assert checkpoint_path(plan, 1).is_file()
    assert not list(plan.out.glob("*.run.npz"))  # no record of an unfinished run
    assert finished_seeds(plan, landscapes.get("donut")) == set()

    (resumed, path), = collect(plan)
    assert resumed.run["resumed_at"] == 5
    assert not checkpoint_path(plan, 1).exists()
    (uninterrupted, whole_path), = whole
    assert path.name == whole_path.name
    assert_same_record(RunRecord.load(whole_path), RunRecord.load(path))
    assert_same_record(uninterrupted, resumed)
    assert finished_seeds(plan, landscapes.get("donut")) == {1}


# 4. the generated flags


def test_every_command_line_hyperparameter_of_every_optimizer_has_a_flag():
    declared = hyperparameters.flags()
    for name, cls in OPTIMIZERS.items():
        for field in dataclasses.fields(cls):
            if not field.metadata.get("command_line"):
                continue
            assert field.name in declared, (name, field.name)
            flag = declared[field.name]
            if not cls.uses_update_rule and field.name in ("learning_rate", "momentum", "update"):
                assert name not in flag.owners, (name, field.name)
                continue
            assert name in flag.owners, (name, field.name)
            assert flag.flag == (field.metadata["flag"] or "--" + field.name.replace("_", "-")), (name, field.name)
    # each owner has the field
    for flag in declared.values():
        for owner in flag.owners:
            assert flag.argument in {f.name for f in dataclasses.fields(OPTIMIZERS[owner])}


def namespace(declared, **given):
    values = {flag.dest: None for flag in declared.values()}
    assert set(given) <= set(values)
    return argparse.Namespace(**{**values, **given})


def test_a_flag_of_another_optimizer_is_a_usage_error_naming_it():
    declared = hyperparameters.flags()
    assert "openai-es" not in declared["truncation"].owners
    with pytest.raises(UsageError, match="--truncation") as error:
        hyperparameters.chosen(namespace(declared, truncation=3), optimizers.OpenES, declared)
    assert "--sigma" in str(error.value)  # and what it does take
    assert hyperparameters.chosen(namespace(declared, truncation=3), optimizers.GeneticAlgorithm, declared) == \
        {"truncation": 3}
    assert hyperparameters.chosen(namespace(declared, sigma=0.2), optimizers.OpenES, declared) == {"sigma": 0.2}
    with pytest.raises(UsageError, match="--learning-rate"):  # the GA has no update rule
        hyperparameters.chosen(namespace(declared, learning_rate=0.1), optimizers.GeneticAlgorithm, declared)


def test_the_help_of_alpha_tells_each_of_its_meanings():
    text = hyperparameters.flags()["alpha"].help()
    guided, dgs = (dataclasses.fields(cls) for cls in (optimizers.GuidedES, optimizers.DGSES))
    guided_help = next(f for f in guided if f.name == "alpha").metadata["help"]
    dgs_help = next(f for f in dgs if f.name == "alpha").metadata["help"]
    assert guided_help != dgs_help
    assert f"guided-es: {guided_help}" in text
    assert f"dgs-es: {dgs_help}" in text


def test_the_help_of_update_gives_the_default_of_dgs_es():
    text = hyperparameters.flags()["update"].help()
    assert optimizers.DGSES().update == "adam" and Optimizer.__dataclass_fields__["update"].default == "sgd"
    assert "dgs-es adam" in text
    assert "default sgd" in text  # the others'
    assert "dgs-es sgd" not in text


# 5. run ids


def test_run_id_depends_on_the_arguments_not_their_order():
    arguments = {"landscape": "donut", "optimizer": "openai-es", "sigma": 0.1, "iterations": 5, "mean_every": 1}
    reordered = dict(reversed(list(arguments.items())))
    assert list(reordered) != list(arguments)
    assert run_id(reordered) == run_id(arguments)
    for key, value in {"sigma": 0.2, "iterations": 6, "landscape": "gradient-gap", "mean_every": None}.items():
        assert run_id({**arguments, key: value}) != run_id(arguments), key


# 6. the recipe declarations


@pytest.mark.parametrize("name", sorted(recipes.RECIPES))
def test_a_recipe_declaration_matches_its_module(name):
    declared = recipes.RECIPES[name]
    assert declared.name == name
    module = declared.load()
    assert module.NAME == name
    takes = "backend" in inspect.signature(module.run_all).parameters
    assert declared.takes_backend == takes


def test_importing_the_recipes_imports_no_recipe():
    modules = [f"sigmascope.recipes.{recipe.module}" for recipe in recipes.RECIPES.values()]
    code = ("import sys, sigmascope.recipes\n"
            f"loaded = [m for m in {modules!r} if m in sys.modules]\n"
            "assert 'sigmascope.recipes.lehman2018' not in sys.modules, loaded\n"
            "assert not loaded, loaded\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
