"""The repository stands alone: its README's two commands are what CI runs, and nothing points
outside it."""

import re
import subprocess
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _readme_commands():
    readme = (ROOT / "README.md").read_text()
    return re.findall(r"^    (python3 -m venv .*)$", readme, flags=re.M)[:2]


def test_ci_runs_the_readme_commands_verbatim():
    main_job, tests = _readme_commands()
    assert "sigmascope reproduce lehman2018" in main_job and "pip install . " in main_job  # the core
    assert tests.endswith("python -m pytest") and ".venv-core/bin/pip install -q ." in tests
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    assert main_job in ci and tests in ci


def test_nothing_points_outside_the_repository():
    listed = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout.split()
    here = Path(__file__).name
    offending = [name for name in listed if name != here and (ROOT / name).suffix in (".py", ".md", ".ipynb", ".toml")
                 and re.search(r"\.\./shared|DESIGN\.md", (ROOT / name).read_text())]
    assert not offending


def test_license_and_python_are_stated():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert project["license"] == "MIT" and (ROOT / "LICENSE").read_text().startswith("MIT License")
    assert project["requires-python"] == ">=3.11" and "Python 3.11 or newer" in (ROOT / "README.md").read_text()


PACKAGE = ("sigmascope", "landscapes", "optimizers", "robustness", "viewer", "hardware", "util")
MODULE_LINES, FUNCTION_LINES = 400, 60  # docs/design.md: small modules, functions that fit a screen


def test_modules_and_functions_stay_small():
    """No module of the package over 400 lines, no function over 60 (its docstring aside): the
    size at which the next person can still read one whole."""
    import ast

    long_modules, long_functions = [], []
    for folder in PACKAGE:
        for path in sorted((ROOT / folder).rglob("*.py")):
            text = path.read_text()
            name = str(path.relative_to(ROOT))
            if text.count("\n") > MODULE_LINES:
                long_modules.append(f"{name}: {text.count(chr(10))} lines")
            for node in ast.walk(ast.parse(text)):
                if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    first = node.body[0]
                    documented = isinstance(first, ast.Expr) and isinstance(getattr(first, "value", None), ast.Constant)
                    begins = first.end_lineno + 1 if documented and len(node.body) > 1 else node.lineno
                    if node.end_lineno - begins + 1 > FUNCTION_LINES:
                        long_functions.append(f"{name}:{node.lineno} {node.name}: {node.end_lineno - begins + 1} lines")
    assert long_modules == [] and long_functions == []
