"""The core install: ``pip install sigmascope`` with no extras, in an environment of its own.

It installs one top-level package, ``sigmascope``, and none of the optional parts; every command
and API that needs an extra exits 2 (or raises ``MissingExtraError``) with one line naming the
exact ``pip install``. ``.ci/run`` builds that environment (``.venv-core``, a non-editable
install) and runs the main job in it; these tests fail in CI without it and skip, loudly,
outside CI. SIGMASCOPE_CORE_VENV points them at another core-only environment.
"""

import os
import subprocess
from pathlib import Path

import pytest
from needed_tools import ROOT, require

CORE = Path(os.environ.get("SIGMASCOPE_CORE_VENV", ROOT / ".venv-core"))
RECORD = ROOT / "tests" / "data" / "records-v1" / "donut-openai-es-seed3.run.npz"
OPTIONAL_MODULES = ("mujoco", "gymnasium", "gymnax", "viser", "rerun", "serial", "kaleido", "ray")
LAYERS = ("landscapes", "optimizers", "robustness", "viewer", "hardware")


@pytest.fixture(scope="module")
def core():
    require((CORE / "bin" / "sigmascope").exists(), f"the core-only environment {CORE}",
            f"python3 -m venv {CORE} && {CORE}/bin/pip install .")
    return CORE


def _run(core, arguments, cwd, python=False):
    command = [str(core / "bin" / ("python" if python else "sigmascope")), *arguments]
    env = {**os.environ, "SIGMASCOPE_CACHE_DIR": ""}
    return subprocess.run(command, cwd=cwd, capture_output=True, text=True, timeout=300, env=env,
                          stdin=subprocess.DEVNULL)


def test_the_core_installs_one_package_and_no_optional_part(core, tmp_path):
    probe = ("import importlib.util, json, pathlib, sigmascope, sysconfig\n"
             "site = pathlib.Path(sysconfig.get_paths()['purelib'])\n"
             "info = next(site.glob('sigmascope-*.dist-info'))\n"
             "print(json.dumps({'top': (info / 'top_level.txt').read_text().split()"
             " if (info / 'top_level.txt').exists() else None,"
             " 'entries': sorted(p.name for p in site.iterdir()), 'package': sigmascope.__file__,"
             f" 'optional': [m for m in {OPTIONAL_MODULES!r} if importlib.util.find_spec(m)]}}))")
    result = _run(core, ["-c", probe], tmp_path, python=True)
    assert result.returncode == 0, result.stderr
    import json

    found = json.loads(result.stdout)
    assert found["top"] == ["sigmascope"]
    assert "sigmascope" in found["entries"] and not set(LAYERS) & set(found["entries"])
    assert not found["optional"], f"the core has optional parts: {found['optional']}"
    package = Path(found["package"]).parent
    assert not package.is_relative_to(ROOT / "sigmascope")  # a real install, not the checkout
    for shipped in ("hardware/firmware/protocol.c", "hardware/firmware/device.h", "hardware/test_vectors.txt"):
        assert (package / shipped).is_file(), shipped


def _needs(extra):
    return f"pip install 'sigmascope[{extra}]'"


MISSING = {
    "view": (["view", str(RECORD)], "viewer"),
    "run --view": (["run", "--landscape", "donut", "--optimizer", "es", "--view", "--out", "runs"], "viewer"),
    "rerun": (["rerun", str(RECORD), "--out", "runs.rrd"], "rerun"),
    "run --rerun": (["run", "--landscape", "donut", "--optimizer", "es", "--rerun", "r.rrd", "--out", "runs"], "rerun"),
    "report --png": (["report", str(RECORD), "--out", "report.html", "--png", "png"], "png"),
    "run pendulum": (["run", "--landscape", "pendulum-swingup", "--optimizer", "es", "--iterations", "1",
                      "--out", "runs"], "mujoco"),
    "run humanoid": (["run", "--landscape", "humanoid-200", "--optimizer", "ga", "--out", "runs"], "mujoco"),
    "run gym:": (["run", "--landscape", "gym:CartPole-v1", "--optimizer", "es", "--out", "runs"], "gym"),
    "run gymnax:": (["run", "--landscape", "gymnax:Pendulum-v1", "--optimizer", "es", "--out", "runs"], "gymnax"),
    "reproduce kurenkov2021": (["reproduce", "kurenkov2021", "--out", "out"], "mujoco"),
    "reproduce lehman2018-humanoid": (["reproduce", "lehman2018-humanoid", "--out", "out"], "mujoco"),
    "run --backend ray": (["run", "--landscape", "donut", "--optimizer", "cma-es", "--backend", "ray", "--out", "runs"],
                          "ray"),
    "hardware check": (["hardware", "check", "--port", "/dev/null"], "hardware"),
    "hardware train": (["hardware", "train", "--emulate", "--out", "rig"], "hardware"),
}


# Every command above through the command line's own entry point, each in a folder of its own, in
# one process of the core environment (a process per command would cost 3 s of start-up each).
DRIVER = """
import contextlib, io, json, os, sys
from sigmascope import cli
outcomes = {}
for name, arguments in json.loads(sys.argv[1]).items():
    os.makedirs(name); os.chdir(name)
    errors = io.StringIO()
    with contextlib.redirect_stderr(errors), contextlib.redirect_stdout(io.StringIO()):
        try:
            code = cli.main(arguments)
        except SystemExit as exit:
            code = exit.code
    made = [f for _, _, files in os.walk(".") for f in files if f.endswith((".npz", ".html", ".rrd"))]
    outcomes[name] = {"code": code, "stderr": errors.getvalue(), "made": made}
    os.chdir("..")
print(json.dumps(outcomes))
"""


@pytest.fixture(scope="module")
def missing_extra_outcomes(core, tmp_path_factory):
    import json

    folder = tmp_path_factory.mktemp("commands")
    arguments = {name.replace(" ", "_"): argv for name, (argv, _) in MISSING.items()}
    result = _run(core, ["-c", DRIVER, json.dumps(arguments)], folder, python=True)
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("name", MISSING)
def test_a_command_whose_extra_is_missing_names_the_pip_command(missing_extra_outcomes, name):
    outcome, extra = missing_extra_outcomes[name.replace(" ", "_")], MISSING[name][1]
    assert outcome["code"] == 2, outcome["stderr"]
    lines = outcome["stderr"].strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("sigmascope: error: "), outcome["stderr"]
    assert lines[0].endswith(_needs(extra))
    assert not outcome["made"]  # refused before any work


def test_the_command_itself_exits_2_with_the_one_line(core, tmp_path):
    result = _run(core, ["view", str(RECORD)], tmp_path)
    assert result.returncode == 2 and result.stderr == f"sigmascope: error: the browser viewer needs the viewer " \
        f"extra (viser not installed): {_needs('viewer')}\n"


def test_the_api_raises_an_import_error_that_names_the_extra(core, tmp_path):
    code = ("from sigmascope import landscapes\n"
            "from sigmascope.util.extras import MissingExtraError\n"
            "try:\n    landscapes.get('humanoid')\n"
            "except MissingExtraError as error:\n    print(isinstance(error, ImportError), error.extra, error)\n")
    result = _run(core, ["-c", code], tmp_path, python=True)
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith("True mujoco ") and result.stdout.strip().endswith(_needs("mujoco"))


def test_the_core_runs_reports_and_lists(core, tmp_path):
    listed = _run(core, ["list"], tmp_path)
    assert listed.returncode == 0 and "humanoid" in listed.stdout and "cma-es" in listed.stdout
    ran = _run(core, ["run", "--landscape", "donut", "--optimizer", "cma-es", "--iterations", "20", "--out", "runs"],
               tmp_path)
    assert ran.returncode == 0, ran.stderr
    reported = _run(core, ["report", "runs", "--out", "report.html", "--perturbations", "50"], tmp_path)
    assert reported.returncode == 0, reported.stderr
    assert (tmp_path / "report.html").stat().st_size > 1_000_000  # plotly.js embedded: it opens offline
