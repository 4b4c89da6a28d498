"""Optimizers of installed packages, by entry point (issue 37, item 5): the group
``sigmascope.optimizers``, listed by ``sigmascope list`` and run by ``sigmascope run``.

The packages are prebuilt and installed the way a site-packages holds them, a ``*.dist-info``
folder with ``entry_points.txt`` beside the code (``tests/data/optimizer_plugins``), on the
``PYTHONPATH`` of a subprocess: no network, no build. ``sigmascope-es-plugin`` brings the
(1+lambda)-ES of docs/extending.md; ``sigmascope-broken-plugin`` one that does not import,
one that names a class that is not an optimizer and one that tries to take the built-in name
``openai-es``."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sigmascope import landscapes, optimizers
from sigmascope.optimizers import RunRecord, registry

PLUGINS = Path(__file__).resolve().parent / "data" / "optimizer_plugins"
SIGMASCOPE = Path(sys.executable).parent / "sigmascope"


def _sigmascope(arguments, cwd):
    env = {**os.environ, "PYTHONPATH": str(PLUGINS)}
    return subprocess.run([str(SIGMASCOPE), *map(str, arguments)], capture_output=True, text=True, timeout=300,
                          cwd=cwd, env=env)


@pytest.fixture
def installed(monkeypatch):
    """The plug-in packages on this process's path, and a registry that has loaded none of them."""
    monkeypatch.syspath_prepend(str(PLUGINS))
    monkeypatch.setattr(registry, "_LOADED", {})
    return PLUGINS


def test_list_shows_the_plugin_and_one_line_per_plugin_that_cannot_be_used(tmp_path):
    listed = _sigmascope(["list"], tmp_path)
    assert listed.returncode == 0, listed.stderr
    section = listed.stdout.split("optimizers of installed packages (entry points):\n")[1]
    assert section.split()[:1] == ["one-plus-lambda"] and "Beyer & Schwefel 2002" in section
    assert "openai-es" in listed.stdout.split("optimizers:\n")[1]  # the built-ins are all still there
    warnings = listed.stderr.splitlines()
    assert len(warnings) == 3 and "Traceback" not in listed.stderr, listed.stderr
    assert all("sigmascope-broken-plugin 1.0" in line for line in warnings)
    assert "'broken-es'" in warnings[0] and "torch-es" in warnings[0]
    assert "'not-an-optimizer'" in warnings[1] and "not an Optimizer subclass" in warnings[1]
    assert "'openai-es'" in warnings[2] and "built-in" in warnings[2]


def test_run_makes_the_record_the_python_api_makes(installed, tmp_path):
    ran = _sigmascope(["run", "--optimizer", "one-plus-lambda", "--landscape", "donut", "--iterations", "3",
                       "--adaptation", "2", "--sigma", "0.2", "--out", "runs"], tmp_path)
    assert ran.returncode == 0, ran.stderr
    (path,) = sorted((tmp_path / "runs").glob("*.run.npz"))
    record = RunRecord.load(path)
    assert record.optimizer["name"] == "one-plus-lambda" and record.iterations == 3
    assert record.optimizer["adaptation"] == 2.0 and record.optimizer["sigma"] == 0.2  # its own flag, and a shared one
    from sigmascope_es_plugin import OnePlusLambda  # the plug-in itself, run in Python: the reference

    expected = optimizers.run(OnePlusLambda(adaptation=2.0, sigma=0.2), landscapes.get("donut"), 3, seed=0)
    np.testing.assert_array_equal(record.final_mean, expected.final_mean)
    assert record.final_fitness == expected.final_fitness
    # run.json keeps the plug-in's own --adaptation: --resume reads it, knowing the plug-in's flags.
    resumed = _sigmascope(["run", "--resume", "runs"], tmp_path)
    assert resumed.returncode == 0 and "every run is finished already" in resumed.stdout, resumed.stderr
    broken = _sigmascope(["run", "--optimizer", "broken-es", "--landscape", "donut", "--iterations", "3",
                          "--out", "broken"], tmp_path)
    assert broken.returncode == 2 and broken.stderr.count("\n") == 1 and "Traceback" not in broken.stderr
    assert "sigmascope-broken-plugin 1.0" in broken.stderr and not (tmp_path / "broken").exists()


def test_entry_points_are_read_only_when_asked_for_and_never_shadow_a_built_in(installed, tmp_path):
    loaded = "print(sorted(m for m in sys.modules if m.startswith('sigmascope_')))"
    probe = (f"import sys, sigmascope.optimizers as o; o.resolve('openai-es'); o.registry.description('cma'); {loaded};"
             f"o.resolve('one-plus-lambda'); {loaded}")
    quiet = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=300,
                           cwd=tmp_path, env={**os.environ, "PYTHONPATH": str(PLUGINS)})
    assert quiet.returncode == 0, quiet.stderr
    assert quiet.stdout.split("\n")[:2] == ["[]", "['sigmascope_es_plugin']"]  # built-ins read no entry point
    # openai-es is not theirs to take
    assert registry.plugin_names() == ["broken-es", "not-an-optimizer", "one-plus-lambda"]
    assert registry.resolve("openai-es") is optimizers.OpenES and "openai-es" not in registry.plugin_names()
    assert registry.resolve("one-plus-lambda").name == "one-plus-lambda"
    assert "one-plus-lambda" in registry.OPTIMIZERS  # loaded: its flags are generated with the built-ins'
    with pytest.raises(registry.PluginError, match="sigmascope-broken-plugin 1.0 does not load"):
        registry.resolve("broken-es")
    with pytest.raises(registry.UnknownNameError, match="one-plus-lambda"):  # the valid names include it
        registry.resolve("no-such-optimizer")
