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
