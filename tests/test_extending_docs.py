"""docs/extending.md works as written: its Python blocks run, its files are written, and its
sigmascope commands exit 0, in order, in one folder (a reader's)."""

import re
import shlex
import subprocess
import sys
from pathlib import Path

DOC = Path(__file__).resolve().parent.parent / "docs" / "extending.md"
BLOCK = re.compile(r"```(\w+)([^\n]*)\n(.*?)```", re.S)


def _blocks():
    return [(kind, info.strip(), body) for kind, info, body in BLOCK.findall(DOC.read_text())]


def test_the_page_has_examples_of_each_kind():
    kinds = [(kind, info) for kind, info, _ in _blocks()]
    assert ("python", "file=mytasks.py") in kinds and ("sh", "") in kinds and ("python", "") in kinds


def test_every_example_runs_as_written(tmp_path):
    command = str(Path(sys.executable).parent / "sigmascope")
    env = {"PYTHONPATH": str(tmp_path), "PATH": "/usr/bin:/bin", "SIGMASCOPE_CACHE_DIR": "",
           "HOME": str(tmp_path)}
    for kind, info, body in _blocks():
        if kind == "python" and info.startswith("file="):
            (tmp_path / info.removeprefix("file=")).write_text(body)
        elif kind == "python":
            result = subprocess.run([sys.executable, "-c", body], cwd=tmp_path, env=env, capture_output=True,
                                    text=True, timeout=300)
            assert result.returncode == 0, f"{body}\n{result.stderr[-3000:]}"
        elif kind == "sh":
            for line in body.strip().splitlines():
                words = shlex.split(line)
                assert words[0] == "sigmascope", line
                result = subprocess.run([command, *words[1:]], cwd=tmp_path, env=env, capture_output=True,
                                        text=True, timeout=300)
                assert result.returncode == 0, f"{line}\n{result.stderr[-3000:]}"
    assert (tmp_path / "report.html").exists() and list((tmp_path / "logs").glob("*.csv"))
