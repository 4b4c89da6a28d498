"""The teaching notebooks run top to bottom, headless, as a class would run them: every one is
executed with nbclient in a fresh kernel and fails the build on any error."""

import re
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

FOLDER = Path(__file__).resolve().parent.parent / "notebooks"
NOTEBOOKS = sorted(FOLDER.glob("*.ipynb"))
PACKAGES = ("landscapes", "optimizers", "robustness", "viewer", "hardware")


def test_the_seven_notebooks_are_there():
    assert [path.name[:2] for path in NOTEBOOKS] == ["01", "02", "03", "04", "05", "06", "07"]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda path: path.stem)
def test_stored_notebooks_carry_no_outputs_and_use_the_public_api(path):
    notebook = nbformat.read(path, as_version=4)
    nbformat.validate(notebook)
    code = [cell for cell in notebook.cells if cell.cell_type == "code"]
    assert code and all(not cell.outputs and cell.execution_count is None for cell in code)
    source = "\n".join(cell.source for cell in code)
    assert not re.search(r"\.\s*_[A-Za-z]|import\s+_|import .*\b_[A-Za-z]", source), "a private name"
    imported = set(re.findall(r"^(?:from|import)\s+([A-Za-z_][\w]*)", source, flags=re.M))
    assert not imported & {"tests", "benchmarks"}
    # It teaches sigmascope's layers (not its command line or recipes), through the one namespace.
    used = set(re.findall(r"^from sigmascope import ([\w, ]+)$", source, flags=re.M))
    used = {name.strip() for names in used for name in names.split(",")}
    used |= set(re.findall(r"^from sigmascope\.(\w+)[\w.]* import", source, flags=re.M))
    assert used and used <= set(PACKAGES)
    if "view_runs" in source:  # a server starts only when asked, so an unattended run never waits
        assert "OPEN_VIEWER = False" in source


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda path: path.stem)
def test_the_notebook_runs_top_to_bottom(path, tmp_path, monkeypatch):
    monkeypatch.setenv("TMPDIR", str(tmp_path))  # the kernel's temporary folders (journals, records) go too
    notebook = nbformat.read(path, as_version=4)
    # The notebook's own folder as the working directory would be a checkout's; a scratch one
    # keeps anything it writes out of the repository.
    client = NotebookClient(notebook, timeout=300, kernel_name="python3",
                            resources={"metadata": {"path": str(tmp_path)}})
    client.execute()  # raises CellExecutionError, with the cell and its traceback, on any error
    errors = [output for cell in notebook.cells for output in cell.get("outputs", []) if output.output_type == "error"]
    assert not errors
    figures = sum("application/vnd.plotly.v1+json" in output.get("data", {})
                  for cell in notebook.cells for output in cell.get("outputs", []))
    assert figures >= 1  # plotly figures inline
