"""One import namespace: everything installs and imports as ``sigmascope.<layer>``, and nothing
in the repository imports a bare ``landscapes``, ``optimizers``... (names other projects own)."""

import os
import re
import subprocess
import sys
from importlib.metadata import version
from pathlib import Path

import sigmascope

ROOT = Path(__file__).resolve().parent.parent
LAYERS = ("landscapes", "optimizers", "robustness", "viewer", "hardware", "util")
BARE_IMPORT = re.compile(rf'^\s*"?\s*(?:>>> )?(?:from|import)\s+({"|".join(LAYERS)})\b', re.M)


def _tracked(*patterns):
    listed = subprocess.run(["git", "ls-files", *patterns], cwd=ROOT, capture_output=True, text=True, check=True)
    return [ROOT / name for name in listed.stdout.split()]


def test_nothing_imports_a_bare_layer_name():
    files = _tracked("*.py", "*.ipynb", "*.md")
    assert len(files) > 50  # the listing works (a git checkout)
    offending = [f"{path.relative_to(ROOT)}: {match.group(0).strip()}"
                 for path in files for match in BARE_IMPORT.finditer(path.read_text())]
    assert not offending, "bare imports (use `from sigmascope import ...`):\n" + "\n".join(offending)


def test_the_pattern_catches_what_it_must():
    assert BARE_IMPORT.search("import optimizers\n") and BARE_IMPORT.search('    "from landscapes.mujoco import x\\n",')
    assert BARE_IMPORT.search(">>> import landscapes, robustness")
    assert not BARE_IMPORT.search("from sigmascope import optimizers\nimport optimizers_extra\n")


def test_the_layers_are_subpackages_of_one_package():
    assert sigmascope.__version__ == version("sigmascope")
    for layer in LAYERS:
        module = getattr(sigmascope, layer)
        assert module.__name__ == f"sigmascope.{layer}"
        assert Path(module.__file__).parent == ROOT / layer  # the top-level folder, installed under sigmascope.
    assert set(LAYERS) <= set(dir(sigmascope))


def _python(code, cwd):
    return subprocess.run([sys.executable, "-c", code], cwd=cwd, capture_output=True, text=True, timeout=120)


def test_import_sigmascope_is_cheap_and_layers_load_on_first_use(tmp_path):
    result = _python("import sys, sigmascope; print('jax' in sys.modules, 'sigmascope.optimizers' in sys.modules);"
                     "sigmascope.optimizers.OpenES; print('jax' in sys.modules)", tmp_path)
    assert result.returncode == 0, result.stderr
    assert result.stdout.split() == ["False", "False", "True"]


def test_a_users_own_modules_of_the_same_names_shadow_nothing(tmp_path):
    for layer in LAYERS:
        (tmp_path / f"{layer}.py").write_text("raise SystemExit('the user module was imported')\n")
    (tmp_path / "viewer").mkdir()  # a folder of the same name too: an ML repository's habit
    (tmp_path / "viewer" / "__init__.py").write_text("raise SystemExit('the user package was imported')\n")
    # python -c puts the working folder first on sys.path, as a notebook beside those files does
    result = _python("from sigmascope import optimizers, landscapes; print(optimizers.__name__)", tmp_path)
    assert result.returncode == 0 and result.stdout.strip() == "sigmascope.optimizers", result.stderr
    command = Path(sys.executable).parent / "sigmascope"
    listed = subprocess.run([str(command), "list"], cwd=tmp_path, capture_output=True, text=True, timeout=120,
                            env={**os.environ, "PYTHONPATH": str(tmp_path)})
    assert listed.returncode == 0, listed.stderr
    assert "openai-es" in listed.stdout and "donut" in listed.stdout


def test_version_flag():
    command = Path(sys.executable).parent / "sigmascope"
    result = subprocess.run([str(command), "--version"], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0 and result.stdout.strip() == f"sigmascope {version('sigmascope')}"


def test_every_package_folder_is_installed():
    """A new subpackage missing from pyproject's ``packages`` works in the editable install and
    is absent from the wheel: the core-install tests would be the first to notice, late."""
    import tomllib

    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    folders = {name: Path(folder) for name, folder in config["package-dir"].items()}
    found = set()
    for name, folder in folders.items():
        for init in (ROOT / folder).rglob("__init__.py"):
            relative = init.parent.relative_to(ROOT / folder)
            found.add(".".join([name, *relative.parts]))
    assert found - set(config["packages"]) == set()


FORBIDDEN = {  # layer: the layers it must never import (docs/design.md, "Layers")
    "landscapes": {"optimizers", "robustness", "viewer", "hardware", "recipes", "commands"},
    "optimizers": {"robustness", "viewer", "hardware", "recipes", "commands"},
    "robustness": {"viewer", "hardware", "recipes", "commands"},
    "viewer": {"hardware", "recipes", "commands"},
    "hardware": {"robustness", "viewer", "commands"},
    # The ground floor imports nothing of sigmascope's but itself.
    "util": {"landscapes", "optimizers", "robustness", "viewer", "hardware", "recipes", "commands", "cli",
             "orchestration", "scalar_log"},
}


def test_the_layers_import_only_downwards():
    import ast

    broken = []
    for layer, forbidden in FORBIDDEN.items():
        for path in (ROOT / layer).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text())):
                names = [alias.name for alias in node.names] if isinstance(node, ast.Import) else (
                    [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
                for name in names:
                    parts = name.split(".")
                    if parts[0] == "sigmascope" and len(parts) > 1 and parts[1] in forbidden:
                        broken.append(f"{path.relative_to(ROOT)}:{node.lineno} imports {name}")
    assert broken == []



def _private_imports(source: str, layer: str) -> list[tuple[int, str]]:
    """(line, what) of each import in ``source`` (a module of ``layer``) of a private name, or
    from a private module, of another layer: a leading underscore that is not a dunder."""
    import ast

    def private(name):
        return name.startswith("_") and not name.startswith("__")

    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ImportFrom) and node.level == 0:
            modules, names = [node.module or ""], [alias.name for alias in node.names]
        elif isinstance(node, ast.Import):
            modules, names = [alias.name for alias in node.names], []
        else:
            continue
        for module in modules:
            parts = module.split(".")
            if parts[0] != "sigmascope" or parts[1:2] == [layer]:
                continue
            found += [(node.lineno, f"{module}.{name}") for name in names if private(name)]
            found += [(node.lineno, module)] if any(private(part) for part in parts[1:]) else []
    return found


def test_the_optimizers_import_no_private_name_of_another_layer():
    """What a landscape keeps private (a leading underscore) stays its own: the optimizers ask a
    task through the protocols of ``landscapes/base.py`` (``Episodic``), not its internals."""
    broken = [f"{path.relative_to(ROOT)}:{line} imports {name}"
              for path in sorted((ROOT / "optimizers").rglob("*.py"))
              for line, name in _private_imports(path.read_text(), "optimizers")]
    assert broken == []


def test_the_private_import_check_catches_what_it_must():
    source = ("from sigmascope.landscapes.mujoco.humanoid import WORST_FITNESS, _EpisodeBatch\n"
              "def f():\n    from sigmascope.landscapes._hidden import x\n"
              "from sigmascope.optimizers.base import _own\nfrom __future__ import annotations\n"
              "from sigmascope.landscapes.base import __doc__\n")
    assert _private_imports(source, "optimizers") == [
        (1, "sigmascope.landscapes.mujoco.humanoid._EpisodeBatch"), (3, "sigmascope.landscapes._hidden")]

def test_the_quick_commands_import_neither_jax_nor_mujoco(tmp_path):
    """``--help``, ``list`` and ``inspect`` answer from declarations and a record's file: the
    catalogs of landscapes and optimizers, not their modules (which import JAX and MuJoCo)."""
    from sigmascope import landscapes
    from sigmascope.optimizers import OpenES, run

    record = run(OpenES(sigma=0.1, learning_rate=0.01, population_size=4), landscapes.get("donut"), 2, seed=0)
    path = record.save(tmp_path / "donut")
    bad = tmp_path / "bad.run.npz"  # a refused record: its one line, too, comes without JAX
    bad.write_bytes(b"not a record")
    code = ("import contextlib, io, sys\n"
            "from sigmascope.cli import main\n"
            "with contextlib.redirect_stdout(io.StringIO()) as out:\n"
            "    try:\n        main(['--help'])\n    except SystemExit:\n        pass\n"
            f"    codes = [main(['list']), main(['inspect', {str(path)!r}]), main(['inspect', {str(bad)!r}])]\n"
            "print(codes, sorted(m for m in ('jax', 'mujoco', 'gymnasium', 'scipy') if m in sys.modules))\n"
            "print('openai-es' in out.getvalue(), 'humanoid-200' in out.getvalue(), 'final mean' in out.getvalue())")
    result = _python(code, tmp_path)
    assert result.returncode == 0, result.stderr
    assert result.stdout.split("\n")[:2] == ["[0, 0, 2] []", "True True True"]
