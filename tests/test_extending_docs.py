"""docs/extending.md works as written: its Python blocks run, its files are written, and its
sigmascope commands exit 0, in order, in one folder (a reader's)."""

import re
import shlex
from pathlib import Path

from sigmascope import cli

DOC = Path(__file__).resolve().parent.parent / "docs" / "extending.md"
BLOCK = re.compile(r"```(\w+)([^\n]*)\n(.*?)```", re.S)


def _blocks():
    return [(kind, info.strip(), body) for kind, info, body in BLOCK.findall(DOC.read_text())]


def test_the_page_has_examples_of_each_kind():
    kinds = [(kind, info) for kind, info, _ in _blocks()]
    assert ("python", "file=mytasks.py") in kinds and ("sh", "") in kinds and ("python", "") in kinds


def test_every_example_runs_as_written(tmp_path, monkeypatch):
    """In this process (a subprocess per example would pay JAX's start and compilation again for
    each): the Python blocks run as scripts, the commands through ``cli.main``, in one folder
    that is also on the import path, as a reader's working folder is."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    for kind, info, body in _blocks():
        if kind == "python" and info.startswith("file="):
            (tmp_path / info.removeprefix("file=")).write_text(body)
        elif kind == "python":
            exec(compile(body, f"{DOC.name} example", "exec"), {"__name__": "__main__"})
        elif kind == "sh":
            for line in body.strip().splitlines():
                words = shlex.split(line)
                assert words[0] == "sigmascope", line
                assert cli.main(words[1:]) == 0, line
    assert (tmp_path / "report.html").exists() and list((tmp_path / "logs").glob("*.csv"))
