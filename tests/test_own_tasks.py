"""Bring your own task: a function in one call, a landscape by reference (module:attribute, an
installed package's entry point), records of them that every command makes again, and a
solution found elsewhere scored as a one-point run."""

import json
import os
import subprocess
import sys

import jax.numpy as jnp
import numpy as np
import pytest

from sigmascope import cli, landscapes, optimizers
from sigmascope.landscapes import LandscapeError, functions
from sigmascope.optimizers.point import load_point, point_record

PACKAGE = '''
import jax.numpy as jnp
import numpy as np
from sigmascope import landscapes

def rastrigin(x):
    return 10 * x.shape[-1] + jnp.sum(x ** 2 - 10 * jnp.cos(2 * jnp.pi * x), axis=-1)

def numpy_sphere(x):
    return -np.sum(np.asarray(x) ** 2, axis=-1)

def make(dimension=3):
    return landscapes.from_function(rastrigin, dimension=dimension, start=[2.0] * dimension, maximize=False,
                                    name="rastrigin")

TASK = landscapes.from_function(numpy_sphere, dimension=2, start=[1.0, -1.0], name="numpy-sphere")
'''


@pytest.fixture
def package(tmp_path, monkeypatch):
    """``yourtasks``, an installed package (a dist-info with an entry point) on the path."""
    root = tmp_path / "site"
    (root / "yourtasks").mkdir(parents=True)
    (root / "yourtasks" / "__init__.py").write_text(PACKAGE)
    info = root / "yourtasks-1.2.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: yourtasks\nVersion: 1.2\n")
    (info / "entry_points.txt").write_text("[sigmascope.landscapes]\nrastrigin-3 = yourtasks:make\n")
    (info / "top_level.txt").write_text("yourtasks\n")
    monkeypatch.syspath_prepend(str(root))
    return root


def _run(arguments, root, cwd):
    env = {"PYTHONPATH": str(root), "SIGMASCOPE_CACHE_DIR": os.environ["SIGMASCOPE_CACHE_DIR"], "PATH": "/usr/bin:/bin"}
    return subprocess.run([sys.executable, "-m", "sigmascope", *arguments], capture_output=True, text=True,
                          timeout=300, cwd=cwd, env=env)


def test_a_jax_function_is_a_pure_landscape_and_a_loss_is_negated(package):
    import yourtasks

    loss = landscapes.from_function(yourtasks.rastrigin, dimension=2, maximize=False)
    assert loss.pure_jax and loss.name == "rastrigin"
    np.testing.assert_allclose(loss.fitness([[0.0, 0.0], [1.0, 1.0]]), [0.0, -2.0], atol=1e-12)
    assert "-fn" in loss.config()["constants"]["objective"]  # the record says fitness is the negated loss
    records = optimizers.run_fused(optimizers.OpenES(sigma=0.1, population_size=20, learning_rate=0.05), loss, 50,
                                   seeds=[0, 1], starts=[[0.2, -0.1]] * 2)
    assert all(r.final_fitness > loss.fitness([[0.2, -0.1]])[0] for r in records)  # towards the minimum at 0
    again = landscapes.from_config(records[0].landscape)  # made again from the record
    np.testing.assert_array_equal(np.asarray(again.fitness(records[0].final_mean[None])),
                                  np.asarray(loss.fitness(records[0].final_mean[None])))


def test_a_numpy_function_runs_ask_tell_and_a_lambda_is_refused_later_with_one_line(package):
    import yourtasks

    assert not yourtasks.TASK.pure_jax
    with pytest.raises(optimizers.OptimizerError, match="not pure JAX"):
        optimizers.run_fused(optimizers.OpenES(sigma=0.1, population_size=4), yourtasks.TASK, 3)
    record = optimizers.run(optimizers.OpenES(sigma=0.1, population_size=4), yourtasks.TASK, 3)
    assert landscapes.from_config(record.landscape).name == "numpy-sphere"
    local = landscapes.from_function(lambda x: -jnp.sum(x ** 2, axis=-1), dimension=2)
    record = optimizers.run(optimizers.OpenES(sigma=0.1, population_size=4), local, 2)
    assert landscapes.from_config(record.landscape) is local  # in the process that made it
    made_here = dict(functions.MADE_HERE)
    functions.MADE_HERE.clear()  # as in another process: a later command
    try:
        with pytest.raises(LandscapeError, match="cannot be imported"):
            landscapes.from_config(record.landscape)
    finally:
        functions.MADE_HERE.update(made_here)


def test_two_different_functions_under_one_config_are_refused_not_swapped():
    """A lambda's records are found again in the process that made them by their config alone;
    when two different functions share one (two lambdas, one name), which one a record ran on is
    unknown, so its study is refused with one line instead of using whichever was made last. The
    same code made again (a notebook cell run twice, the same captured value) is not a second
    function."""
    def made(fn):
        return landscapes.from_function(fn, dimension=3, start=[0.5] * 3, name="twice")

    def scaled(k):
        return lambda x: -k * jnp.sum(x ** 2, axis=-1)

    made_here = dict(functions.MADE_HERE)
    try:
        first = made(scaled(2.0))
        again = made(scaled(2.0))
        assert landscapes.from_config(first.config()) is again
        made(scaled(3.0))  # the same code, another captured value: another function
        with pytest.raises(LandscapeError, match="two different functions .* 'twice'.* its own name="):
            landscapes.from_config(first.config())
    finally:
        functions.MADE_HERE.clear()
        functions.MADE_HERE.update(made_here)


def test_a_function_of_the_wrong_shape_is_refused_at_once():
    with pytest.raises(LandscapeError, match=r"a batch of 3 gave shape \(3, 2\)"):
        landscapes.from_function(lambda x: x * 2.0, dimension=2)


def test_references_say_what_made_them_and_fail_with_one_line(package):
    made = landscapes.get("yourtasks:make", {"dimension": 4})
    assert made.dimension == 4
    assert made.config()["reference"] == {"spec": "yourtasks:make", "args": {"dimension": 4},
                                          "package": "yourtasks", "version": "1.2"}
    by_entry = landscapes.get("rastrigin-3")  # an installed package's entry point
    assert by_entry.dimension == 3 and by_entry.config()["reference"]["entry_point"] == "yourtasks:make"
    assert landscapes.get("donut").config().get("reference") is None  # built-ins: records unchanged
    for spec, message in [("nosuchmodule:make", "does not import: ModuleNotFoundError"),
                          ("yourtasks:missing", "has no 'missing'"),
                          ("yourtasks:rastrigin", "a reference names a Landscape or a function that returns one")]:
        with pytest.raises(LandscapeError, match=message):
            landscapes.get(spec)
    with pytest.raises(LandscapeError, match="takes no arguments"):
        landscapes.get("donut", {"x": 1})


def test_the_command_line_runs_studies_and_resumes_a_referenced_landscape(package, tmp_path):
    out = tmp_path / "runs"
    run = ["run", "--landscape", "yourtasks:make", "--landscape-args", '{"dimension": 5}', "--optimizer", "es",
           "--sigma", "0.1", "--iterations", "20", "--seeds", "0-1", "--out", str(out)]
    result = _run(run, package, tmp_path)
    assert result.returncode == 0, result.stderr
    assert json.loads((out / "run.json").read_text())["landscape_args"] == {"dimension": 5}
    # A record never makes sigmascope import the code it names: the user names it (--trust).
    refused = _run(["robustness", str(out), "--sigma", "0.05"], package, tmp_path)
    assert refused.returncode == 2 and refused.stderr.count("\n") == 1 and "--trust yourtasks:make" in refused.stderr
    study = _run(["robustness", str(out), "--sigma", "0.05", "--perturbations", "50", "--baseline", "-300",
                  "--json", "--trust", "yourtasks:make"], package, tmp_path)
    assert study.returncode == 0, study.stderr
    assert [row["landscape"] for row in json.loads(study.stdout)["runs"]] == ["rastrigin", "rastrigin"]
    refused = _run(["run", "--resume", str(out)], package, tmp_path)
    assert refused.returncode == 2 and "--trust yourtasks:make" in refused.stderr, refused.stderr
    resumed = _run(["run", "--resume", str(out), "--trust", "yourtasks:make"], package, tmp_path)
    assert resumed.returncode == 0 and "already finished" in resumed.stdout, resumed.stderr
    gone = _run(["robustness", str(out), "--sigma", "0.05", "--trust", "yourtasks:make"], tmp_path / "nothing",
                tmp_path)  # the package is gone
    assert gone.returncode == 2 and gone.stderr.count("\n") == 1
    assert "yourtasks:make" in gone.stderr and "does not import" in gone.stderr


def test_a_solution_found_elsewhere_is_scored_as_a_one_point_run(package, tmp_path):
    theta = np.full(5, 0.01)
    np.save(tmp_path / "solution.npy", theta)
    landscape = landscapes.get("yourtasks:make", {"dimension": 5})
    record = point_record(landscape, theta, source="solution.npy")
    assert record.iterations == 1 and record.final_fitness == float(landscape.fitness(theta[None])[0])
    assert record.run["runner"] == "point" and np.isnan(record.final_expected_fitness)
    np.testing.assert_array_equal(load_point(tmp_path / "solution.npy")[0], theta)
    assert cli.main(["robustness", "--landscape", "yourtasks:make", "--landscape-args", '{"dimension": 5}',
                     "--theta", str(tmp_path / "solution.npy"), "--sigma", "0.05", "--perturbations", "50",
                     "--baseline", "-300", "--out", str(tmp_path / "study.json")]) == 0
    study = json.loads((tmp_path / "study.json").read_text())
    assert study["unperturbed"] == pytest.approx(record.final_fitness) and 0 < study["score"] <= 1
    assert cli.main(["robustness", "--theta", str(tmp_path / "solution.npy"), "--sigma", "0.05"]) == 2
    (tmp_path / "matrix.npy").write_bytes(b"")
    np.save(tmp_path / "matrix.npy", np.zeros((2, 5)))
    with pytest.raises(optimizers.OptimizerError, match="one vector"):
        load_point(tmp_path / "matrix.npy")


def test_a_box_of_numpy_numbers_is_kept_as_json(package, tmp_path):
    import yourtasks

    task = landscapes.from_function(yourtasks.rastrigin, dimension=2, box=np.array([[-3, 3], [-3, 3]]))
    record = optimizers.run(optimizers.OpenES(sigma=0.1, population_size=4), task, 2)
    saved = record.save(tmp_path / "boxed")
    assert optimizers.RunRecord.load(saved).landscape["box"] == [[-3.0, 3.0], [-3.0, 3.0]]


def test_a_stateful_referenced_landscape_is_studied_from_its_record_alone(tmp_path):
    """gym: with observation statistics: the record is frozen at them, still naming its reference,
    so --theta of the record (no --landscape) studies the policy on what it was trained on."""
    spec, args = "gym:CartPole-v1", {"normalize_observations": True}
    record = optimizers.run(optimizers.OpenES(sigma=0.1, population_size=6), landscapes.get(spec, args), 2)
    frozen = landscapes.for_record(record)
    assert frozen.reference == record.landscape["reference"] and frozen.state() == record.landscape_state
    path = record.save(tmp_path / "cartpole")
    assert cli.main(["robustness", "--theta", str(path), "--sigma", "0.05", "--perturbations", "10",
                     "--out", str(tmp_path / "study.json")]) == 0


def test_run_files_of_0_2_keep_their_checkpoint_names():
    """The run id (which names a run's checkpoints) of a run file 0.2.0 wrote is the one 0.2.0
    computed: flags added since (new hyperparameters, landscape arguments) count only when given."""
    import hashlib

    from sigmascope.commands import run as command

    for optimizer in ("es", "cma", "ga", "dgs-es"):
        args = cli.build_parser().parse_args(["run", "--landscape", "donut", "--optimizer", optimizer,
                                              "--out", "unused", "--seeds", "0-1"])
        then = {key: getattr(args, key) for key in command.RUN_FILE_0_2 - {"seed", "seeds"}}
        expected = hashlib.sha256(json.dumps(then, sort_keys=True).encode()).hexdigest()[:8]
        assert command._plan(args).run_id == expected
