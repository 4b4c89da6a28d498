"""The folder you stand in is importable for ``module:attribute`` (issue 37, item 1): a spec's
module is looked for in the app folder first (the current folder, or ``--app-dir DIR``), as
uvicorn and gunicorn do, and nowhere else does that folder reach sigmascope's imports.

The commands run through the ``sigmascope`` script, not ``python -m sigmascope``: ``-m`` puts the
current folder on ``sys.path`` itself, and would hide what this is about."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from sigmascope import landscapes
from sigmascope.landscapes import LandscapeError, trusted
from sigmascope.optimizers import RunRecord

SIGMASCOPE = Path(sys.executable).parent / "sigmascope"
TASK = '''
import jax.numpy as jnp
from sigmascope import landscapes


def sphere(x):
    return jnp.sum(x ** 2, axis=-1)


def make(dimension=2):
    return landscapes.from_function(sphere, dimension=dimension, start=[1.0] * dimension, maximize=False,
                                    name="sphere")
'''
RUN = ["run", "--landscape", "mytask:make", "--optimizer", "es", "--sigma", "0.1", "--iterations", "3"]


@pytest.fixture
def folder(tmp_path):
    """A user's folder with ``mytask.py`` in it, and nothing of it on any path."""
    task = tmp_path / "task"
    task.mkdir()
    (task / "mytask.py").write_text(TASK)
    return task


def _sigmascope(arguments, cwd):
    env = {key: value for key, value in os.environ.items() if key != "PYTHONPATH"}
    return subprocess.run([str(SIGMASCOPE), *map(str, arguments)], capture_output=True, text=True, timeout=300,
                          cwd=cwd, env=env)


def test_run_finds_the_module_in_the_current_folder_and_records_study_it_with_trust(folder):
    made = _sigmascope([*RUN, "--out", "runs"], folder)
    assert made.returncode == 0, made.stderr
    (path,) = sorted((folder / "runs").glob("*.run.npz"))
    record = RunRecord.load(path)
    assert record.landscape["reference"]["spec"] == "mytask:make" and record.iterations == 3
    # A record is a file: its code is imported only once the user names it, as before; the
    # refusal says which --trust to give.
    refused = _sigmascope(["robustness", "runs", "--sigma", "0.05", "--perturbations", "10"], folder)
    assert refused.returncode == 2 and refused.stderr.count("\n") == 1 and "--trust mytask:make" in refused.stderr
    studied = _sigmascope(["robustness", "runs", "--sigma", "0.05", "--perturbations", "10", "--baseline", "start",
                           "--json", "--trust", "mytask:make"], folder)
    assert studied.returncode == 0, studied.stderr
    row = json.loads(studied.stdout)  # one run: its row alone
    # The same function made again from the folder: the record's own final fitness, unperturbed.
    assert row["landscape"] == "sphere" and row["unperturbed"] == pytest.approx(record.final_fitness, rel=1e-12)


def test_app_dir_names_the_folder_from_elsewhere_and_a_missing_module_says_where_it_looked(folder, tmp_path):
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    missing = _sigmascope([*RUN, "--out", "runs"], elsewhere)
    assert missing.returncode == 2 and missing.stderr.count("\n") == 1, missing.stderr
    assert "No module named 'mytask'" in missing.stderr and f"in {elsewhere} " in missing.stderr
    assert "--app-dir DIR" in missing.stderr and "Traceback" not in missing.stderr
    assert not (elsewhere / "runs").exists()  # refused before --out was made
    found = _sigmascope([*RUN, "--out", "runs", "--app-dir", folder], elsewhere)
    assert found.returncode == 0, found.stderr
    assert len(list((elsewhere / "runs").glob("*.run.npz"))) == 1
    not_a_folder = _sigmascope([*RUN, "--out", "runs", "--app-dir", folder / "mytask.py"], elsewhere)
    assert not_a_folder.returncode == 2 and "is not a folder" in not_a_folder.stderr
    assert "--app-dir DIR" in _sigmascope(["report", "--help"], elsewhere).stdout


def test_report_on_records_made_from_python_in_that_folder(folder):
    script = ("import jax; jax.config.update('jax_enable_x64', True)\n"
              "import mytask\n"
              "from sigmascope import optimizers\n"
              "record = optimizers.run(optimizers.OpenES(sigma=0.1), mytask.make(), 3, seed=0)\n"
              "record.save('records/sphere.run.npz')\n")
    made = subprocess.run([sys.executable, "-c", script], cwd=folder, capture_output=True, text=True, timeout=300)
    assert made.returncode == 0, made.stderr
    reference = RunRecord.load(folder / "records" / "sphere.run.npz").landscape["reference"]
    assert reference["spec"] == "mytask:sphere" and reference["function"] is True
    refused = _sigmascope(["report", "records", "--out", "report.html", "--perturbations", "10"], folder)
    assert refused.returncode == 2 and "--trust mytask:sphere" in refused.stderr, refused.stderr
    reported = _sigmascope(["report", "records", "--out", "report.html", "--perturbations", "10", "--baseline",
                            "start", "--trust", "mytask:sphere"], folder)
    assert reported.returncode == 0, reported.stderr
    assert (folder / "report.html").stat().st_size > 1000 and (folder / "report.json").is_file()


def test_the_folder_is_on_the_path_for_the_import_alone(folder, tmp_path, monkeypatch):
    (folder / "appdir_probe.py").write_text(TASK)  # a name no other test imports
    (folder / "appdir_probe_broken.py").write_text("import no_such_dependency_of_the_probe\n")
    for name in ("appdir_probe", "appdir_probe_broken"):
        monkeypatch.delitem(sys.modules, name, raising=False)
    before = list(sys.path)
    with trusted.looked_up_in(folder):
        assert trusted.app_dir() == folder.resolve()
        made = landscapes.get("appdir_probe:make", {"dimension": 3})
        assert made.dimension == 3 and made.config()["reference"]["spec"] == "appdir_probe:make"
        # The spec's module imports a module that is missing: its own error, not the folder's.
        with pytest.raises(LandscapeError, match="No module named 'no_such_dependency_of_the_probe'") as error:
            landscapes.get("appdir_probe_broken:make")
        assert str(folder) not in str(error.value)
    assert sys.path == before and trusted.app_dir() == Path.cwd()  # the folder before it again
    with trusted.looked_up_in(tmp_path), pytest.raises(LandscapeError) as error:
        landscapes.get("nosuch_module_of_yours:make")
    looked = f"No module named 'nosuch_module_of_yours' in {tmp_path.resolve()} nor on the Python path"
    assert looked in str(error.value)
    assert "\n" not in str(error.value) and sys.path == before
    # A Ray worker makes the landscape again from the folder it was found in, wherever it stands.
    del sys.modules["appdir_probe"]
    assert trusted.app_dir() != folder.resolve() and made.rebuild().dimension == 3
    assert "appdir_probe" in sys.modules and sys.path == before
